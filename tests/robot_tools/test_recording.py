"""An episode's recording (`GET /v1/episodes/{id}/recording.mcap`) read with the PyPI `mcap` package,
as a robotics engineer's script would read it, against the same episode's memory
(`GET /v1/episodes/{id}/memory`): the channels and their schemas, one message per row, every
message stamped with the episode clock and in time order, and each message valid under its channel's
JSON Schema (Foxglove's for the scene and the pose). Needs `mcap`, `jsonschema` and `websockets` (CI
installs them); skipped where `mcap` is not installed."""

import io
import json
import urllib.error
import urllib.request

import pytest

mcap_reader = pytest.importorskip("mcap.reader")
from jsonschema import Draft202012Validator  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

CHANNELS = {
    "/scene": "foxglove.SceneUpdate",
    "/robot/pose": "foxglove.PoseInFrame",
    "/observations": "salm.Observation",
    "/commands": "salm.Command",
    "/guidance": "salm.GuidanceVersion",
    "/feedback": "salm.Feedback",
}
STEPS = 8
SENTENCE_BEFORE_STEP = 4


def call(url, body=None, token=None, method=None):
    """One REST call; the answer's bytes."""
    headers = {"Content-Type": "application/json"} if body is not None else {}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    data = json.dumps(body).encode() if body is not None else None
    with urllib.request.urlopen(urllib.request.Request(url, data, headers, method=method), timeout=30) as resp:
        return resp.read()


def observation(i):
    """The robot moving along +x past two pedestrians, one tick (0.25 s) per step."""
    t = 2.0 + 0.25 * i
    return {"type": "observation", "t": t,
            "robot": {"px": 0.1 * i, "py": 0.0, "vx": 0.4, "vy": 0.0, "radius": 0.3},
            "humans": [{"id": 1, "px": 3.0 - 0.1 * i, "py": 0.4, "vx": -0.4, "vy": 0.0, "radius": 0.3},
                       {"id": 2, "px": 2.0, "py": -1.5, "vx": 0.0, "vy": 0.3, "radius": 0.3}]}


@pytest.fixture(scope="module")
def episode(server):
    """An episode driven for STEPS steps over its WebSocket, told a sentence before step
    SENTENCE_BEFORE_STEP; returns (id, token, recording bytes, memory page)."""
    created = json.loads(call(f"{server}/v1/episodes", {
        "task": "p2p", "method": "orca", "request": "go to the door",
        "landmarks": {"door": {"x": 6.0, "y": 0.0}}}))
    episode_id, token = created["id"], created["token"]
    with connect(created["ws_url"], additional_headers={"Authorization": f"Bearer {token}"}) as ws:
        json.loads(ws.recv(timeout=10))  # the guidance in force
        for i in range(STEPS):
            if i == SENTENCE_BEFORE_STEP:
                call(f"{server}/v1/episodes/{episode_id}/feedback", {"text": "keep at least 1.5 m from people"}, token)
            ws.send(json.dumps(observation(i)))
            while json.loads(ws.recv(timeout=10))["type"] != "command":
                pass
    recording = call(f"{server}/v1/episodes/{episode_id}/recording.mcap", token=token)
    memory = json.loads(call(f"{server}/v1/episodes/{episode_id}/memory?limit=1000", token=token))
    return episode_id, token, recording, memory


def messages_in_file_order(recording):
    """(topic, schema name, schema encoding, message encoding, log time, publish time, JSON)."""
    reader = mcap_reader.make_reader(io.BytesIO(recording))
    return [(channel.topic, schema.name, schema.encoding, channel.message_encoding, message.log_time,
             message.publish_time, json.loads(message.data))
            for schema, channel, message in reader.iter_messages(log_time_order=False)]


def nanos(t):
    return round(t * 1e9)


def test_the_channels_and_schemas_are_the_documented_ones(episode):
    _, _, recording, _ = episode
    summary = mcap_reader.make_reader(io.BytesIO(recording)).get_summary()
    topics = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    assert {topic: schema.name for topic, schema in topics.items()} == CHANNELS
    for topic, schema in topics.items():
        assert schema.encoding == "jsonschema", topic
        assert json.loads(schema.data)["title"] == schema.name, topic
    assert all(c.message_encoding == "json" for c in summary.channels.values())
    # Foxglove's own schemas, so Foxglove's panels recognise the scene and the pose.
    assert "entities" in json.loads(topics["/scene"].data)["properties"]
    assert json.loads(topics["/robot/pose"].data)["required"] == ["timestamp", "frame_id", "pose"]


