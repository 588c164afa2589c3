"""Tests of training/cadrl.py (need torch; `python -m pytest -q training/test_cadrl.py`): the joint state
and action set the server must rebuild, the lookahead's reward against the simulator's collision
judge, its decisions against the parity fixture, the value targets, and that a resumed run equals an
uninterrupted one."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import cadrl

SCENE = Path(cadrl.ROOT / "scenarios" / "crowdnav.toml").read_text()


def params():
    return cadrl.Params(cadrl.parse_args(["train"]), 0.25)


def test_action_set_order_and_speeds():
    a = cadrl.action_set(1.0)
    assert a.shape == (81, 2)
    assert (a[0] == 0).all()
    speeds = [(math.exp((j + 1) / 5) - 1) / (math.e - 1) for j in range(5)]
    for k in range(16):
        for j in range(5):
            th = 2 * math.pi * k / 16
            np.testing.assert_allclose(a[1 + 5 * k + j], [speeds[j] * math.cos(th), speeds[j] * math.sin(th)], atol=1e-15)
    np.testing.assert_allclose(cadrl.action_set(0.5), 0.5 * a)


def test_joint_state_of_a_hand_made_case():
    # Robot at (0, -4) heading for (0, 4) (goal frame x = world +y), moving (0.5, 0) = goal-frame (0, -0.5);
    # a human 1 m to the world +x of it (the robot's right: goal-frame y = -1) walking (0, 1) = goal-frame (1, 0).
    robot = np.array([0.0, -4.0, 0.5, 0.0, 0.3, 0.0, 4.0, 1.0])
    human = np.array([1.0, -4.0, 0.0, 1.0, 0.25])
    js = cadrl.cadrl_joint_states(robot, human[None])[0]
    np.testing.assert_allclose(js, [8.0, 1.0, 0.0, 0.3, 0.0, -0.5, 0.0, -1.0, 1.0, 0.0, 0.25, 1.0, 0.55], atol=1e-7)


def test_joint_state_is_invariant_to_rotating_and_shifting_the_world():
    rng = np.random.default_rng(0)
    robot = np.array([0.3, -1.0, 0.2, 0.7, 0.3, 2.0, 3.0, 1.0])
    humans = np.column_stack([rng.normal(size=(4, 4)), np.full(4, 0.3)])
    a, sh = 0.7, np.array([5.0, -2.0])
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    r2 = robot.copy()
    r2[0:2], r2[2:4], r2[5:7] = R @ robot[0:2] + sh, R @ robot[2:4], R @ robot[5:7] + sh
    h2 = humans.copy()
    h2[:, 0:2], h2[:, 2:4] = humans[:, 0:2] @ R.T + sh, humans[:, 2:4] @ R.T
    np.testing.assert_allclose(cadrl.cadrl_joint_states(robot, humans), cadrl.cadrl_joint_states(r2, h2), atol=1e-6)


def test_lookahead_reward_prices_collision_goal_and_discomfort():
    p = params()
    acts = cadrl.action_set(1.0)
    # A human right ahead (world +y), standing: full speed ahead collides; stopping is free.
    robot = np.array([0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0])
    human = np.array([[0.0, 0.8, 0.0, 0.0, 0.3]])
    gap = cadrl.closest_gap(robot, human, acts, 0.25).min(axis=1)
    reached = np.zeros(81, bool)
    r = cadrl.step_reward(gap, reached, p)
    ahead = 1 + 5 * 4 + 4  # heading pi/2, speed 1
    assert r[ahead] == -0.25 and r[0] == 0.0
    # 0.1 m gap after a stop: discomfort (0.1 - 0.2) * 0.5 * 0.25
    human = np.array([[0.0, 0.7, 0.0, 0.0, 0.3]])
    g = cadrl.closest_gap(robot, human, acts[:1], 0.25)[0, 0]
    assert abs(g - 0.1) < 1e-12
    assert abs(cadrl.step_reward(np.array([g]), np.array([False]), p)[0] - (-0.1 * 0.5 * 0.25)) < 1e-12
    # The goal within reach: +1.
    assert cadrl.step_reward(np.array([3.0]), np.array([True]), p)[0] == 1.0


def test_lookahead_collisions_are_the_simulators():
    p = params()
    env = cadrl.CrowdEnv(task="p2p", scenario_toml=SCENE)
    acts = cadrl.action_set(1.0)
    rng = np.random.default_rng(1)
    agree = 0
    for seed in range(40):
        env.reset(seed=seed)
        while True:
            s = env.raw_state()
            v = acts[21] if rng.random() < 0.6 else acts[rng.integers(81)]
            predicted = cadrl.closest_gap(s["robot"], s["humans"], v[None], 0.25).min() < 0
            _, _, term, trunc, info = env.step_velocity(v)
            assert predicted == (info["outcome"] == 2)
            agree += 1
            if term or trunc:
                break
    assert agree > 500


def test_value_targets():
    gb = 0.9 ** 0.25
    np.testing.assert_allclose(cadrl.il_values([0.0, -0.01, 1.0], gb), [gb * -0.01 + gb**2, -0.01 + gb, 1.0])
    net = cadrl.ValueNetwork()
    states = [np.random.default_rng(k).normal(size=13) for k in range(4)]  # s_0..s_2 and the final s_3
    with torch.no_grad():
        v = net(torch.tensor(np.stack(states[1:]), dtype=torch.float32)).numpy()[:, 0]
    np.testing.assert_allclose(cadrl.rl_values(states, [0.0, -0.01, -0.25], net, gb),
                               [gb * v[0], -0.01 + gb * v[1], -0.25], rtol=1e-6)
    # A time-out is a cut, not an end: its last step bootstraps from the state after it.
    np.testing.assert_allclose(cadrl.rl_values(states, [0.0, -0.01, 0.0], net, gb, bootstrap_last=True),
                               [gb * v[0], -0.01 + gb * v[1], gb * v[2]], rtol=1e-6)


def test_a_resumed_run_equals_an_uninterrupted_one(tmp_path):
    base = ["train", "--il-episodes", "20", "--il-epochs", "2", "--train-batches", "5", "--log-interval", "10",
            "--evaluation-interval", "0", "--checkpoint-interval", "10", "--target-update-interval", "7"]
    cadrl.main(base + ["--run-dir", str(tmp_path / "a"), "--rl-episodes", "20"])
    cadrl.main(base + ["--run-dir", str(tmp_path / "b"), "--rl-episodes", "10"])
    cadrl.main(base + ["--run-dir", str(tmp_path / "b"), "--rl-episodes", "20", "--resume"])
    a = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=False)
    b = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=False)
    assert a["state"]["episode"] == b["state"]["episode"] == 20
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert torch.equal(a["memory"]["states"], b["memory"]["states"])


def test_greedy_policy_stops_at_the_goal_and_handles_no_humans():
    pol = cadrl.Lookahead(cadrl.ValueNetwork(), params())
    at_goal = np.array([0.0, 3.9, 0.0, 1.0, 0.3, 0.0, 4.0, 1.0])
    assert pol.act(at_goal, np.zeros((0, 5))) == -1
    far = np.array([0.0, -4.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0])
    np.testing.assert_allclose(pol.velocity(pol.act(far, np.zeros((0, 5)))), [0.0, 1.0], atol=1e-12)


@pytest.mark.parametrize("n", [1, 5])
def test_scores_have_one_entry_per_action(n):
    pol = cadrl.Lookahead(cadrl.ValueNetwork(), params())
    pol.ensure_actions(1.0)
    robot = np.array([0.0, -4.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0])
    humans = np.column_stack([np.random.default_rng(n).uniform(-3, 3, (n, 4)), np.full(n, 0.3)])
    scores, rewards, vmin = pol.scores(robot, humans)
    assert scores.shape == rewards.shape == vmin.shape == (81,)
    np.testing.assert_allclose(scores, rewards + 0.9 ** 0.25 * vmin)


def test_the_lookahead_rebuilds_the_fixtures_decisions():
    # tests/fixtures/cadrl_parity.json holds whole decisions of the committed model (checkpoints/cadrl.pt)
    # in the CrowdNav test scene: the joint states fed to the network, each action's reward, min value and
    # score, and the chosen action.
    fixture = json.loads((cadrl.ROOT / "tests" / "fixtures" / "cadrl_parity.json").read_text())
    model, _ = cadrl.load_model(str(Path(cadrl.__file__).parent / "checkpoints" / "cadrl.pt"))
    fed = []

    def network(x):
        fed.append(x.numpy().copy())
        return model(x)

    pol = cadrl.Lookahead(network, params())
    for d in fixture["decisions"]:
        robot, humans = np.array(d["robot"]), np.array(d["humans"])
        pol.ensure_actions(float(robot[7]))
        np.testing.assert_allclose(pol.actions, fixture["actions"], atol=1e-15)
        scores, rewards, vmin = pol.scores(robot, humans)
        np.testing.assert_array_max_ulp(fed[-1], np.array(d["joint_states"], np.float32), maxulp=1)
        np.testing.assert_allclose(rewards, d["rewards"], atol=1e-12)
        np.testing.assert_allclose(vmin, d["min_values"], atol=1e-5)
        np.testing.assert_allclose(scores, d["scores"], atol=1e-5)
        assert pol.act(robot, humans) == d["action"]
    assert len(fed) >= 8
