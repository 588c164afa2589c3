"""Raw agent states, world-velocity steps and baseline commands: what policies working on raw states
(CADRL, training/cadrl.py) use instead of the feature tensors."""

from pathlib import Path

import numpy as np
import pytest

from crowdsim_py import CrowdEnv, VecCrowdEnv

CROWDNAV = (Path(__file__).resolve().parents[3] / "scenarios" / "crowdnav.toml").read_text()


def one_human(text: str = CROWDNAV) -> str:
    return text.replace("humans = 5", "humans = 1")


def test_raw_state_layout_in_the_crowdnav_scene():
    env = CrowdEnv(task="p2p", scenario_toml=CROWDNAV)
    env.reset(seed=1000)
    s = env.raw_state()
    assert s["robot"].dtype == np.float64 and s["robot"].shape == (8,)
    np.testing.assert_allclose(s["robot"], [0.0, -4.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0])
    assert s["humans"].shape == (5, 5)
    assert (s["humans"][:, 4] == 0.3).all()
    assert (s["humans"][:, 2:4] == 0.0).all()  # everyone starts at rest
    np.testing.assert_allclose(np.linalg.norm(s["humans"][:, :2], axis=1), 4.0, atol=0.75)  # on the circle, jittered
    assert s["human_ids"].tolist() == [0, 1, 2, 3, 4]
    assert (s["t"], s["time_step"]) == (0.0, 0.25)


def test_step_velocity_moves_the_robot_by_velocity_times_dt_clamped_to_v_pref():
    env = CrowdEnv(task="p2p", scenario_toml=one_human())
    env.reset(seed=3)
    _, reward, term, trunc, info = env.step_velocity([0.3, 0.4])
    r = env.raw_state()["robot"]
    np.testing.assert_allclose(r[:4], [0.075, -3.9, 0.3, 0.4])
    assert info["outcome_name"] == "running" and not term and not trunc
    env.step_velocity([3.0, 4.0])  # 5 m/s asked, v_pref 1 given
    r2 = env.raw_state()["robot"]
    np.testing.assert_allclose(r2[2:4], [0.6, 0.8])
    np.testing.assert_allclose(r2[:2], r[:2] + 0.25 * np.array([0.6, 0.8]))
    assert env.raw_state()["t"] == 0.5


def test_step_velocity_replays_step_with_the_equivalent_action():
    # The goal is straight up from the start, so the target frame's x axis is world +y.
    a, b = CrowdEnv(task="p2p", scenario_toml=CROWDNAV), CrowdEnv(task="p2p", scenario_toml=CROWDNAV)
    a.reset(seed=1001)
    b.reset(seed=1001)
    ra, rb = a.step(np.array([1.0, 0.0], np.float32)), b.step_velocity([0.0, 1.0])
    assert ra[1:4] == rb[1:4]
    for k in ("robot", "humans"):
        np.testing.assert_allclose(a.raw_state()[k], b.raw_state()[k], atol=1e-12)


def test_orca_baseline_command_is_bounded_and_reaches_the_goal():
    outcomes = []
    for seed in range(10):
        env = CrowdEnv(task="p2p", scenario_toml=one_human())
        env.reset(seed=seed)
        for _ in range(200):
            v = env.baseline_velocity("orca", safety_space=0.15)
            assert v.shape == (2,) and np.isfinite(v).all()
            assert np.linalg.norm(v) <= 1.0 + 1e-9
            _, _, term, trunc, info = env.step_velocity(v)
            if term or trunc:
                outcomes.append(info["outcome_name"])
                break
    assert outcomes.count("success") >= 8, outcomes


def test_safety_space_is_what_the_baseline_sees_and_bad_names_are_refused():
    env = CrowdEnv(task="p2p", scenario_toml=CROWDNAV)
    env.reset(seed=1000)
    for _ in range(8):
        env.step_velocity(env.baseline_velocity("orca"))
    plain, wide = env.baseline_velocity("orca"), env.baseline_velocity("orca", safety_space=0.5)
    assert not np.allclose(plain, wide)
    assert np.isfinite(env.baseline_velocity("social-force")).all()
    with pytest.raises(ValueError, match="unknown baseline"):
        env.baseline_velocity("nope")
    with pytest.raises(ValueError, match="safety_space"):
        env.baseline_velocity("orca", safety_space=-0.1)


def test_the_vector_env_gives_each_env_its_own_raw_state():
    vec = VecCrowdEnv(3, task="p2p", scenario_toml=CROWDNAV)
    vec.reset(seed=1000)
    vec.step_velocity(np.array([[0.0, 1.0], [1.0, 0.0], [0.0, 0.0]]))
    for i in range(3):
        single = CrowdEnv(task="p2p", scenario_toml=CROWDNAV)
        single.reset(seed=1000 + i)
        single.step_velocity([[0.0, 1.0], [1.0, 0.0], [0.0, 0.0]][i])
        for k in ("robot", "humans"):
            np.testing.assert_array_equal(vec.raw_state(i)[k], single.raw_state()[k])
        np.testing.assert_array_equal(vec.baseline_velocity(i), single.baseline_velocity())
    with pytest.raises(ValueError):
        vec.raw_state(3)
    with pytest.raises(ValueError, match="shape"):
        vec.step_velocity(np.zeros((2, 2)))
