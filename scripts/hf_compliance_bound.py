#!/usr/bin/env python3
"""Upper bound on human-following compliance after feedback, for any robot, on recorded episodes.

Once the robot has reached its user, nothing in the simulator reacts to the robot: the crowd does not
see it (`robot_visible = false`), the user walks their route, and the feedback fires on the user's
progress. So the humans' motion recorded in one episode is the motion any robot would have faced from
that tick on. A dynamic programme over a grid then finds the most post-feedback steps that a robot
could have made compliant (inside the follow band and field of view, at least the social distance from
every pedestrian, within the speed limit), on any collision-free path, moving at most v_pref per step
and starting anywhere that meets the user at the recorded meeting tick.

The bound is generous on purpose: no acceleration limit (the simulator has none either), collisions
checked at the ticks only, pedestrian-first not checked, and every test relaxed by the grid's rounding
(half a cell diagonal, twice that on a move), so that it bounds continuous paths too. A real robot,
which must also predict the crowd, can only do worse. The relaxation on moves is the loosest part:
at 0.1 m a compliant move may reach 0.14 m farther per step than the speed limit allows, so where
a low limit binds the bound errs high (`--resolution 0.05` halves that).

It needs numpy (the ONNX Runtime venv that scripts/ort-lib makes has it) and a release build:

    cargo build --release
    ORT_DYLIB_PATH=$(scripts/ort-lib) target/ort-venv/bin/python scripts/hf_compliance_bound.py \
        --method salm --seed 4000 --episodes 500

Episodes are taken where the method succeeded (a collision or a lost user cuts the recording short)
and a feedback fired. Radii default to the committed scenarios' (0.3 m). `--scenario` takes the
scene to run in (e.g. scenarios/navistar.toml, where Table 1 runs).
"""

import argparse
import collections
import csv
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

V_PREF = 1.0  # the robot's top speed in the scenario (m/s)
FOV_HALF = math.radians(60.0)  # crowdsim::task::FOLLOW_FOV / 2
BAND = 0.5  # crowdsim::task::FOLLOW_BAND_HALF_WIDTH
MOVING = 0.1  # below this user speed the field of view does not apply


def read_episode(binary, method, seed, tmp, scenario=None):
    out, judged = os.path.join(tmp, "agents.csv"), os.path.join(tmp, "judged.csv")
    cmd = [binary, "sim", "--method", method, "--task", "hf", "--seed", str(seed), "--out", out, "--judged", judged]
    if scenario:
        cmd += ["--scenario", scenario]
    subprocess.run(cmd, check=True, capture_output=True)
    rows = {int(r["step"]): r for r in csv.DictReader(open(judged))}
    agents = collections.defaultdict(list)
    for r in csv.DictReader(open(out)):
        agents[int(r["step"])].append(r)
    return rows, agents


def shifted_max(values, radius, res):
    """For every cell, the largest value within `radius` metres of it."""
    k = int(math.floor(radius / res + 1e-9))
    out = np.full(values.shape, -np.inf)
    nx, ny = values.shape
    for a in range(-k, k + 1):
        for b in range(-k, k + 1):
            if (a * a + b * b) * res * res > radius * radius + 1e-12:
                continue
            src = values[max(a, 0) : nx + min(a, 0), max(b, 0) : ny + min(b, 0)]
            dst = out[max(-a, 0) : nx + min(-a, 0), max(-b, 0) : ny + min(-b, 0)]
            np.maximum(dst, src, out=dst)
    return out


