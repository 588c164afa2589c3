"""A Python client generated from the committed openapi/openapi.json drives the real server.

openapi-python-client must generate the client from the document without a warning; the test then
starts the `salm serve` binary (built with cargo, copied out of the shared target directory) on a
free port with a fresh SQLite file, and with the generated functions and models creates an episode,
steers it with feedback, reads it and its memory, ends it, and reads a refusal as the typed error
body. The WebSocket frames are read with the generated frame models, chosen by the discriminator of
the document's frame unions. The Python robot of docs/server.md runs against the server too, which
is restarted under it. Needs openapi-python-client (which brings httpx and attrs) and websockets;
skipped only where openapi-python-client is not installed (CI installs both).
"""

import importlib
import importlib.util
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

if importlib.util.find_spec("openapi_python_client") is None:
    pytest.skip("openapi-python-client is not installed", allow_module_level=True)

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "support"))
from salm_binary import salm_binary, start_salm, stop_salm  # noqa: E402

DOCUMENT = REPO / "openapi" / "openapi.json"
PACKAGE = "salm_client"
# How long the server may take to answer /readyz.
START_TIMEOUT_S = 60.0
SENTENCE = "keep at least 1.5 m from people"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    """The generated package, imported."""
    out = tmp_path_factory.mktemp("generated") / "salm-client"
    config = out.parent / "config.json"
    # No formatter runs after generation: the client is imported, not committed.
    config.write_text(json.dumps({"post_hooks": []}))
    run = subprocess.run(
        [sys.executable, "-m", "openapi_python_client", "generate", "--path", str(DOCUMENT),
         "--output-path", str(out), "--config", str(config)],
        capture_output=True, text=True, check=False,
    )
    report = run.stdout + run.stderr
    assert run.returncode == 0, report
    assert "Warning" not in report and "Unable to parse" not in report, report
    sys.path.insert(0, str(out))
    try:
        yield importlib.import_module(PACKAGE)
    finally:
        sys.path.remove(str(out))


@pytest.fixture(scope="module")
def binary(tmp_path_factory):
    return salm_binary(tmp_path_factory.mktemp("bin"))


@pytest.fixture(scope="module")
def server(binary, tmp_path_factory):
    """`salm serve` on 127.0.0.1 with a fresh SQLite file; yields its base URL."""
    process, url = start_salm(binary, tmp_path_factory.mktemp("serve") / "salm.db")
    try:
        yield url
    finally:
        stop_salm(process)


def ready(client, url):
    """A client of the generated package for `url`, once /readyz answers `ready`."""
    from salm_client.api.ops import readyz

    plain = client.Client(base_url=url, raise_on_unexpected_status=True)
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        health = readyz.sync(client=plain)
        if getattr(health, "status", None) == "ready":
            return plain
        assert time.monotonic() < deadline, f"/readyz never answered ready: {health}"
        time.sleep(0.1)


def test_the_generated_client_creates_steers_reads_and_ends_an_episode(client, server):
    from salm_client.api.episodes import create_episode, delete_episode, get_episode, get_memory, post_feedback
    from salm_client.models import (
        Channel, CreateEpisode, CreatedEpisode, EpisodeStatus, EpisodeView, ErrorBody, FeedbackRequest,
        FeedbackResponse, Field, MemoryPage, Point, Task,
    )

    plain = ready(client, server)
    created = create_episode.sync_detailed(
        client=plain, body=CreateEpisode(task=Task.P2P, goal=Point(x=5.0, y=0.0))
    )
    assert created.status_code == 201
    episode = created.parsed
    assert isinstance(episode, CreatedEpisode)
    assert episode.guidance.task == Task.P2P and episode.guidance.version == 1
    assert episode.ws_url.endswith(f"/v1/episodes/{episode.id}/ws")
    authed = client.AuthenticatedClient(base_url=server, token=episode.token, raise_on_unexpected_status=True)

    steered = post_feedback.sync_detailed(episode.id, client=authed, body=FeedbackRequest(text=SENTENCE))
    assert steered.status_code == 200
    reply = steered.parsed
    assert isinstance(reply, FeedbackResponse)
    assert reply.guidance.social_distance_m == 1.5 and reply.guidance.version == 2
    assert reply.changed == [Field.SOCIAL_DISTANCE_M]

    view = get_episode.sync(episode.id, client=authed)
    assert isinstance(view, EpisodeView)
    assert view.status == EpisodeStatus.ACTIVE and view.method == episode.method
    assert view.guidance.social_distance_m == 1.5

    page = get_memory.sync(episode.id, client=authed, limit=10)
    assert isinstance(page, MemoryPage)
    assert page.episode_id == episode.id
    assert [v.guidance.version for v in page.guidance_versions] == [1, 2]
    assert [(f.text, f.channel) for f in page.feedback] == [(SENTENCE, Channel.REST)]
    assert page.feedback[0].changed == [Field.SOCIAL_DISTANCE_M]

    ended = delete_episode.sync_detailed(episode.id, client=authed)
    assert ended.status_code == 202
    assert isinstance(ended.parsed, EpisodeView) and ended.parsed.status == EpisodeStatus.ENDED
    assert ended.parsed.ended_at_ms is not None

    late = post_feedback.sync_detailed(episode.id, client=authed, body=FeedbackRequest(text=SENTENCE))
    assert late.status_code == 409
    assert isinstance(late.parsed, ErrorBody) and late.parsed.error.code == "episode_ended"
    foreign = client.AuthenticatedClient(base_url=server, token="not-the-token", raise_on_unexpected_status=True)
    refused = get_episode.sync_detailed(episode.id, client=foreign)
    assert refused.status_code == 404 and isinstance(refused.parsed, ErrorBody)
    assert refused.parsed.error.code == "not_found"


