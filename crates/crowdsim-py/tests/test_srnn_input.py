"""SRNN's input (`crowdsim::srnn`, what training/srnn.py trains on and the server feeds): DS-RNN's
robot node in the goal-centred frame, the robot's velocity as the temporal edge, each human's
position relative to the robot as a spatial edge, after resets and steps alike."""

import math
from pathlib import Path

import numpy as np

from crowdsim_py import SRNN_INPUT_SPEC, VecCrowdEnv

DSRNN = (Path(__file__).resolve().parents[3] / "scenarios" / "dsrnn.toml").read_text()


def check_against_raw_state(env, x):
    for i in range(env.num_envs):
        raw = env.raw_state(i)
        px, py, vx, vy, radius, gx, gy, v_pref = raw["robot"]
        np.testing.assert_allclose(x["robot_node"][i], [px - gx, py - gy, radius, 0, 0, v_pref, math.pi / 2], atol=1e-5)
        np.testing.assert_allclose(x["temporal_edges"][i], [vx, vy], atol=1e-6)
        np.testing.assert_allclose(x["spatial_edges"][i], raw["humans"][:, :2] - [px, py], atol=1e-5)
        np.testing.assert_array_equal(x["human_ids"][i], raw["human_ids"])


def test_layout_after_reset_and_steps_in_the_dsrnn_scene():
    assert SRNN_INPUT_SPEC == "salm-srnn-input/1"
    env = VecCrowdEnv(3, task="p2p", guidance_conditioned=False, scenario_toml=DSRNN)
    env.reset(seed=1000)
    x = env.srnn_input()
    assert {k: v.shape for k, v in x.items()} == {
        "robot_node": (3, 7), "temporal_edges": (3, 2), "spatial_edges": (3, 5, 2), "human_ids": (3, 5)}
    assert x["robot_node"].dtype == np.float32 and x["human_ids"].dtype == np.uint32
    check_against_raw_state(env, x)
    for _ in range(6):
        env.step_velocity(np.array([[0.5, 0.2], [-0.3, 0.4], [0.0, -0.6]]))
        check_against_raw_state(env, env.srnn_input())
    # The robot moved at the commanded velocity, so the temporal edge carries it.
    np.testing.assert_allclose(env.srnn_input()["temporal_edges"][0], [0.5, 0.2], atol=1e-6)