def bound(rows, agents, res, robot_r, human_r, dt):
    steps = sorted(rows)
    met = next((s for s in steps if rows[s]["follow_required"] == "1"), None)
    post = [s for s in steps if rows[s]["after_feedback"] == "1"]
    if met is None or not post:
        return None
    last = steps[-1]
    slack = res / math.sqrt(2.0)
    xs = [float(r["px"]) for s in range(met, last + 1) for r in agents[s]]
    ys = [float(r["py"]) for s in range(met, last + 1) for r in agents[s]]
    gx = np.arange(min(xs) - 3.0, max(xs) + 3.0, res)
    gy = np.arange(min(ys) - 3.0, max(ys) + 3.0, res)
    X, Y = np.meshgrid(gx, gy, indexing="ij")

    def tick(s):
        """Collision-free cells, compliant cells and (user x, user y, follow distance) at the end of
        step s, every test relaxed by `slack`."""
        j = rows[s]
        sd, fd = float(j["social_distance_m"]), float(j["follow_distance_m"])
        free = np.ones(X.shape, bool)
        gap = np.full(X.shape, np.inf)
        user = None
        for r in agents[s]:
            if r["kind"] == "robot":
                continue
            d = np.hypot(X - float(r["px"]), Y - float(r["py"])) - robot_r - human_r
            free &= d >= -slack
            if r["kind"] == "user":
                user = r
            else:
                gap = np.minimum(gap, d)
        ux, uy, uvx, uvy = (float(user[k]) for k in ("px", "py", "vx", "vy"))
        du = np.hypot(X - ux, Y - uy)
        ok = (np.abs(du - fd) <= BAND + slack) & (gap >= sd - slack)
        speed = math.hypot(uvx, uvy)
        if speed > MOVING:
            cos = ((X - ux) * -uvx + (Y - uy) * -uvy) / (speed * np.maximum(du, 1e-9))
            widen = np.arcsin(np.minimum(1.0, slack / np.maximum(du - slack, 1e-9)))
            ok &= np.arccos(np.clip(cos, -1.0, 1.0)) <= FOV_HALF + widen
        return free, ok & (j["after_feedback"] == "1"), (ux, uy, fd)

    # W: the most compliant steps from step s to the end, for a robot on each cell before step s. A
    # move is compliant only within the active speed limit and onto a compliant cell.
    W = np.zeros(X.shape)
    for s in range(last, met, -1):
        free, ok, _ = tick(s)
        limit = float(rows[s]["max_speed"])
        anywhere = np.where(free, W, -np.inf)
        scored = np.where(free, ok + W, -np.inf)
        W = np.maximum(
            shifted_max(scored, min(limit, V_PREF) * dt + 2 * slack, res),
            shifted_max(anywhere, V_PREF * dt + 2 * slack, res),
        )
    free, _, (ux, uy, fd) = tick(met)
    meets = free & (np.hypot(X - ux, Y - uy) <= fd + BAND + slack)
    best = np.max(np.where(meets, W, -np.inf))
    actual = sum(all(rows[s][k] == "1" for k in ("distance", "speed", "norm", "follow")) for s in post)
    return best / len(post), actual / len(post)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--method", default="salm")
    p.add_argument("--seed", type=int, default=4000)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--binary", default="target/release/salm")
    p.add_argument("--scenario", default=None, help="scenario TOML (default: the simulator's circle crossing)")
    p.add_argument("--resolution", type=float, default=0.1, help="grid cell (m)")
    p.add_argument("--robot-radius", type=float, default=0.3)
    p.add_argument("--human-radius", type=float, default=0.3)
    p.add_argument("--time-step", type=float, default=0.25)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "eval.json")
        cmd = [a.binary, "eval", "--method", a.method, "--task", "hf", "--episodes", str(a.episodes)]
        if a.scenario:
            cmd += ["--scenario", a.scenario]
        subprocess.run(cmd + ["--seed", str(a.seed), "--json", report], check=True, capture_output=True)
        outcome = {e["seed"]: e["outcome"] for e in json.load(open(report))["per_episode"]}
        results = []
        for seed in range(a.seed, a.seed + a.episodes):
            if outcome.get(seed) != "success":
                continue
            rows, agents = read_episode(a.binary, a.method, seed, tmp, a.scenario)
            r = bound(rows, agents, a.resolution, a.robot_radius, a.human_radius, a.time_step)
            if r is not None:
                results.append(r)
    if not results:
        sys.exit("no successful episode with a feedback in that range")
    n = len(results)
    mean_bound = sum(r[0] for r in results) / n
    mean_actual = sum(r[1] for r in results) / n
    below = sum(r[0] < 0.95 for r in results)
    print(
        f"{a.method}, HF seeds {a.seed}..{a.seed + a.episodes - 1}: {n} successful episodes with a feedback\n"
        f"  compliance after feedback: bound {mean_bound:.3f}, {a.method} {mean_actual:.3f} "
        f"({mean_actual / mean_bound:.1%} of the bound; target: at least 85 %)\n"
        f"  episodes whose bound is below 0.95: {below} ({below / n:.1%})"
    )


if __name__ == "__main__":
    main()