def test_every_message_is_valid_under_its_channels_schema(episode):
    _, _, recording, _ = episode
    reader = mcap_reader.make_reader(io.BytesIO(recording))
    validators = {}
    checked = {}
    for schema, channel, message in reader.iter_messages():
        if schema.id not in validators:
            text = json.loads(schema.data)
            Draft202012Validator.check_schema(text)
            validators[schema.id] = Draft202012Validator(text)
        data = json.loads(message.data)
        errors = [e.message for e in validators[schema.id].iter_errors(data)]
        assert not errors, (channel.topic, errors[:3])
        checked[channel.topic] = checked.get(channel.topic, 0) + 1
    assert set(checked) == set(CHANNELS)
    # The schemas hold the messages to something: a command without its velocity is refused.
    _, _, command = next(mcap_reader.make_reader(io.BytesIO(recording)).iter_messages(topics=["/commands"]))
    incomplete = json.loads(command.data)
    del incomplete["vx"]
    command_schema = next(v for v in validators.values() if v.schema["title"] == "salm.Command")
    assert not command_schema.is_valid(incomplete)


def test_there_is_one_message_per_row_of_the_memory(episode):
    episode_id, _, recording, memory = episode
    messages = messages_in_file_order(recording)
    counts = {topic: sum(1 for m in messages if m[0] == topic) for topic in CHANNELS}
    steps = len(memory["steps"])
    assert steps == STEPS
    assert counts == {"/scene": steps, "/robot/pose": steps, "/observations": steps, "/commands": steps,
                      "/guidance": len(memory["guidance_versions"]), "/feedback": len(memory["feedback"])}
    summary = mcap_reader.make_reader(io.BytesIO(recording)).get_summary()
    assert summary.statistics.message_count == len(messages)
    metadata = {m.name: m.metadata for m in mcap_reader.make_reader(io.BytesIO(recording)).iter_metadata()}
    assert metadata["salm.episode"]["id"] == episode_id

    commands = [m[6] for m in messages if m[0] == "/commands"]
    stored = [{k: v for k, v in s.items() if k != "observation"} for s in memory["steps"]]
    assert commands == stored, "each command is the stored step, less its observation"
    assert [m[6] for m in messages if m[0] == "/observations"] == [s["observation"] for s in memory["steps"]]
    assert [m[6] for m in messages if m[0] == "/guidance"] == memory["guidance_versions"]
    assert [m[6] for m in messages if m[0] == "/feedback"] == memory["feedback"]


def test_every_message_is_stamped_with_the_episode_clock_in_time_order(episode):
    _, _, recording, memory = episode
    messages = messages_in_file_order(recording)
    times = [m[4] for m in messages]
    assert times == sorted(times), "written in time order"
    assert all(m[4] == m[5] for m in messages), "publish time is the log time"
    step_times = [nanos(s["t"]) for s in memory["steps"]]
    for topic in ("/scene", "/robot/pose", "/observations", "/commands"):
        assert [m[4] for m in messages if m[0] == topic] == step_times, topic
    # The sentence and the version it made are stamped with the first step decided under it.
    said = next(m for m in messages if m[0] == "/feedback" and m[6]["channel"] == "rest")
    made = next(m for m in messages if m[0] == "/guidance" and m[6]["feedback_id"] == said[6]["id"])
    first_under = next(s for s in memory["steps"] if s["guidance_version"] == made[6]["version"])
    assert first_under["seq"] == memory["steps"][SENTENCE_BEFORE_STEP]["seq"]
    assert said[4] == made[4] == nanos(first_under["t"])
    # Foxglove's own timestamps agree with the log time.
    for topic in ("/scene", "/robot/pose"):
        for m in (m for m in messages if m[0] == topic):
            stamp = m[6]["timestamp"] if topic == "/robot/pose" else m[6]["entities"][0]["timestamp"]
            assert stamp["sec"] * 1_000_000_000 + stamp["nsec"] == m[4], topic


def test_the_scene_shows_the_people_the_goal_and_the_social_distance_in_force(episode):
    _, _, recording, memory = episode
    scenes = [m[6] for m in messages_in_file_order(recording) if m[0] == "/scene"]
    last = scenes[-1]
    assert [e["id"] for e in last["entities"]] == ["robot", "human/1", "human/2", "goal", "landmarks"]
    assert last["deletions"][0]["type"] == 1, "each update replaces the previous scene"
    robot = memory["steps"][-1]["observation"]["robot"]
    point = last["entities"][0]["lines"][0]["points"][0]
    radius = ((point["x"] - robot["px"]) ** 2 + (point["y"] - robot["py"]) ** 2) ** 0.5
    assert abs(radius - (robot["radius"] + 1.5)) < 1e-9
    goal = last["entities"][3]["spheres"][0]["pose"]["position"]
    assert (goal["x"], goal["y"]) == (6.0, 0.0)


def test_a_wrong_token_is_refused_as_the_memory_route_refuses_it(episode, server):
    episode_id = episode[0]

    def refusal(path):
        try:
            call(f"{server}/v1/episodes/{episode_id}/{path}", token="not-the-token")
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())
        raise AssertionError(f"{path} answered a wrong token")

    assert refusal("recording.mcap") == refusal("memory") == (
        404, {"error": {"code": "not_found", "message": f"no episode `{episode_id}`"}})