def test_the_generated_frame_models_read_and_write_the_websocket(client, server):
    from websockets.sync.client import connect

    from salm_client.api.episodes import create_episode
    from salm_client.models import (
        ClientFrameFeedback, ClientFrameFeedbackType, ClientFrameObservation, ClientFrameObservationType,
        CreateEpisode, Drive, HumanState, Kinematics, Point, RobotState, ServerFrameCommand, ServerFrameError,
        ServerFrameGuidance, Task,
    )

    models = sys.modules[PACKAGE + ".models"]
    mapping = json.loads(DOCUMENT.read_text())["components"]["schemas"]["ServerFrame"]["discriminator"]["mapping"]

    def read(ws):
        """The next frame, as the generated model the discriminator names for its `type`."""
        frame = json.loads(ws.recv(timeout=10))
        model = getattr(models, mapping[frame["type"]].rsplit("/", 1)[1])
        return model.from_dict(frame)

    plain = ready(client, server)
    episode = create_episode.sync(client=plain, body=CreateEpisode(task=Task.P2P, goal=Point(x=5.0, y=0.0)))
    with connect(episode.ws_url, additional_headers={"Authorization": f"Bearer {episode.token}"}) as ws:
        hello = read(ws)
        assert isinstance(hello, ServerFrameGuidance) and hello.guidance.version == 1
        observation = ClientFrameObservation(
            type_=ClientFrameObservationType.OBSERVATION,
            t=0.0,
            robot=RobotState(px=0.0, py=0.0, vx=0.0, vy=0.0, radius=0.3, theta=math.pi / 2),
            humans=[HumanState(id=1, px=2.0, py=0.5, vx=-0.5, vy=0.0, radius=0.3)],
        )
        ws.send(json.dumps(observation.to_dict()))
        command = read(ws)
        assert isinstance(command, ServerFrameCommand)
        assert command.t == 0.0 and command.method == episode.method
        assert (command.vx**2 + command.vy**2) ** 0.5 <= hello.guidance.max_speed + 1e-9
        # Facing +y, the robot's body-frame twist is its velocity turned by -90 degrees.
        assert abs(command.linear_x - command.vy) < 1e-9 and abs(command.linear_y + command.vx) < 1e-9
        assert command.angular_z == 0.0 and command.valid_for_s == 0.5

        ws.send(json.dumps(ClientFrameFeedback(type_=ClientFrameFeedbackType.FEEDBACK, text=SENTENCE).to_dict()))
        answer = read(ws)
        while not isinstance(answer, ServerFrameGuidance):
            answer = read(ws)
        assert answer.guidance.social_distance_m == 1.5 and answer.understood

        ws.send(json.dumps({"type": "teleport"}))
        refused = read(ws)
        while not isinstance(refused, ServerFrameError):
            refused = read(ws)
        assert refused.code == "bad_frame"

    unicycle = create_episode.sync(client=plain, body=CreateEpisode(
        task=Task.P2P, goal=Point(x=0.0, y=5.0), method="linear", kinematics=Kinematics(kind=Drive.UNICYCLE)))
    assert unicycle.kinematics.kind == Drive.UNICYCLE
    with connect(unicycle.ws_url, additional_headers={"Authorization": f"Bearer {unicycle.token}"}) as ws:
        read(ws)
        ws.send(json.dumps(observation.to_dict()))
        command = read(ws)
        # Facing its goal, the differential drive drives straight ahead: no sideways twist.
        assert isinstance(command, ServerFrameCommand) and command.linear_y == 0.0
        assert command.linear_x > 0.0 and abs(command.angular_z) <= unicycle.kinematics.max_angular_speed
        robot = observation.robot
        heading = robot.theta + command.angular_z * 0.25
        assert abs(command.vx - command.linear_x * math.cos(heading)) < 1e-9
        assert abs(command.vy - command.linear_x * math.sin(heading)) < 1e-9


def docs_robot():
    """The Python robot of docs/server.md ("A robot in Python"), as the reader copies it."""
    text = (REPO / "docs" / "server.md").read_text()
    start = text.index("```python\n", text.index("A robot in Python")) + len("```python\n")
    return text[start:text.index("```", start)]


def test_the_docs_python_robot_carries_on_when_its_server_restarts(binary, tmp_path):
    """The robot drives 20 ticks; mid-run its server stops and starts again on the same database and
    port, and the robot reconnects and finishes under the same guidance version."""
    db = tmp_path / "salm.db"
    process, url = start_salm(binary, db)
    script = tmp_path / "robot.py"
    script.write_text(docs_robot().replace('BASE = "http://127.0.0.1:8080"', f'BASE = "{url}"'))
    robot = subprocess.Popen([sys.executable, "-u", str(script)], stdout=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in robot.stdout:
            lines.append(line.split())
            if len(lines) == 6:  # the guidance, then 5 commands
                break
        stop_salm(process)
        process, _ = start_salm(binary, db, bind=url.removeprefix("http://"))
        lines += [line.split() for line in robot.stdout]
        assert robot.wait(timeout=60) == 0
    finally:
        robot.kill()
        stop_salm(process)
    assert lines[0] == ["guidance", "version", "2"], lines  # the opening request made version 2
    assert ["reconnected;", "guidance", "version", "2"] in lines, lines
    commands = [l for l in lines[1:] if l[0].isdigit()]
    assert len(commands) == 20 and all(c[1] == "2" for c in commands), lines
    seqs = [int(c[0]) for c in commands]
    assert seqs == sorted(set(seqs)), "the numbering carries on over the restart"
