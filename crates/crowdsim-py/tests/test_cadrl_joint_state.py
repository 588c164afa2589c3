"""CADRL's joint states from the binding (`crowdsim::cadrl`, what training/cadrl.py trains on and the
server feeds): the goal-frame layout on hand-made cases, the lookahead's rows against the joint states
the trainer wrote into tests/fixtures/cadrl_parity.json, and the joint state of the env's own raw
states against the layout's formulas."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from crowdsim_py import (
    CADRL_JOINT_STATE_DIM,
    CADRL_JOINT_STATE_SPEC,
    CrowdEnv,
    cadrl_joint_states,
    cadrl_lookahead_rows,
)

ROOT = Path(__file__).resolve().parents[3]
CROWDNAV = (ROOT / "scenarios" / "crowdnav.toml").read_text()
FIXTURE = json.loads((ROOT / "tests" / "fixtures" / "cadrl_parity.json").read_text())


def formulas(robot, human):
    """The 13 numbers of `CADRL_JOINT_STATE_SPEC`, as training/cadrl.py's docstring writes them."""
    px, py, vx, vy, r, gx, gy, v_pref = robot
    hx, hy, hvx, hvy, hr = human
    rot = math.atan2(gy - py, gx - px)
    c, s = math.cos(rot), math.sin(rot)
    return [math.hypot(gx - px, gy - py), v_pref, 0.0, r, vx * c + vy * s, vy * c - vx * s,
            (hx - px) * c + (hy - py) * s, (hy - py) * c - (hx - px) * s, hvx * c + hvy * s, hvy * c - hvx * s,
            hr, math.hypot(px - hx, py - hy), r + hr]


def test_layout_of_hand_made_cases():
    assert CADRL_JOINT_STATE_SPEC == "salm-cadrl-joint-state/1" and CADRL_JOINT_STATE_DIM == 13
    # Robot at (0, -4) heading for (0, 4) (goal frame x = world +y), moving (0.5, 0) = goal-frame (0, -0.5);
    # a human 1 m to the world +x of it (goal-frame y = -1) walking (0, 1) = goal-frame (1, 0); a second
    # one 2 m straight ahead, standing.
    robot = np.array([0.0, -4.0, 0.5, 0.0, 0.3, 0.0, 4.0, 1.0])
    humans = np.array([[1.0, -4.0, 0.0, 1.0, 0.25], [0.0, -2.0, 0.0, 0.0, 0.3]])
    js = cadrl_joint_states(robot, humans)
    assert js.dtype == np.float32 and js.shape == (2, 13)
    np.testing.assert_allclose(js, [[8.0, 1.0, 0.0, 0.3, 0.0, -0.5, 0.0, -1.0, 1.0, 0.0, 0.25, 1.0, 0.55],
                                    [8.0, 1.0, 0.0, 0.3, 0.0, -0.5, 2.0, 0.0, 0.0, 0.0, 0.3, 2.0, 0.6]], atol=1e-6)
    assert cadrl_joint_states(robot, np.zeros((0, 5))).shape == (0, 13)
    assert cadrl_joint_states(robot.tolist(), humans.tolist()).tolist() == js.tolist()  # lists are fine


def test_lookahead_rows_move_the_robot_by_each_action_and_the_humans_at_constant_velocity():
    robot = np.array([0.3, -1.0, 0.2, 0.7, 0.3, 2.0, 3.0, 1.0])
    humans = np.array([[1.0, 0.5, -0.4, 0.1, 0.3], [-2.0, 1.0, 0.6, -0.2, 0.35], [0.0, 2.0, 0.0, 0.0, 0.3]])
    actions = np.array([[0.0, 0.0], [1.0, 0.0], [-0.3, 0.4]])
    dt = 0.25
    rows = cadrl_lookahead_rows(robot, humans, actions, dt)
    assert rows.dtype == np.float32 and rows.shape == (3 * 3, 13)
    for a, (ax, ay) in enumerate(actions):
        nxt = robot.copy()
        nxt[0:4] = [robot[0] + ax * dt, robot[1] + ay * dt, ax, ay]
        moved = humans.copy()
        moved[:, 0:2] += humans[:, 2:4] * dt
        np.testing.assert_array_equal(rows[a * 3:(a + 1) * 3], cadrl_joint_states(nxt, moved))
        for i, h in enumerate(moved):
            np.testing.assert_allclose(rows[a * 3 + i], formulas(nxt, h), rtol=1e-6, atol=1e-6)
    assert cadrl_lookahead_rows(robot, np.zeros((0, 5)), actions, dt).shape == (0, 13)


def test_lookahead_rows_equal_the_trainers_in_the_parity_fixture():
    # Whole decisions from crowdsim states in the CrowdNav test scene, the 81 x 5 joint states the
    # trainer's lookahead built for each (float32, written by training/export_cadrl.py).
    decisions = FIXTURE["decisions"]
    assert len(decisions) >= 4
    actions = np.array(FIXTURE["actions"])
    for d in decisions:
        rows = cadrl_lookahead_rows(np.array(d["robot"]), np.array(d["humans"]), actions, d["time_step"])
        want = np.array(d["joint_states"], np.float32)
        assert want.shape == (81 * len(d["humans"]), 13)
        np.testing.assert_array_max_ulp(rows, want, maxulp=1)


def test_joint_states_of_the_envs_raw_states_follow_the_formulas():
    env = CrowdEnv(task="p2p", scenario_toml=CROWDNAV)
    rng = np.random.default_rng(0)
    checked = 0
    for seed in (1000, 1001, 1002, 1003, 1004, 7):
        env.reset(seed=seed)
        for _ in range(40):
            s = env.raw_state()
            js = cadrl_joint_states(s["robot"], s["humans"])
            assert js.shape == (len(s["humans"]), 13)
            want = np.array([formulas(s["robot"], h) for h in s["humans"]], np.float32)
            np.testing.assert_array_max_ulp(js, want, maxulp=1)
            checked += len(js)
            _, _, term, trunc, _ = env.step_velocity(env.baseline_velocity("orca") + rng.normal(0, 0.2, 2))
            if term or trunc:
                break
    assert checked > 500


def test_bad_shapes_are_refused():
    robot = np.zeros(8)
    with pytest.raises(ValueError, match="robot"):
        cadrl_joint_states(np.zeros(7), np.zeros((1, 5)))
    with pytest.raises(ValueError, match="humans"):
        cadrl_joint_states(robot, np.zeros((1, 4)))
    with pytest.raises(ValueError, match="actions"):
        cadrl_lookahead_rows(robot, np.zeros((1, 5)), np.zeros((3, 3)), 0.25)
