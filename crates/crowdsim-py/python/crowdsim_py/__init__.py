"""crowdsim as gymnasium environments for training the SALM RLNM.

`CrowdEnv` is a `gymnasium.Env` (one episode at a time); `VecCrowdEnv` steps `n` episodes per call in
Rust with auto-reset. Both return the policy input exactly as `crowdsim::features` computes it for the
server (layout documented there): a dict of float32 arrays `human [H, N_MAX, F_H]`, `mask [H, N_MAX]`,
`robot [F_R]`, `guidance [F_G]` (with a leading batch axis in the vector env). Actions are `[ax, ay]` in
[-1, 1], in the frame whose x axis points at the navigation target, scaled by the speed limit.

For policies that work on raw agent states (CADRL, training/cadrl.py) both envs also give
`raw_state()` (world-frame robot and human states, the navigation target, v_pref), take world
velocities in `step_velocity()`, and give a baseline's command for the current observation in
`baseline_velocity()` (the `orca` demonstrator of imitation learning). For the SRNN baseline
(training/srnn.py) `VecCrowdEnv.srnn_input()` gives DS-RNN's robot node and edges as
`crowdsim::srnn` builds them for the server. CADRL's network input is `cadrl_joint_states()` and
`cadrl_lookahead_rows()`, the joint states `crowdsim::cadrl` builds for the server, of robot and human
states in `raw_state()`'s layout.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np

from ._native import (
    ACTION_DIM,
    CADRL_JOINT_STATE_DIM,
    CADRL_JOINT_STATE_SPEC,
    F_G,
    F_H,
    F_R,
    FEATURE_SPEC,
    H,
    N_MAX,
    SRNN_INPUT_SPEC,
    NativeVecEnv,
    cadrl_joint_states,
    cadrl_lookahead_rows,
)

__all__ = [
    "CrowdEnv",
    "VecCrowdEnv",
    "FEATURE_SPEC",
    "H",
    "N_MAX",
    "F_H",
    "F_R",
    "F_G",
    "ACTION_DIM",
    "SRNN_INPUT_SPEC",
    "CADRL_JOINT_STATE_SPEC",
    "CADRL_JOINT_STATE_DIM",
    "cadrl_joint_states",
    "cadrl_lookahead_rows",
    "OUTCOMES",
    "observation_space",
]

#: `info["outcome"]` codes.
OUTCOMES = {0: "running", 1: "success", 2: "collision", 3: "timeout", 4: "lost_user", 5: "error"}


def observation_space() -> gym.spaces.Dict:
    """The space of one observation (no batch axis)."""
    inf = np.float32(np.inf)
    return gym.spaces.Dict(
        {
            "human": gym.spaces.Box(-inf, inf, (H, N_MAX, F_H), np.float32),
            "mask": gym.spaces.Box(0.0, 1.0, (H, N_MAX), np.float32),
            "robot": gym.spaces.Box(-inf, inf, (F_R,), np.float32),
            "guidance": gym.spaces.Box(-inf, inf, (F_G,), np.float32),
        }
    )


def _action_space() -> gym.spaces.Box:
    return gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)


def _first(batched):
    """Env 0 of a batched `(obs, reward, terminated, truncated, info)` step result, as plain values."""
    obs, reward, terminated, truncated, info = batched
    info = {k: v[0].item() for k, v in info.items()}
    info["outcome_name"] = OUTCOMES[info["outcome"]]
    return (
        {k: v[0] for k, v in obs.items()},
        float(reward[0]),
        bool(terminated[0]),
        bool(truncated[0]),
        info,
    )


class CrowdEnv(gym.Env):
    """One crowd-navigation episode at a time (P2P, HF or mixed), the reward in `RewardConfig`.

    Keyword arguments are those of `VecCrowdEnv` except `n` and `autoreset`.
    """

    metadata = {"render_modes": []}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__()
        self._native = NativeVecEnv(1, autoreset=False, **kwargs)
        self.observation_space = observation_space()
        self.action_space = _action_space()
        self._next_seed: Optional[int] = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is None:
            # Without a seed, draw one from the env's own generator (seeded by the last reset(seed)).
            seed = int(self.np_random.integers(0, 2**63 - 1))
        obs = self._native.reset(int(seed))
        return {k: v[0] for k, v in obs.items()}, {"seed": int(seed)}

    def step(self, action):
        action = np.asarray(action, dtype=np.float32).reshape(1, ACTION_DIM)
        return _first(self._native.step(action))

    def guidance(self) -> str:
        """The guidance the policy is conditioned on now, as JSON."""
        return self._native.guidance_json(0)

    def raw_state(self) -> dict:
        """Raw agent states now, world frame, SI units: `robot` float64 [8] (px, py, vx, vy, radius,
        gx, gy, v_pref; gx, gy the navigation target, NaN without one), `humans` float64 [N, 5] (px, py,
        vx, vy, radius, by tracking id), `human_ids` uint32 [N], `t` and `time_step` (s)."""
        return self._native.raw_state(0)

    def baseline_velocity(self, name: str = "orca", safety_space: float = 0.0) -> np.ndarray:
        """World velocity (m/s) the baseline `name` commands now, under the env's ground-truth guidance;
        `safety_space` (m) is added to every radius it sees."""
        return np.array(self._native.baseline_velocity(0, name, float(safety_space)))

    def step_velocity(self, velocity):
        """`step` with a world velocity (m/s, clamped by the env to the robot's v_pref) instead of a
        policy action."""
        velocity = np.asarray(velocity, dtype=np.float64).reshape(1, 2)
        return _first(self._native.step_velocity(velocity))


class VecCrowdEnv:
    """`n` episodes stepped together in Rust, auto-reset (the obs of a finished env is the first of its
    next episode; `info` describes the step that ended the old one).

    Args: n; task ("p2p", "hf", "mixed": P2P on even seeds, HF on odd); guidance_conditioned (False:
    the NaviSTAR variant, fixed social distance 0.4 and speed 1.0 in features and reward);
    randomize_guidance (chance an episode's initial social distance, speed, norm are re-drawn);
    scenario_toml (a scenario file's text; default circle crossing); reward (dict of weights);
    scenario_mix (each episode's scene drawn around the scenario: a dict with `humans` [min, max]
    pedestrians, `radius` [min, max] metres, `user_probability`, the chance a P2P episode has the user;
    `crowdsim::scenario::ScenarioMix`).
    Env `i`'s `k`-th episode after `reset(seed)` runs seed `seed + i + k * n`.
    """

    def __init__(self, n: int, autoreset: bool = True, **kwargs: Any) -> None:
        self._native = NativeVecEnv(n, autoreset=autoreset, **kwargs)
        self.num_envs = n
        self.single_observation_space = observation_space()
        self.single_action_space = _action_space()

    def reset(self, seed: int = 0):
        return self._native.reset(int(seed)), {}

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, ACTION_DIM)
        return self._native.step(actions)

    def guidance(self, i: int) -> str:
        return self._native.guidance_json(i)

    def raw_state(self, i: int) -> dict:
        """Env `i`'s raw agent states (see `CrowdEnv.raw_state`)."""
        return self._native.raw_state(i)

    def baseline_velocity(self, i: int, name: str = "orca", safety_space: float = 0.0) -> np.ndarray:
        """Env `i`'s baseline command (see `CrowdEnv.baseline_velocity`)."""
        return np.array(self._native.baseline_velocity(i, name, float(safety_space)))

    def step_velocity(self, velocities):
        """`step` with world velocities `[n, 2]` (m/s)."""
        velocities = np.asarray(velocities, dtype=np.float64).reshape(self.num_envs, 2)
        return self._native.step_velocity(velocities)

    def srnn_input(self) -> dict:
        """Every env's SRNN input now (`crowdsim::srnn`): float32 `robot_node [n, 7]` (px - gx,
        py - gy, radius, 0, 0, v_pref, theta), `temporal_edges [n, 2]` (the robot's velocity),
        `spatial_edges [n, N, 2]` (each human's position minus the robot's, by tracking id) and
        uint32 `human_ids [n, N]`. Call it after `reset` or `step`; with auto-reset it describes the
        new episode of an env that just finished."""
        return self._native.srnn_input()
