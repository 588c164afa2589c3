#!/usr/bin/env python3
"""A robot's side of SALM over the WebSocket, as a ROS 2 bridge does it without ROS: create an
episode for its kind of base (`"kinematics": {"kind": "unicycle"}` for a differential drive), send
one observation per control tick (world frame, REP-103, with the heading `theta`), and turn each
command into the body-frame twist a base executes (`linear_x`, `linear_y`, `angular_z`: what a
bridge publishes on /cmd_vel).

A command carries the world-frame velocity `vx`, `vy` and the body-frame twist (`linear_x`,
`linear_y`, `angular_z`, with `valid_for_s`, its lifetime), which is used as it is. From a server
that sends no twist, it is computed here from `vx`, `vy` and the heading: rotated into the body
frame for a holonomic base, or steered toward it for a differential-drive one. Each printed line
says which.
The simulated base integrates the twist, so the next observation is where the command took it.

    python3 ws_twist_client.py --url http://127.0.0.1:8080 --base diff --ticks 20

Needs websockets 13 or later (`pip install 'websockets>=13'`).
"""

import argparse
import json
import math
import urllib.request

from websockets.sync.client import connect

TICK_S = 0.25  # the control tick
# A command older than this stops the base when the server names no lifetime (Nav2's velocity
# timeout convention; a bridge enforces it with a timer).
DEFAULT_VALID_FOR_S = 0.5
# The differential-drive fallback: turn rate per radian of heading error, and the turn-rate limit.
TURN_GAIN = 2.0
MAX_TURN_RATE = 1.5


def body_twist(cmd, yaw, base):
    """(linear_x, linear_y, angular_z, source) for one command frame, the robot heading `yaw`."""
    if all(k in cmd for k in ("linear_x", "linear_y", "angular_z")):
        return cmd["linear_x"], cmd["linear_y"], cmd["angular_z"], "server"
    vx, vy = cmd["vx"], cmd["vy"]
    forward = math.cos(yaw) * vx + math.sin(yaw) * vy
    left = -math.sin(yaw) * vx + math.cos(yaw) * vy
    if base == "holonomic":
        return forward, left, 0.0, "from vx/vy"
    # A base that cannot move sideways: turn toward the commanded direction, drive along the part of
    # it that lies ahead.
    speed = math.hypot(vx, vy)
    if speed < 1e-9:
        return 0.0, 0.0, 0.0, "from vx/vy"
    error = math.atan2(left, forward)
    turn = max(-MAX_TURN_RATE, min(MAX_TURN_RATE, TURN_GAIN * error))
    return speed * max(0.0, math.cos(error)), 0.0, turn, "from vx/vy"


def create_episode(base_url, goal, base):
    kind = "unicycle" if base == "diff" else "holonomic"
    body = json.dumps({"task": "p2p", "goal": {"x": goal[0], "y": goal[1]}, "method": "orca",
                       "kinematics": {"kind": kind}}).encode()
    req = urllib.request.Request(f"{base_url}/v1/episodes", body, {"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as resp:
        return json.load(resp)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:8080", help="the SALM server")
    parser.add_argument("--base", choices=["holonomic", "diff"], default="diff", help="the kind of base driven")
    parser.add_argument("--ticks", type=int, default=20, help="control ticks to run")
    args = parser.parse_args()

    episode = create_episode(args.url, (4.0, 0.0), args.base)
    x, y, yaw = 0.0, 0.0, 0.0  # the base's pose in the world (odom) frame
    vx_world, vy_world = 0.0, 0.0
    with connect(episode["ws_url"], additional_headers={"Authorization": f"Bearer {episode['token']}"}) as ws:
        print("guidance version", json.loads(ws.recv(timeout=10))["guidance"]["version"])
        for i in range(args.ticks):
            ws.send(json.dumps({
                "type": "observation", "t": i * TICK_S,
                "robot": {"px": x, "py": y, "vx": vx_world, "vy": vy_world, "radius": 0.3, "theta": yaw},
                "humans": [{"id": 1, "px": 2.5, "py": 0.3, "vx": -0.3, "vy": 0.0, "radius": 0.3}],
            }))
            while (cmd := json.loads(ws.recv(timeout=10)))["type"] != "command":
                if cmd["type"] == "error":
                    raise RuntimeError(cmd)
            lin_x, lin_y, ang_z, source = body_twist(cmd, yaw, args.base)
            valid_for_s = cmd.get("valid_for_s", DEFAULT_VALID_FOR_S)
            print(f"{cmd['seq']} linear_x {lin_x:.3f} linear_y {lin_y:.3f} angular_z {ang_z:.3f} "
                  f"valid_for_s {valid_for_s:.2f} ({source})")
            # The base executes the twist for one tick (never longer than the command's lifetime).
            dt = min(TICK_S, valid_for_s)
            vx_world = math.cos(yaw) * lin_x - math.sin(yaw) * lin_y
            vy_world = math.sin(yaw) * lin_x + math.cos(yaw) * lin_y
            x, y, yaw = x + vx_world * dt, y + vy_world * dt, yaw + ang_z * dt


if __name__ == "__main__":
    main()
