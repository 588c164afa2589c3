"""CADRL (Chen et al., ICRA 2017) as CrowdNav (vita-epfl/CrowdNav) trains it, on crowdsim.

A value network V(joint state) of one robot and ONE human; the robot acts by a one-step lookahead over
a fixed set of 81 holonomic velocities, scoring each by the one-step reward plus the discounted
value of the worst (lowest-valued) human after the step. Training: imitation learning of the ORCA
robot (value targets are the demonstrations' discounted returns), then value-based RL with an
epsilon-greedy lookahead policy, experience replay and a target network. Training episodes have ONE
human (CrowdNav trains CADRL with one human since it is not `multiagent_training`); evaluation is
CrowdNav's test, `scenarios/crowdnav.toml` with 5 humans (the robot invisible to them).

    python cadrl.py train --run-dir runs/cadrl          # IL then RL, CrowdNav's defaults
    python cadrl.py train --run-dir runs/cadrl --resume # continue a killed run from its checkpoint
    python cadrl.py eval --checkpoint runs/cadrl/checkpoint.pt   # 500 episodes, seeds 1000..1499
    python cadrl.py slim --checkpoint runs/cadrl/checkpoint.pt --out checkpoints/cadrl.pt  # no replay memory
    python export_cadrl.py --checkpoint ... --out ../models/cadrl.onnx --fixtures ../tests/fixtures/cadrl_parity.json

A run writes into --run-dir: `checkpoint.pt` (everything needed to resume: phase, episode, weights,
target network, optimizer, replay memory, RNG states, the curve so far) every --checkpoint-interval
RL episodes and after IL, `curve.csv` (one row per --log-interval RL episodes, plus validation
rows), `curve.png`, `config.json`, `train-scenario.toml` and `eval.json` after `eval`.

# The joint state (`JOINT_STATE_SPEC` = "salm-cadrl-joint-state/1")

Inputs, world frame, SI units (metres, m/s, radians):
  robot: px, py, vx, vy (its velocity now: the last command as executed), r (radius),
         gx, gy (goal), v_pref (preferred = maximum speed)
  human: hx, hy, hvx, hvy (its velocity now, as observed), hr (radius)

rot = atan2(gy - py, gx - px); c = cos(rot), s = sin(rot). The 13 numbers, in this order (CrowdNav's
`CADRL.rotate` for a holonomic robot):
   0 dg     = |(gx - px, gy - py)|                  distance to the goal
   1 v_pref
   2 theta  = 0                                     (unused for a holonomic robot)
   3 r
   4 vx'    =  vx * c + vy * s                      robot velocity in the goal frame
   5 vy'    =  vy * c - vx * s
   6 px1    =  (hx - px) * c + (hy - py) * s        human position relative to the robot, goal frame
   7 py1    =  (hy - py) * c - (hx - px) * s
   8 vx1    =  hvx * c + hvy * s                    human velocity, goal frame
   9 vy1    =  hvy * c - hvx * s
  10 r1     = hr
  11 da     = |(px - hx, py - hy)|                  centre distance
  12 r_sum  = r + hr
crowdsim builds them (`crowdsim::cadrl`, the server's code, through the binding's `cadrl_joint_states`
and `cadrl_lookahead_rows`) in float64 and hands them as float32, the network's input: batch
[N, 13] -> [N, 1].

# The 81 actions (`action_set`)

World-frame velocities (not goal-frame: CrowdNav's holonomic ActionXY). Speeds
s_j = (exp((j + 1) / 5) - 1) / (e - 1) * v_pref for j = 0..4 (0.1289, 0.2862, 0.4785, 0.7132, 1.0
times v_pref; CrowdNav's `build_action_space`), headings theta_k = 2 pi k / 16 for k = 0..15.
Index 0 is (0, 0); index 1 + 5 k + j is (s_j cos theta_k, s_j sin theta_k).

# One decision (`lookahead`)

dt = the time step (0.25 s), gamma = 0.9, gamma_bar = gamma ** (dt * v_pref).
If |(gx - px, gy - py)| < r the robot stops (0, 0). Otherwise for every action a = (ax, ay):
  next robot: px' = px + ax dt, py' = py + ay dt, vx' = ax, vy' = ay (r, gx, gy, v_pref unchanged)
  next human i (constant velocity): hx' = hx + hvx dt, hy' = hy + hvy dt, velocity and radius unchanged
  joint states: the 13 numbers above of (next robot, next human i) for each human i: 81 x N rows, row
                a * N + i, one batched network call
  reward(a): with d_i = the distance from the origin to the segment from (hx - px, hy - py) to
             (hx - px, hy - py) + (hvx - ax, hvy - ay) dt, minus r + hr (closest approach over the
             step of the CURRENT states, the human at its current velocity), dmin = min_i d_i:
             -0.25 if dmin < 0 (collision); else 1 if |(gx - px', gy - py')| < r (goal reached);
             else (dmin - 0.2) * 0.5 * dt if dmin < 0.2 (discomfort); else 0
  score(a) = reward(a) + gamma_bar * min_i V(joint state of a and human i)
The action with the highest score wins (the first one on ties, in index order). With no human at
all there is nothing to evaluate: this implementation then takes the action whose next position is
closest to the goal (CrowdNav never meets that case). In training, with probability epsilon an
action is drawn uniformly from the 81 instead.

# Training as CrowdNav does it (every number a flag)

Reward of an env step (CrowdNav's env): collision -0.25, success +1, discomfort
(dmin - 0.2) * 0.5 * dt when the closest approach over the step is under 0.2 m, timeout 0; the
simulator's `collision_check = "crowdnav"` judges collisions with the same closest approach.
IL: 3,000 episodes of the `orca` baseline (CrowdNav's ORCA robot) with safety_space 0.15 (added to
every radius it sees, CrowdNav's setting for an invisible robot); episodes that end in success or
collision go to the replay memory (capacity 100,000, oldest overwritten) with value target
sum_{t >= i} gamma ** ((t - i) dt v_pref) r_t (CrowdNav's explorer); 50 epochs of SGD (lr 0.01,
momentum 0.9, batch 100, MSE). RL: 10,000 episodes, epsilon 0.5 -> 0.1 linearly over 4,000 episodes;
success and collision episodes go to the same memory with targets r_i + gamma_bar V_target(s_{i+1})
(r_i at the last step); after every episode 100 batches of 100 sampled from the memory (SGD lr
0.001, momentum 0.9); the target network is copied every 50 episodes.

# Where this differs from CrowdNav

- The lookahead moves the humans at constant velocity. CrowdNav's default (`query_env = true`) asks
  its simulator for the humans' true next states instead, which a deployed robot cannot; with the
  robot invisible the two differ only by the humans' ORCA reaction to each other over one step.
- The lookahead's reward has no time-out clause (CrowdNav's env returns 0 for every action once
  24 s have passed; a server has no episode clock).
- Replay batches are drawn with replacement (CrowdNav: a fresh shuffle per batch, no repeats
  inside one batch of 100 out of 100,000; the difference is negligible).
- Episodes come from crowdsim's own generator (seeds --train-seed..), not CrowdNav's numpy seeds.
- Validation also runs the 5-human test scene on seeds 5000.. (CrowdNav validates on the training
  scene only); nothing is selected on it unless you pick a `val-<episode>.pt` yourself.
- `--store-timeouts` (off by default) is not CrowdNav's: it also learns from timed-out episodes.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import re
import subprocess
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from crowdsim_py import CADRL_JOINT_STATE_DIM as JOINT_STATE_DIM
from crowdsim_py import CADRL_JOINT_STATE_SPEC as JOINT_STATE_SPEC
from crowdsim_py import CrowdEnv, cadrl_joint_states, cadrl_lookahead_rows

ROOT = Path(__file__).resolve().parents[1]
OUTCOME_NAMES = {1: "success", 2: "collision", 3: "timeout", 4: "lost_user", 5: "error"}


# ---------------------------------------------------------------------------------------------------
# The policy: joint state, actions, lookahead


class ValueNetwork(nn.Module):
    """MLP 13 -> 150 -> 100 -> 100 -> 1, ReLU between layers, none after the last."""

    def __init__(self, dims=(150, 100, 100, 1)):
        super().__init__()
        layers, last = [], JOINT_STATE_DIM
        for k, d in enumerate(dims):
            layers.append(nn.Linear(last, d))
            if k < len(dims) - 1:
                layers.append(nn.ReLU())
            last = d
        self.value_network = nn.Sequential(*layers)

    def forward(self, state):
        return self.value_network(state)


def action_set(v_pref: float, speed_samples: int = 5, rotation_samples: int = 16) -> np.ndarray:
    """[1 + speeds * rotations, 2] world velocities: stop, then rotation-major, speed-minor."""
    speeds = [(math.exp((j + 1) / speed_samples) - 1) / (math.e - 1) * v_pref for j in range(speed_samples)]
    rotations = np.linspace(0, 2 * np.pi, rotation_samples, endpoint=False)
    out = [(0.0, 0.0)]
    for theta in rotations:
        for s in speeds:
            out.append((s * math.cos(theta), s * math.sin(theta)))
    return np.array(out, dtype=np.float64)


def closest_gap(robot: np.ndarray, humans: np.ndarray, velocities: np.ndarray, dt: float) -> np.ndarray:
    """Surface gap at the closest approach over one step, robot moving at each of `velocities`
    `[A, 2]`, each human at its current velocity: `[A, N]` (CrowdNav's collision check)."""
    rel_p = humans[None, :, 0:2] - robot[None, None, 0:2]  # [1, N, 2]
    rel_v = humans[None, :, 2:4] - velocities[:, None, :]  # [A, N, 2]
    seg = rel_v * dt
    len_sq = (seg**2).sum(-1)
    t = np.where(len_sq > 0, np.clip(-(rel_p * seg).sum(-1) / np.maximum(len_sq, 1e-300), 0.0, 1.0), 0.0)
    closest = rel_p + seg * t[..., None]
    return np.sqrt((closest**2).sum(-1)) - humans[None, :, 4] - robot[4]


def step_reward(dmin, reached, p):
    """CrowdNav's reward for one step (no timeout clause: the lookahead has no clock)."""
    return np.where(
        dmin < 0,
        p.collision_penalty,
        np.where(
            reached,
            p.success_reward,
            np.where(dmin < p.discomfort_dist, (dmin - p.discomfort_dist) * p.discomfort_penalty_factor * p.dt, 0.0),
        ),
    )


class Lookahead:
    """The CADRL decision rule for one robot (module docstring)."""

    def __init__(self, model: ValueNetwork, params):
        self.model = model
        self.p = params
        self.actions = None
        self.v_pref = None

    def ensure_actions(self, v_pref: float):
        if self.actions is None or v_pref != self.v_pref:
            self.actions = action_set(v_pref, self.p.speed_samples, self.p.rotation_samples)
            self.v_pref = v_pref

    def scores(self, robot: np.ndarray, humans: np.ndarray):
        """(scores [A], rewards [A], min values [A]) of every action from this state."""
        p, A = self.p, self.actions
        dt = p.dt
        n = humans.shape[0]
        gap = closest_gap(robot, humans, A, dt)
        dmin = gap.min(axis=1)
        next_robot = np.repeat(robot[None, :], len(A), axis=0)
        next_robot[:, 0:2] += A * dt
        next_robot[:, 2:4] = A
        reached = np.hypot(robot[5] - next_robot[:, 0], robot[6] - next_robot[:, 1]) < robot[4]
        reward = step_reward(dmin, reached, p)
        js = cadrl_lookahead_rows(robot, humans, A, dt)
        with torch.no_grad():
            v = self.model(torch.from_numpy(js)).numpy().reshape(len(A), n)
        vmin = v.min(axis=1).astype(np.float64)
        gamma_bar = p.gamma ** (dt * robot[7])
        return reward + gamma_bar * vmin, reward, vmin

    def act(self, robot: np.ndarray, humans: np.ndarray, epsilon: float = 0.0, rng=None) -> int:
        """Index into the action set (-1: stop at the goal)."""
        self.ensure_actions(float(robot[7]))
        if np.hypot(robot[5] - robot[0], robot[6] - robot[1]) < robot[4]:
            return -1
        if epsilon > 0.0 and rng.random() < epsilon:
            return int(rng.integers(len(self.actions)))
        if humans.shape[0] == 0:
            nxt = robot[None, 0:2] + self.actions * self.p.dt
            return int(np.argmin(np.hypot(robot[5] - nxt[:, 0], robot[6] - nxt[:, 1])))
        return int(np.argmax(self.scores(robot, humans)[0]))

    def velocity(self, index: int) -> np.ndarray:
        return np.zeros(2) if index < 0 else self.actions[index]


def env_reward(before: dict, velocity: np.ndarray, outcome: int, p) -> float:
    """CrowdNav's env reward for a step taken from `before` with `velocity`, the env's outcome."""
    if outcome == 2:
        return p.collision_penalty
    if outcome == 1:
        return p.success_reward
    if outcome == 3:
        return 0.0
    humans = before["humans"]
    if humans.shape[0] == 0:
        return 0.0
    dmin = float(closest_gap(before["robot"], humans, velocity[None, :], p.dt).min())
    if dmin < p.discomfort_dist:
        return (dmin - p.discomfort_dist) * p.discomfort_penalty_factor * p.dt
    return 0.0


# ---------------------------------------------------------------------------------------------------
# Episodes


def clamp(v: np.ndarray, v_pref: float) -> np.ndarray:
    n = float(np.hypot(v[0], v[1]))
    return v * (v_pref / n) if n > v_pref and n > 0 else v


def run_episode(env: CrowdEnv, seed: int, choose, p, record: bool):
    """One episode; `choose(state) -> world velocity`. Returns (outcome code, time, states, rewards),
    states being the joint states (robot, first human) before each step and, last, the one after
    the final step when `record` (so `len(states) == len(rewards) + 1`)."""
    env.reset(seed=seed)
    states, rewards = [], []
    while True:
        s = env.raw_state()
        v = clamp(np.asarray(choose(s), dtype=np.float64), float(s["robot"][7]))
        if record:
            states.append(cadrl_joint_states(s["robot"], s["humans"][:1])[0])
        _, _, term, trunc, info = env.step_velocity(v)
        outcome = info["outcome"]
        if record:
            rewards.append(env_reward(s, v, outcome, p))
        if term or trunc:
            end = env.raw_state()
            if record:
                states.append(cadrl_joint_states(end["robot"], end["humans"][:1])[0])
            return outcome, end["t"], states, rewards


class Memory:
    """CrowdNav's ReplayMemory: a ring of (joint state, value) pairs, the oldest overwritten."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.states = np.zeros((capacity, JOINT_STATE_DIM), np.float32)
        self.values = np.zeros((capacity, 1), np.float32)
        self.size = 0
        self.position = 0

    def push(self, states: np.ndarray, values: np.ndarray):
        for s, v in zip(states, values):
            self.states[self.position] = s
            self.values[self.position] = v
            self.position = (self.position + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def state_dict(self):
        return {
            "capacity": self.capacity,
            "size": self.size,
            "position": self.position,
            "states": torch.from_numpy(self.states[: self.size].copy()),
            "values": torch.from_numpy(self.values[: self.size].copy()),
        }

    def load_state_dict(self, d):
        self.__init__(d["capacity"])
        self.size, self.position = d["size"], d["position"]
        self.states[: self.size] = d["states"].numpy()
        self.values[: self.size] = d["values"].numpy()


def il_values(rewards, gamma_bar):
    """sum_{t >= i} gamma_bar ** (t - i) r_t for every i."""
    out, acc = np.zeros(len(rewards)), 0.0
    for i in range(len(rewards) - 1, -1, -1):
        acc = rewards[i] + gamma_bar * acc
        out[i] = acc
    return out


def rl_values(states, rewards, target: ValueNetwork, gamma_bar, bootstrap_last: bool = False):
    """r_i + gamma_bar V_target(s_{i+1}) for the `len(rewards)` steps (`states` holds one state more:
    the one after the last step); r_i alone at the last step (a terminal state) unless
    `bootstrap_last` (a time-out: the episode was cut, not ended)."""
    rewards = np.asarray(rewards, dtype=np.float64)
    out = rewards.copy()
    n = len(rewards) if bootstrap_last else len(rewards) - 1
    if n > 0:
        with torch.no_grad():
            nxt = target(torch.from_numpy(np.stack(states[1:n + 1]).astype(np.float32))).numpy()[:, 0]
        out[:n] += gamma_bar * nxt
    return out


# ---------------------------------------------------------------------------------------------------
# Training


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    def common(q):
        a = q.add_argument
        a("--threads", type=int, default=1, help="torch CPU threads (1 on a shared machine)")
        a("--scenario", default=str(ROOT / "scenarios" / "crowdnav.toml"),
          help="CrowdNav's test scene; training uses it with --train-humans humans")
        a("--gamma", type=float, default=0.9)
        a("--speed-samples", type=int, default=5)
        a("--rotation-samples", type=int, default=16)
        a("--success-reward", type=float, default=1.0)
        a("--collision-penalty", type=float, default=-0.25)
        a("--discomfort-dist", type=float, default=0.2)
        a("--discomfort-penalty-factor", type=float, default=0.5)

    t = sub.add_parser("train", help="IL then RL", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    common(t)
    a = t.add_argument
    a("--run-dir", default="runs/cadrl")
    a("--resume", action="store_true", help="continue from --run-dir/checkpoint.pt")
    a("--seed", type=int, default=1, help="torch init, epsilon draws, batch sampling")
    a("--train-humans", type=int, default=1, help="humans in the training scene (CrowdNav: 1 for CADRL)")
    a("--train-seed", type=int, default=100_000, help="first training episode seed (IL, then RL continue)")
    a("--mlp-dims", default="150,100,100,1")
    a("--il-episodes", type=int, default=3000)
    a("--il-policy", default="orca", help="crowdsim baseline demonstrating")
    a("--il-safety-space", type=float, default=0.15, help="added to every radius the demonstrator sees")
    a("--il-epochs", type=int, default=50)
    a("--il-lr", type=float, default=0.01)
    a("--rl-episodes", type=int, default=10_000)
    a("--rl-lr", type=float, default=0.001)
    a("--momentum", type=float, default=0.9)
    a("--batch-size", type=int, default=100)
    a("--train-batches", type=int, default=100, help="SGD batches after every RL episode")
    a("--capacity", type=int, default=100_000, help="replay memory size")
    a("--epsilon-start", type=float, default=0.5)
    a("--epsilon-end", type=float, default=0.1)
    a("--epsilon-decay", type=int, default=4000, help="RL episodes over which epsilon falls")
    a("--target-update-interval", type=int, default=50)
    a("--store-timeouts", action="store_true",
      help="also learn from timed-out episodes, bootstrapping the last step (CrowdNav keeps only success and "
           "collision episodes; off by default)")
    a("--checkpoint-interval", type=int, default=250, help="RL episodes between checkpoints")
    a("--log-interval", type=int, default=100, help="RL episodes per curve row")
    a("--evaluation-interval", type=int, default=1000,
      help="RL episodes between validations (CrowdNav: 1000); 0 turns them off")
    a("--val-episodes", type=int, default=100, help="episodes per validation (each scene)")
    a("--val-seed", type=int, default=0, help="first seed of the 1-human validation (CrowdNav's val)")
    a("--val5-seed", type=int, default=5000,
      help="first seed of the 5-human validation in the test scene (disjoint from the test seeds)")

    e = sub.add_parser("eval", help="greedy policy on the test scene",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    common(e)
    a = e.add_argument
    a("--checkpoint", required=True)
    a("--episodes", type=int, default=500)
    a("--seed", type=int, default=1000, help="first episode seed (CrowdNav's test cases are 1000 + i)")
    a("--humans", type=int, default=None, help="override the scene's human count")
    a("--out", default=None, help="JSON to write (default: eval.json beside the checkpoint)")
    sl = sub.add_parser("slim", help="a checkpoint without the replay memory (to commit; not resumable)")
    sl.add_argument("--checkpoint", required=True)
    sl.add_argument("--out", required=True)
    sl.add_argument("--config-out", default=None, help="also write the training config here as JSON")
    return p.parse_args(argv)


def slim(args):
    ckpt = torch.load(args.checkpoint, weights_only=False)
    keep = {k: ckpt[k] for k in ("model", "args", "config", "state") if k in ckpt}
    torch.save(keep, args.out)
    if args.config_out:
        Path(args.config_out).write_text(json.dumps(ckpt["config"], indent=2, sort_keys=True))
    print(f"wrote {args.out} ({Path(args.out).stat().st_size} bytes)")


def with_humans(text: str, n: int | None) -> str:
    if n is None:
        return text
    new, count = re.subn(r"(?m)^humans\s*=\s*\d+", f"humans = {n}", text)
    if count != 1:
        raise ValueError("the scenario must have exactly one `humans = N` line")
    return new


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=ROOT).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


class Params:
    """The numbers the lookahead and the reward need, from the args and the scene."""

    def __init__(self, args, dt: float):
        self.dt = dt
        self.gamma = args.gamma
        self.speed_samples = args.speed_samples
        self.rotation_samples = args.rotation_samples
        self.success_reward = args.success_reward
        self.collision_penalty = args.collision_penalty
        self.discomfort_dist = args.discomfort_dist
        self.discomfort_penalty_factor = args.discomfort_penalty_factor


def scene_time_step(text: str) -> float:
    import tomllib

    return float(tomllib.loads(text)["time_step"])


def evaluate(model, params, scenario_text, seeds, epsilon=0.0):
    env = CrowdEnv(task="p2p", scenario_toml=scenario_text)
    policy = Lookahead(model, params)
    counts = {"success": 0, "collision": 0, "timeout": 0, "other": 0}
    times = []
    for seed in seeds:
        def choose(s):
            return policy.velocity(policy.act(s["robot"], s["humans"]))

        outcome, t, _, _ = run_episode(env, seed, choose, params, record=False)
        name = OUTCOME_NAMES.get(outcome, "other")
        counts[name if name in counts else "other"] += 1
        if outcome == 1:
            times.append(t)
    n = len(seeds)
    return {
        "episodes": n,
        "first_seed": int(seeds[0]),
        "success": counts["success"] / n,
        "collision": counts["collision"] / n,
        "timeout": counts["timeout"] / n,
        "other": counts["other"] / n,
        "nav_time_success_s": float(np.mean(times)) if times else None,
    }


def sgd(model, lr, momentum):
    return torch.optim.SGD(model.parameters(), lr=lr, momentum=momentum)


def train(args):
    torch.set_num_threads(args.threads)
    run = Path(args.run_dir)
    run.mkdir(parents=True, exist_ok=True)
    test_text = Path(args.scenario).read_text()
    train_text = with_humans(test_text, args.train_humans)
    (run / "train-scenario.toml").write_text(train_text)
    dt = scene_time_step(train_text)
    params = Params(args, dt)
    dims = [int(x) for x in args.mlp_dims.split(",")]
    torch.manual_seed(args.seed)
    model = ValueNetwork(dims)
    memory = Memory(args.capacity)
    rng = np.random.default_rng(args.seed)
    ckpt_path = run / "checkpoint.pt"
    state = {"phase": "il", "episode": 0, "wall_s": 0.0, "il_wall_s": 0.0, "curve": [], "il_loss": None,
             "il_success": None}
    target = None
    optimizer = None
    if args.resume and ckpt_path.exists():
        ckpt = torch.load(ckpt_path, weights_only=False)
        model.load_state_dict(ckpt["model"])
        memory.load_state_dict(ckpt["memory"])
        rng.bit_generator.state = ckpt["rng"]
        torch.set_rng_state(ckpt["torch_rng"])
        state = ckpt["state"]
        if state["phase"] == "rl":
            target = ValueNetwork(dims)
            target.load_state_dict(ckpt["target"])
            optimizer = sgd(model, args.rl_lr, args.momentum)
            optimizer.load_state_dict(ckpt["optimizer"])
        print(f"resumed {ckpt_path}: phase {state['phase']}, RL episode {state['episode']}", flush=True)
    config = {**vars(args), "training_commit": git_commit(), "joint_state_spec": JOINT_STATE_SPEC,
              "time_step": dt, "train_scenario": train_text}
    (run / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True))
    gamma_bar_of = lambda v_pref: args.gamma ** (dt * v_pref)  # noqa: E731
    env = CrowdEnv(task="p2p", scenario_toml=train_text)

    def save():
        ckpt = {
            "model": model.state_dict(),
            "target": target.state_dict() if target is not None else None,
            "optimizer": optimizer.state_dict() if optimizer is not None else None,
            "memory": memory.state_dict(),
            "rng": rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "state": state,
            "args": vars(args),
            "config": config,
        }
        torch.save(ckpt, str(ckpt_path) + ".tmp")
        Path(str(ckpt_path) + ".tmp").replace(ckpt_path)

    # ---- imitation learning
    if state["phase"] == "il":
        t0 = time.time()
        opt = sgd(model, args.il_lr, args.momentum)
        outcomes = []
        for k in range(args.il_episodes):
            seed = args.train_seed + k
            outcome, _, states, rewards = run_episode(
                env, seed, lambda s: env.baseline_velocity(args.il_policy, args.il_safety_space), params, True)
            outcomes.append(outcome)
            if outcome in (1, 2):
                memory.push(np.stack(states[:-1]).astype(np.float32),
                            il_values(rewards, gamma_bar_of(float(env.raw_state()["robot"][7]))))
        il_success = outcomes.count(1) / len(outcomes)
        print(f"IL demonstrations: {args.il_episodes} episodes, success {il_success:.3f}, collision "
              f"{outcomes.count(2) / len(outcomes):.3f}, memory {memory.size}, {time.time() - t0:.0f} s", flush=True)
        loss_fn = nn.MSELoss()
        n = memory.size
        X, Y = torch.from_numpy(memory.states[:n].copy()), torch.from_numpy(memory.values[:n].copy())
        epoch_loss = None
        for epoch in range(args.il_epochs):
            perm = torch.randperm(n)
            total = 0.0
            for b in range(0, n, args.batch_size):
                idx = perm[b:b + args.batch_size]
                opt.zero_grad()
                loss = loss_fn(model(X[idx]), Y[idx])
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
            epoch_loss = total / n
            if epoch % 10 == 0 or epoch == args.il_epochs - 1:
                print(f"IL epoch {epoch}: loss {epoch_loss:.3e}", flush=True)
        state.update(phase="rl", episode=0, il_loss=epoch_loss, il_success=il_success)
        state["il_wall_s"] = time.time() - t0
        state["wall_s"] += state["il_wall_s"]
        target = copy.deepcopy(model)
        optimizer = sgd(model, args.rl_lr, args.momentum)
        torch.save(model.state_dict(), run / "il_model.pt")
        if args.evaluation_interval > 0:
            row = validate(model, params, train_text, test_text, args, episode=0)
            state["curve"].append(row)
            print(row, flush=True)
        save()

    # ---- reinforcement learning
    policy = Lookahead(model, params)
    loss_fn = nn.MSELoss()
    window = {"outcomes": [], "loss": [], "steps": 0}
    t_start = time.time() - state["wall_s"]
    while state["episode"] < args.rl_episodes:
        ep = state["episode"]
        if ep < args.epsilon_decay:
            epsilon = args.epsilon_start + (args.epsilon_end - args.epsilon_start) / args.epsilon_decay * ep
        else:
            epsilon = args.epsilon_end
        model.eval()

        def choose(s):
            return policy.velocity(policy.act(s["robot"], s["humans"], epsilon, rng))

        seed = args.train_seed + args.il_episodes + ep
        outcome, _, states, rewards = run_episode(env, seed, choose, params, True)
        if outcome in (1, 2) or (outcome == 3 and args.store_timeouts):
            v_pref = float(env.raw_state()["robot"][7])
            values = rl_values(states, rewards, target, gamma_bar_of(v_pref), bootstrap_last=outcome == 3)
            memory.push(np.stack(states[:-1]).astype(np.float32), values)
        model.train()
        losses = 0.0
        for _ in range(args.train_batches):
            idx = rng.integers(0, memory.size, args.batch_size)
            optimizer.zero_grad()
            loss = loss_fn(model(torch.from_numpy(memory.states[idx])), torch.from_numpy(memory.values[idx]))
            loss.backward()
            optimizer.step()
            losses += loss.item()
        state["episode"] = ep = ep + 1
        window["outcomes"].append(outcome)
        window["loss"].append(losses / args.train_batches)
        window["steps"] += len(rewards)
        if ep % args.target_update_interval == 0:
            target = copy.deepcopy(model)
        if ep % args.log_interval == 0:
            o = window["outcomes"]
            row = {"kind": "train", "episode": ep, "epsilon": round(epsilon, 4),
                   "success": o.count(1) / len(o), "collision": o.count(2) / len(o), "timeout": o.count(3) / len(o),
                   "loss": float(np.mean(window["loss"])), "mean_steps": window["steps"] / len(o),
                   "wall_s": round(time.time() - t_start, 1)}
            state["curve"].append(row)
            print(row, flush=True)
            window = {"outcomes": [], "loss": [], "steps": 0}
        if args.evaluation_interval > 0 and ep % args.evaluation_interval == 0:
            model.eval()
            row = validate(model, params, train_text, test_text, args, episode=ep)
            row["wall_s"] = round(time.time() - t_start, 1)
            torch.save(model.state_dict(), run / f"val-{ep}.pt")
            state["curve"].append(row)
            print(row, flush=True)
        if ep % args.checkpoint_interval == 0 or ep == args.rl_episodes:
            state["wall_s"] = time.time() - t_start
            save()
            write_curve(run, state["curve"])
    state["wall_s"] = time.time() - t_start
    save()
    write_curve(run, state["curve"])
    torch.save(model.state_dict(), run / "rl_model.pt")
    print(f"done: {state['episode']} RL episodes, {state['wall_s']:.0f} s in all (IL {state['il_wall_s']:.0f} s)")


def validate(model, params, train_text, test_text, args, episode):
    """CrowdNav's validation (the 1-human training scene, seeds --val-seed..) and the 5-human test
    scene on seeds --val5-seed.. (not the test seeds)."""
    model.eval()
    one = evaluate(model, params, train_text, range(args.val_seed, args.val_seed + args.val_episodes))
    five = evaluate(model, params, test_text, range(args.val5_seed, args.val5_seed + args.val_episodes))
    return {"kind": "val", "episode": episode, "val1_success": one["success"], "val1_collision": one["collision"],
            "val1_time": one["nav_time_success_s"], "val5_success": five["success"],
            "val5_collision": five["collision"], "val5_time": five["nav_time_success_s"]}


CURVE_FIELDS = ["kind", "episode", "epsilon", "success", "collision", "timeout", "loss", "mean_steps",
                "val1_success", "val1_collision", "val1_time", "val5_success", "val5_collision", "val5_time",
                "wall_s"]


def write_curve(run: Path, rows):
    with (run / "curve.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in CURVE_FIELDS})
    try:
        plot(rows, run / "curve.png")
    except Exception as e:  # a curve is nice to have, never worth a crash
        print(f"curve.png not written: {e}")


def plot(rows, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = [r for r in rows if r["kind"] == "train"]
    va = [r for r in rows if r["kind"] == "val"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    if tr:
        ep = [r["episode"] for r in tr]
        ax1.plot(ep, [r["success"] for r in tr], label="train success (epsilon-greedy, 1 human)")
        ax1.plot(ep, [r["collision"] for r in tr], label="train collision")
        ax2.semilogy(ep, [r["loss"] for r in tr])
    if va:
        ep = [r["episode"] for r in va]
        ax1.plot(ep, [r["val1_success"] for r in va], "o-", label="val success, 1 human (greedy)")
        ax1.plot(ep, [r["val5_success"] for r in va], "s-", label="val success, 5 humans (greedy)")
        ax1.plot(ep, [r["val5_collision"] for r in va], "s--", label="val collision, 5 humans")
    ax1.set_xlabel("RL episode")
    ax1.set_ylim(0, 1)
    ax1.legend(fontsize=7)
    ax1.grid(alpha=0.3)
    ax2.set_xlabel("RL episode")
    ax2.set_ylabel("TD loss (MSE)")
    ax2.grid(alpha=0.3)
    fig.suptitle("CADRL on crowdsim (CrowdNav's setting)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def load_model(path: str):
    ckpt = torch.load(path, weights_only=False)
    args = ckpt.get("args", {})
    dims = [int(x) for x in args.get("mlp_dims", "150,100,100,1").split(",")]
    model = ValueNetwork(dims)
    model.load_state_dict(ckpt["model"] if "model" in ckpt else ckpt)
    model.eval()
    return model, ckpt


def run_eval(args):
    torch.set_num_threads(args.threads)
    model, ckpt = load_model(args.checkpoint)
    text = with_humans(Path(args.scenario).read_text(), args.humans)
    params = Params(args, scene_time_step(text))
    t0 = time.time()
    res = evaluate(model, params, text, range(args.seed, args.seed + args.episodes))
    res.update(scenario=str(args.scenario), humans=args.humans, checkpoint=str(args.checkpoint),
               wall_s=round(time.time() - t0, 1), rl_episodes=ckpt.get("state", {}).get("episode"))
    t = res["nav_time_success_s"]
    print(f"{res['episodes']} episodes, seeds {args.seed}..{args.seed + args.episodes - 1}: success "
          f"{res['success']:.3f}, collision {res['collision']:.3f}, timeout {res['timeout']:.3f}, "
          f"other {res['other']:.3f}, mean time of successes {t if t is None else round(t, 2)} s")
    out = Path(args.out) if args.out else Path(args.checkpoint).with_name("eval.json")
    out.write_text(json.dumps(res, indent=2))
    return res


def main(argv=None):
    args = parse_args(argv)
    if args.command == "train":
        train(args)
    elif args.command == "slim":
        slim(args)
    else:
        run_eval(args)


if __name__ == "__main__":
    main()
