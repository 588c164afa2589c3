"""The binding's contract, numpy + gymnasium only: shapes and dtypes of the policy input, determinism
for a seed, the vector env replaying the single env's episodes, gymnasium's env checker, the scenario
mix, and refusals of bad input."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import crowdsim_py
from crowdsim_py import F_G, F_H, F_R, H, N_MAX, CrowdEnv, VecCrowdEnv


def rollout(env, seed, steps, action_seed=0):
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        trace.append((obs, r, term, trunc, info["outcome"]))
        if term or trunc:
            break
    return trace


def flatten(trace):
    out = []
    for item in trace:
        obs = item[0] if isinstance(item, tuple) else item
        out.extend(np.concatenate([v.ravel() for v in obs.values()]).tolist())
        if isinstance(item, tuple):
            out.extend([item[1], item[2], item[3], item[4]])
    return out


def test_feature_constants_match_the_documented_layout():
    assert crowdsim_py.FEATURE_SPEC == "salm-rlnm-features/1"
    assert (H, N_MAX, F_H, F_R, F_G) == (5, 12, 9, 6, 6)


def test_observation_shapes_and_dtypes():
    env = CrowdEnv(task="p2p")
    obs, info = env.reset(seed=1)
    assert obs["human"].shape == (H, N_MAX, F_H)
    assert obs["mask"].shape == (H, N_MAX)
    assert obs["robot"].shape == (F_R,)
    assert obs["guidance"].shape == (F_G,)
    for v in obs.values():
        assert v.dtype == np.float32
        assert np.isfinite(v).all()
    # One observation so far: only the latest step is filled; 11 humans in the default scenario.
    assert obs["mask"][:-1].sum() == 0
    assert obs["mask"][-1].sum() == 11
    assert obs["guidance"][3] == 1.0  # task one-hot: P2P
    obs, reward, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert isinstance(reward, float)
    assert obs["mask"][-2].sum() == 11
    assert info["outcome_name"] == "running"


def test_gymnasium_env_checker_accepts_the_env():
    check_env(CrowdEnv(task="mixed", randomize_guidance=0.5), skip_render_check=True)


def test_the_same_seed_gives_the_same_episode():
    a = flatten(rollout(CrowdEnv(task="mixed"), seed=7, steps=60))
    b = flatten(rollout(CrowdEnv(task="mixed"), seed=7, steps=60))
    c = flatten(rollout(CrowdEnv(task="mixed"), seed=9, steps=60))
    assert a == b
    assert a != c


def test_the_vector_env_steps_the_same_episodes_as_single_envs():
    n, seed, steps = 3, 40, 25
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    vec = VecCrowdEnv(n, task="mixed", randomize_guidance=0.5)
    vobs, _ = vec.reset(seed=seed)
    singles = [CrowdEnv(task="mixed", randomize_guidance=0.5) for _ in range(n)]
    sobs = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    alive = [True] * n
    for t in range(steps):
        for i in range(n):
            if alive[i]:
                for k in vobs:
                    np.testing.assert_array_equal(vobs[k][i], sobs[i][k])
        vobs, vr, vterm, vtrunc, vinfo = vec.step(actions[t])
        for i, e in enumerate(singles):
            if not alive[i]:
                continue
            sobs[i], r, term, trunc, _ = e.step(actions[t, i])
            assert vr[i] == np.float32(r)
            assert vterm[i] == term and vtrunc[i] == trunc
            alive[i] = not (term or trunc)


def test_the_vector_env_auto_resets_and_reports_the_finished_episode():
    vec = VecCrowdEnv(2, task="p2p")
    vec.reset(seed=0)
    finished = []
    for _ in range(250):
        # Straight at the target at full speed: every episode ends (success, collision or timeout).
        _, reward, term, trunc, info = vec.step(np.tile([1.0, 0.0], (2, 1)))
        for i in np.flatnonzero(term | trunc):
            finished.append((int(i), int(info["episode_seed"][i]), int(info["outcome"][i]), int(info["episode_length"][i])))
    # Env i runs seeds i, i + 2, i + 4, ... one after the other.
    for env in (0, 1):
        seeds = [s for i, s, _, _ in finished if i == env]
        assert len(seeds) >= 1
        assert seeds == [env + 2 * k for k in range(len(seeds))]
    assert all(o in (1, 2, 3) for _, _, o, _ in finished)
    assert all(1 <= length <= 200 for _, _, _, length in finished)
    assert reward.dtype == np.float32 and term.dtype == np.bool_


def test_the_navistar_variant_sees_fixed_guidance():
    env = CrowdEnv(task="p2p", guidance_conditioned=False, randomize_guidance=1.0)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        assert obs["guidance"][0] == np.float32(0.4) and obs["guidance"][1] == 1.0
        g = json.loads(env.guidance())
        assert g["social_distance_m"] == 0.4 and g["max_speed"] == 1.0


def test_randomized_guidance_reaches_the_features():
    env = CrowdEnv(task="p2p", randomize_guidance=1.0)
    seen = {round(float(env.reset(seed=s)[0]["guidance"][0]), 1) for s in range(30)}
    assert len(seen) > 4


def test_bad_input_is_refused():
    env = CrowdEnv(task="p2p")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(ValueError):
        CrowdEnv(task="walk")
    with pytest.raises(ValueError):
        CrowdEnv(reward={"sucess": 1.0})
    vec = VecCrowdEnv(2)
    vec.reset(seed=0)
    with pytest.raises(ValueError):
        vec.step(np.zeros((3, 2), np.float32))


def test_stepping_a_finished_episode_is_an_error():
    env = CrowdEnv(task="p2p")
    env.reset(seed=0)
    done = False
    for _ in range(300):
        _, _, term, trunc, _ = env.step(np.array([1.0, 0.0], np.float32))
        if term or trunc:
            done = True
            break
    assert done
    with pytest.raises(RuntimeError):
        env.step(np.zeros(2, np.float32))


def test_a_scenario_mix_draws_each_episode_and_is_checked():
    mix = {"humans": [0, 20], "radius": [2, 9], "user_probability": 0.0}
    vec = VecCrowdEnv(256, task="p2p", scenario_mix=mix)
    obs, _ = vec.reset(seed=3)
    in_view = obs["mask"][:, -1].sum(-1)
    assert (in_view == 0).any() and (in_view == N_MAX).any()
    empty = np.flatnonzero(in_view == 0)[0]
    assert (obs["human"][empty] == 0).all() and np.isfinite(obs["robot"][empty]).all()
    # No user in these P2P scenes; the goal distance is the drawn diameter, 4 to 18 m.
    trips = [np.linalg.norm(vec.raw_state(i)["robot"][[0, 1]] - vec.raw_state(i)["robot"][[5, 6]]) for i in range(256)]
    assert min(trips) < 5.0 and max(trips) > 17.0
    assert all(vec.raw_state(i)["humans"].shape[0] <= 20 for i in range(256))
    again, _ = VecCrowdEnv(256, task="p2p", scenario_mix=mix).reset(seed=3)
    np.testing.assert_array_equal(again["mask"], obs["mask"])
    for bad in ({"humans": [5, 2]}, {"radius": [1, 9]}, {"user_probability": 2.0}, {"crowd": 3}, {"humans": [1]}):
        with pytest.raises(ValueError):
            VecCrowdEnv(2, scenario_mix=bad)
