"""The WebSocket client of docs/ros2.md (docs/examples/ws_twist_client.py) drives a real server: for
either base it prints one body-frame twist per tick, consistent with the world-frame command and the
heading it integrated, and a differential-drive base is never told to move sideways. Its conversion
is checked on its own too, with and without the server's twist fields."""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CLIENT = REPO / "docs" / "examples" / "ws_twist_client.py"
TICKS = 8


def client_module():
    spec = importlib.util.spec_from_file_location("ws_twist_client", CLIENT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("base", ["holonomic", "diff"])
def test_the_client_drives_a_real_server_with_body_frame_twists(server, base):
    run = subprocess.run([sys.executable, str(CLIENT), "--url", server, "--base", base, "--ticks", str(TICKS)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[0].startswith("guidance version"), lines
    commands = [line.split() for line in lines[1:]]
    assert [int(c[0]) for c in commands] == list(range(TICKS)), lines
    for c in commands:
        fields = dict(zip(c[1:9:2], map(float, c[2:9:2])))
        assert set(fields) == {"linear_x", "linear_y", "angular_z", "valid_for_s"}, c
        assert math.hypot(fields["linear_x"], fields["linear_y"]) <= 1.0 + 1e-9, "within the default speed limit"
        assert c[-1] in ("(server)", "(from", "vx/vy)"), c
        if base == "diff":
            assert fields["linear_y"] == 0.0, "a differential base never moves sideways"
        else:
            assert fields["angular_z"] == 0.0
    moving = [c for c in commands if float(c[2]) > 0.0]
    assert moving, f"the robot drives toward its goal: {lines}"


def test_the_server_twist_is_used_as_it_is_and_vx_vy_otherwise_rotated_into_the_body_frame():
    client = client_module()
    own = {"vx": 0.3, "vy": 0.0, "linear_x": 0.25, "linear_y": 0.0, "angular_z": 0.4, "valid_for_s": 0.5}
    assert client.body_twist(own, 1.0, "diff") == (0.25, 0.0, 0.4, "server")
    # Heading +90 degrees: a world-frame +y velocity is straight ahead, +x is to the right.
    ahead = client.body_twist({"vx": 0.0, "vy": 0.5}, math.pi / 2, "holonomic")
    assert ahead[0] == pytest.approx(0.5) and ahead[1] == pytest.approx(0.0) and ahead[3] == "from vx/vy"
    right = client.body_twist({"vx": 0.5, "vy": 0.0}, math.pi / 2, "holonomic")
    assert right[0] == pytest.approx(0.0, abs=1e-12) and right[1] == pytest.approx(-0.5)
    # A differential base turns right (negative yaw rate) and does not drive away from the target.
    turn = client.body_twist({"vx": 0.5, "vy": 0.0}, math.pi / 2, "diff")
    assert turn[1] == 0.0 and turn[2] < 0.0 and turn[0] == pytest.approx(0.0, abs=1e-9)
