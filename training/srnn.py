"""SRNN, the structural-RNN policy of DS-RNN (Liu et al., ICRA 2021), trained with recurrent PPO.

The network follows Shuijing725/CrowdNav_DSRNN `pytorchBaselines/a2c_ppo_acktr/srnn_model.py` and
`crowd_nav/configs/config.py` (written anew here, sizes as theirs unless a flag says otherwise):

- inputs per step (`crowdsim::srnn`, the same code the server runs): the robot node `[7]`, one
  temporal edge `[2]` (the robot's velocity) and one spatial edge `[N, 2]` per human (its position
  relative to the robot);
- two edge RNNs, temporal and spatial: Linear 2 -> 64, ReLU, GRU 64 -> 256; the spatial one is
  shared by all humans (one hidden state each);
- attention: both edge outputs projected 256 -> 64, dot products scaled by N / sqrt(64) (DS-RNN's
  "temperature"), softmax over the humans, the spatial outputs summed with those weights;
- the node RNN: robot node Linear 7 -> 3 then Linear 3 -> 64, ReLU; the temporal output and the
  attention result concatenated (512) and embedded 512 -> 64, ReLU; both (128) into a GRU 128 -> 128,
  then Linear 128 -> 256;
- actor and critic: two Linear 256 -> 256 + Tanh layers each, the critic's Linear 256 -> 1, and a
  Gaussian head (mean Linear 256 -> 2, a learned state-independent log std) over the holonomic
  velocity (vx, vy), which the env clips to v_pref by norm as DS-RNN's `clip_action` does.

PPO as DS-RNN trains it (`config.ppo`, `config.training`): Adam lr 4e-5 (eps 1e-5), clip 0.2, 5
epochs, 2 minibatches (each a group of whole envs, so every sequence keeps its order and starts from
the hidden state the rollout stored), 30 steps per env per rollout, gamma 0.99, GAE 0.95, value
coefficient 0.5, no entropy bonus, gradient norm 0.5, no LR decay. The hidden states are zeroed where
an episode starts (DS-RNN's masks). The reward is DS-RNN's through the binding's weights: success
+10, collision -20, +2 per metre of progress to the goal, and a discomfort penalty of 10 * dt per
metre inside the fixed social distance (0.4 m here, DS-RNN's is 0.25 m); no per-step terms.

    python srnn.py train --run-dir runs/srnn --total-timesteps 3000000
    python srnn.py eval --checkpoint runs/srnn/checkpoint.pt --episodes 500 --seed 1000
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

import crowdsim_py
from crowdsim_py import VecCrowdEnv

ROOT = Path(__file__).resolve().parent.parent
DSRNN_SCENARIO = ROOT / "scenarios" / "dsrnn.toml"
# DS-RNN's reward in the binding's weights (crates/crowdsim-py/src/reward.rs).
DSRNN_REWARD = {"success": 10.0, "collision": -20.0, "timeout": 0.0, "progress": 2.0, "intrusion": 0.0,
                "discomfort": -2.5, "speeding": 0.0, "norm_violation": 0.0, "step": 0.0}
INPUTS = ("robot_node", "temporal_edges", "spatial_edges")


def orthogonal(layer: nn.Linear, gain: float = math.sqrt(2)) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def gru(inp: int, hidden: int) -> nn.GRU:
    g = nn.GRU(inp, hidden)
    for name, p in g.named_parameters():
        (nn.init.zeros_ if "bias" in name else nn.init.orthogonal_)(p)
    return g


class SRNN(nn.Module):
    """One step of the network: inputs and hidden states in, action mean, value and new states out."""

    def __init__(self, edge_rnn: int = 256, node_rnn: int = 128, node_out: int = 256, embed: int = 64,
                 attention: int = 64, init_log_std: float = 0.0):
        super().__init__()
        self.sizes = dict(edge_rnn=edge_rnn, node_rnn=node_rnn, node_out=node_out, embed=embed,
                          attention=attention)
        self.temporal_encoder = nn.Linear(2, embed)
        self.temporal_rnn = gru(embed, edge_rnn)
        self.spatial_encoder = nn.Linear(2, embed)
        self.spatial_rnn = gru(embed, edge_rnn)
        self.attention_temporal = nn.Linear(edge_rnn, attention)
        self.attention_spatial = nn.Linear(edge_rnn, attention)
        self.robot_linear = orthogonal(nn.Linear(7, 3))
        self.node_encoder = nn.Linear(3, embed)
        self.edge_embed = nn.Linear(2 * edge_rnn, embed)
        self.node_rnn = gru(2 * embed, node_rnn)
        self.node_output = nn.Linear(node_rnn, node_out)
        self.actor = nn.Sequential(orthogonal(nn.Linear(node_out, node_out)), nn.Tanh(),
                                   orthogonal(nn.Linear(node_out, node_out)), nn.Tanh())
        self.critic = nn.Sequential(orthogonal(nn.Linear(node_out, node_out)), nn.Tanh(),
                                    orthogonal(nn.Linear(node_out, node_out)), nn.Tanh())
        self.critic_linear = orthogonal(nn.Linear(node_out, 1), 1.0)
        self.mean = orthogonal(nn.Linear(node_out, 2), 1.0)
        self.log_std = nn.Parameter(torch.full((2,), float(init_log_std)))
        self.attention_scale = 1.0 / math.sqrt(attention)

    def initial_state(self, batch: int, humans: int):
        s = self.sizes
        return (torch.zeros(batch, s["node_rnn"]), torch.zeros(batch, s["edge_rnn"]),
                torch.zeros(batch, humans, s["edge_rnn"]))

    def unroll(self, robot_node, temporal_edges, spatial_edges, state, keeps):
        """`forward` over a sequence (inputs `[T, B, ...]`, `keeps [T, B]` 0 where an episode starts,
        zeroing that env's states first), each GRU run over the stretches between episode starts in
        one call, as DS-RNN's update does. Returns means `[T, B, 2]` and values `[T, B]`; the same
        numbers as stepping `forward` T times."""
        T, b, n, _ = spatial_edges.shape
        cuts = [0] + [t for t in range(1, T) if bool((keeps[t] == 0).any())] + [T]
        h_n, h_t, h_s = (x.unsqueeze(0) for x in (state[0], state[1], state[2].reshape(b * n, -1)))
        x_t = torch.relu(self.temporal_encoder(temporal_edges))
        x_s = torch.relu(self.spatial_encoder(spatial_edges)).reshape(T, b * n, -1)
        node_in = torch.relu(self.node_encoder(self.robot_linear(robot_node)))
        out_t, out_s = [], []
        for a, z in zip(cuts[:-1], cuts[1:]):
            k = keeps[a].view(1, b, 1)
            h_t = h_t * k
            h_s = h_s * k.repeat_interleave(n, dim=1)
            o, h_t = self.temporal_rnn(x_t[a:z], h_t)
            out_t.append(o)
            o, h_s = self.spatial_rnn(x_s[a:z], h_s)
            out_s.append(o)
        out_t = torch.cat(out_t)  # [T, B, E]
        out_s = torch.cat(out_s).reshape(T, b, n, -1)
        scores = (self.attention_temporal(out_t).unsqueeze(2) * self.attention_spatial(out_s)).sum(-1)
        weights = torch.softmax(scores * n * self.attention_scale, dim=-1)
        attended = (weights.unsqueeze(-1) * out_s).sum(2)
        edges = torch.relu(self.edge_embed(torch.cat([out_t, attended], -1)))
        node_x = torch.cat([node_in, edges], -1)
        out_n = []
        for a, z in zip(cuts[:-1], cuts[1:]):
            h_n = h_n * keeps[a].view(1, b, 1)
            o, h_n = self.node_rnn(node_x[a:z], h_n)
            out_n.append(o)
        x = self.node_output(torch.cat(out_n))
        return self.mean(self.actor(x)), self.critic_linear(self.critic(x)).squeeze(-1)

    def forward(self, robot_node, temporal_edges, spatial_edges, h_node, h_temporal, h_spatial):
        b, n, _ = spatial_edges.shape
        x_t = torch.relu(self.temporal_encoder(temporal_edges)).unsqueeze(0)
        out_t, h_t = self.temporal_rnn(x_t, h_temporal.unsqueeze(0))
        out_t = out_t.squeeze(0)  # [B, E]
        x_s = torch.relu(self.spatial_encoder(spatial_edges)).reshape(1, b * n, -1)
        out_s, h_s = self.spatial_rnn(x_s, h_spatial.reshape(1, b * n, -1))
        out_s = out_s.reshape(b, n, -1)  # [B, N, E]
        scores = (self.attention_temporal(out_t).unsqueeze(1) * self.attention_spatial(out_s)).sum(-1)
        # DS-RNN's temperature N / sqrt(attention), with N read from the scores so that an exported
        # graph keeps it for any number of humans.
        count = torch.ones_like(scores).sum(-1, keepdim=True)
        weights = torch.softmax(scores * count * self.attention_scale, dim=-1)  # [B, N]
        attended = (weights.unsqueeze(-1) * out_s).sum(1)  # [B, E]
        node_in = torch.relu(self.node_encoder(self.robot_linear(robot_node)))
        edges = torch.relu(self.edge_embed(torch.cat([out_t, attended], -1)))
        out_n, h_n = self.node_rnn(torch.cat([node_in, edges], -1).unsqueeze(0), h_node.unsqueeze(0))
        x = self.node_output(out_n.squeeze(0))
        mean = self.mean(self.actor(x))
        value = self.critic_linear(self.critic(x)).squeeze(-1)
        return mean, value, h_n.squeeze(0), h_t.squeeze(0), h_s.reshape(b, n, -1)

    def dist(self, mean):
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))


def mask_state(state, keep):
    """Zero the hidden states of envs whose episode starts now (`keep` 0)."""
    h_n, h_t, h_s = state
    k = keep.view(-1, 1)
    return h_n * k, h_t * k, h_s * k.unsqueeze(-1)


def to_torch(inp):
    return {k: torch.from_numpy(np.ascontiguousarray(inp[k])) for k in INPUTS}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="recurrent PPO", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    a = t.add_argument
    a("--run-dir", default="runs/srnn")
    a("--scenario", default=str(DSRNN_SCENARIO), help="scenario TOML of the training episodes")
    a("--task", default="p2p", choices=["p2p", "hf", "mixed"])
    a("--seed", type=int, default=1)
    a("--threads", type=int, default=1, help="torch CPU threads (1 on a shared 2-core machine)")
    a("--total-timesteps", type=int, default=3_000_000)
    a("--num-envs", type=int, default=12, help="DS-RNN's num_processes")
    a("--num-steps", type=int, default=30, help="steps per env per rollout (DS-RNN's ppo.num_steps)")
    a("--num-minibatches", type=int, default=2, help="groups of whole envs per epoch")
    a("--update-epochs", type=int, default=5)
    a("--lr", type=float, default=4e-5)
    a("--anneal-lr", action=argparse.BooleanOptionalAction, default=False)
    a("--gamma", type=float, default=0.99)
    a("--gae-lambda", type=float, default=0.95)
    a("--clip-coef", type=float, default=0.2)
    a("--vf-coef", type=float, default=0.5)
    a("--ent-coef", type=float, default=0.0)
    a("--max-grad-norm", type=float, default=0.5)
    a("--clip-vloss", action=argparse.BooleanOptionalAction, default=False,
      help="clip the value update around the rollout's values, as DS-RNN's PPO does")
    a("--adv-norm", default="minibatch", choices=["minibatch", "batch"],
      help="normalise advantages per minibatch, or once over the rollout as DS-RNN does")
    a("--edge-rnn", type=int, default=256, help="edge RNN hidden size (DS-RNN: 256)")
    a("--node-rnn", type=int, default=128, help="node RNN hidden size (DS-RNN: 128)")
    a("--node-out", type=int, default=256, help="node output and actor/critic width (DS-RNN: 256)")
    a("--embed", type=int, default=64)
    a("--attention", type=int, default=64)
    a("--init-log-std", type=float, default=0.0)
    a("--reward", type=json.loads, default=None, help="reward weight overrides on top of DS-RNN's")
    a("--save-every", type=int, default=50, help="checkpoint every this many updates")
    a("--eval-episodes", type=int, default=100)
    a("--resume", action="store_true")
    a("--init-from", default=None, help="start from this checkpoint's weights")
    e = sub.add_parser("eval", help="deterministic policy on seeds seed..seed+episodes-1")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--scenario", default=str(DSRNN_SCENARIO))
    e.add_argument("--task", default="p2p", choices=["p2p", "hf"])
    e.add_argument("--episodes", type=int, default=500)
    e.add_argument("--seed", type=int, default=1000)
    e.add_argument("--threads", type=int, default=1)
    e.add_argument("--json", default=None, help="also write the result here")
    return p.parse_args(argv)


def build(cfg: dict) -> SRNN:
    return SRNN(cfg["edge_rnn"], cfg["node_rnn"], cfg["node_out"], cfg["embed"], cfg["attention"],
                cfg.get("init_log_std", 0.0))


def make_env(cfg: dict, n: int, autoreset=True, task=None) -> VecCrowdEnv:
    reward = {**DSRNN_REWARD, **(cfg.get("reward") or {})}
    return VecCrowdEnv(n, autoreset=autoreset, task=task or cfg["task"], guidance_conditioned=False,
                       randomize_guidance=0.0, reward=reward, scenario_toml=Path(cfg["scenario"]).read_text())


def train(args):
    from ppo import git_commit, plot

    cfg = vars(args).copy()
    cfg["training_commit"] = git_commit()
    cfg["input_spec"] = crowdsim_py.SRNN_INPUT_SPEC
    run = Path(args.run_dir)
    run.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(args.threads)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    net = build(cfg)
    optimizer = torch.optim.Adam(net.parameters(), lr=args.lr, eps=1e-5)
    E, T = args.num_envs, args.num_steps
    assert E % args.num_minibatches == 0, "--num-envs must split evenly into --num-minibatches"
    num_updates = args.total_timesteps // (E * T)
    start_update, global_step, wall0 = 1, 0, 0.0
    ckpt_path = run / "checkpoint.pt"
    if args.resume and ckpt_path.exists():
        ckpt = torch.load(ckpt_path, weights_only=False)
        net.load_state_dict(ckpt["net"])
        optimizer.load_state_dict(ckpt["optimizer"])
        start_update, global_step, wall0 = ckpt["update"] + 1, ckpt["global_step"], ckpt["wall_s"]
        torch.set_rng_state(ckpt["torch_rng"])
        np.random.set_state(ckpt["numpy_rng"])
        print(f"resumed {ckpt_path} at update {ckpt['update']}, step {global_step}")
    elif args.init_from:
        net.load_state_dict(torch.load(args.init_from, weights_only=False)["net"])
    (run / "config.json").write_text(json.dumps(cfg, indent=2))

    env = make_env(cfg, E)
    env.reset(seed=args.seed * 1_000_003 + start_update * 7919)
    inp = to_torch(env.srnn_input())
    N = inp["spatial_edges"].shape[1]
    state = net.initial_state(E, N)
    keep = torch.ones(E)  # 0 where an episode starts at this step

    buf = {k: torch.zeros((T,) + v.shape) for k, v in inp.items()}
    actions, logprobs = torch.zeros(T, E, 2), torch.zeros(T, E)
    rewards, values, keeps = torch.zeros(T, E), torch.zeros(T, E), torch.zeros(T, E)
    curve = run / "curve.csv"
    fields = ["update", "global_step", "wall_s", "episodes", "return", "success", "collision", "timeout",
              "time_s", "pg_loss", "v_loss", "entropy", "kl", "lr", "steps_per_s"]
    if not (args.resume and curve.exists()):
        with curve.open("w", newline="") as f:
            csv.writer(f).writerow(fields)
    t_start = time.time()
    time_step = env.raw_state(0)["time_step"]

    for update in range(start_update, num_updates + 1):
        t_update = time.time()
        lr = args.lr * (1.0 - (update - 1.0) / num_updates) if args.anneal_lr else args.lr
        optimizer.param_groups[0]["lr"] = lr
        state = mask_state(state, keep)
        state0 = tuple(s.clone() for s in state)
        finished = []
        for step in range(T):
            global_step += E
            for k in INPUTS:
                buf[k][step] = inp[k]
            keeps[step] = keep
            with torch.inference_mode():
                state = mask_state(state, keep)
                mean, value, *state = net(*(inp[k] for k in INPUTS), *state)
                dist = net.dist(mean)
                action = dist.sample()
            actions[step], logprobs[step], values[step] = action, dist.log_prob(action).sum(-1), value
            _, reward, term, trunc, info = env.step_velocity(action.numpy().astype(np.float64))
            rewards[step] = torch.from_numpy(reward)
            done = term | trunc
            keep = torch.from_numpy((~done).astype(np.float32))
            inp = to_torch(env.srnn_input())
            for i in np.flatnonzero(done):
                finished.append((info["episode_return"][i], info["outcome"][i], info["episode_length"][i]))
        state = tuple(state)
        with torch.inference_mode():
            _, next_value, *_ = net(*(inp[k] for k in INPUTS), *mask_state(state, keep))
            adv = torch.zeros(T, E)
            last = torch.zeros(E)
            for t in reversed(range(T)):
                nonterminal = keep if t == T - 1 else keeps[t + 1]
                nv = next_value if t == T - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nv * nonterminal - values[t]
                last = delta + args.gamma * args.gae_lambda * nonterminal * last
                adv[t] = last
            returns = adv + values
            if args.adv_norm == "batch":
                adv = (adv - adv.mean()) / (adv.std() + 1e-5)

        envs = np.arange(E)
        group = E // args.num_minibatches
        kl = torch.tensor(0.0)
        for _epoch in range(args.update_epochs):
            np.random.shuffle(envs)
            for g in range(args.num_minibatches):
                idx = torch.from_numpy(envs[g * group:(g + 1) * group])
                mean, v = net.unroll(*(buf[k][:, idx] for k in INPUTS), tuple(x[idx] for x in state0),
                                     keeps[:, idx])
                d = net.dist(mean)
                logp, ent = d.log_prob(actions[:, idx]).sum(-1), d.entropy().sum(-1)
                old = logprobs[:, idx]
                ratio = (logp - old).exp()
                a = adv[:, idx]
                if args.adv_norm == "minibatch":
                    a = (a - a.mean()) / (a.std() + 1e-5)
                pg_loss = torch.max(-a * ratio, -a * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                ret = returns[:, idx]
                v_loss = (v - ret) ** 2
                if args.clip_vloss:
                    v_old = values[:, idx]
                    v_clipped = v_old + (v - v_old).clamp(-args.clip_coef, args.clip_coef)
                    v_loss = torch.max(v_loss, (v_clipped - ret) ** 2)
                v_loss = 0.5 * v_loss.mean()
                entropy = ent.mean()
                loss = pg_loss + args.vf_coef * v_loss - args.ent_coef * entropy
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), args.max_grad_norm)
                optimizer.step()
                with torch.no_grad():
                    kl = ((ratio - 1) - (logp - old)).mean()

        wall = wall0 + time.time() - t_start
        fin = np.array(finished, dtype=np.float64).reshape(-1, 3)
        out = fin[:, 1]

        def rate(code):
            return float((out == code).mean()) if len(out) else float("nan")

        succ = fin[out == 1]
        row = [update, global_step, round(wall, 1), len(out), float(fin[:, 0].mean()) if len(fin) else float("nan"),
               rate(1), rate(2), rate(3), float(succ[:, 2].mean() * time_step) if len(succ) else float("nan"),
               pg_loss.item(), v_loss.item(), entropy.item(), kl.item(), lr,
               round(E * T / (time.time() - t_update), 1)]
        with curve.open("a", newline="") as f:
            csv.writer(f).writerow(row)
        if update % 10 == 0 or update == start_update:
            print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in zip(fields, row)),
                  flush=True)
        if update % args.save_every == 0 or update == num_updates:
            save(ckpt_path, net, optimizer, update, global_step, wall, cfg)
            plot_curve(curve, run / "curve.png")

    if args.eval_episodes > 0:
        result = evaluate(net, cfg, args.eval_episodes, seed0=1_000_000)
        (run / "eval.json").write_text(json.dumps(result, indent=2))
        print(json.dumps(result))


def evaluate(net: SRNN, cfg: dict, episodes: int, seed0: int, task: str = "p2p") -> dict:
    """The deterministic policy (the action mean, what the server runs) on seeds seed0.., all episodes
    stepped together."""
    # Auto-reset keeps every env steppable; only each env's first episode (seed seed0 + i) counts.
    env = make_env(cfg, episodes, autoreset=True, task=task)
    env.reset(seed=seed0)
    inp = to_torch(env.srnn_input())
    state = net.initial_state(episodes, inp["spatial_edges"].shape[1])
    outcome = np.zeros(episodes, dtype=np.int64)
    length = np.zeros(episodes, dtype=np.int64)
    time_step = env.raw_state(0)["time_step"]
    while (outcome == 0).any():
        with torch.inference_mode():
            mean, _, *state = net(*(inp[k] for k in INPUTS), *state)
        live = outcome == 0
        velocity = np.where(live[:, None], mean.numpy(), 0.0).astype(np.float64)
        _, _, term, trunc, info = env.step_velocity(velocity)
        ended = live & (term | trunc)
        outcome[ended] = info["outcome"][ended]
        length[ended] = info["episode_length"][ended]
        inp = to_torch(env.srnn_input())
    ok = outcome == 1
    n_ok = int(ok.sum())
    return {
        "scenario": Path(cfg["scenario"]).name,
        "task": task,
        "episodes": episodes,
        "seeds": f"{seed0}..{seed0 + episodes - 1}",
        "success_rate": n_ok / episodes,
        "collision_rate": float((outcome == 2).mean()),
        "timeout_rate": float((outcome == 3).mean()),
        "navigation_time_s": float(length[ok].mean() * time_step) if n_ok else None,
    }


def save(path: Path, net, optimizer, update, global_step, wall, cfg):
    tmp = path.with_suffix(".tmp")
    torch.save({"net": net.state_dict(), "optimizer": optimizer.state_dict(), "update": update,
                "global_step": global_step, "wall_s": wall, "config": cfg,
                "torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state()}, tmp)
    os.replace(tmp, path)


def plot_curve(csv_path: Path, png_path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(csv_path.open()))
    if not rows:
        return
    step = np.array([int(r["global_step"]) for r in rows])

    def smooth(key, k=20):
        v = np.array([float(r[key]) for r in rows])
        v = np.where(np.isnan(v), 0.0, v)
        return np.convolve(v, np.ones(k) / k, mode="same") if len(v) > k else v

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(step, smooth("return"))
    ax1.set_xlabel("env steps")
    ax1.set_ylabel("mean episode return (20-update mean)")
    for key in ("success", "collision", "timeout"):
        ax2.plot(step, smooth(key), label=key)
    ax2.set_xlabel("env steps")
    ax2.set_ylim(0, 1)
    ax2.legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


def main(argv=None):
    args = parse_args(argv)
    if args.command == "train":
        train(args)
    else:
        torch.set_num_threads(args.threads)
        ckpt = torch.load(args.checkpoint, weights_only=False)
        cfg = {**ckpt["config"], "scenario": args.scenario}
        net = build(cfg)
        net.load_state_dict(ckpt["net"])
        net.eval()
        result = evaluate(net, cfg, args.episodes, args.seed, args.task)
        print(json.dumps(result, indent=2))
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
