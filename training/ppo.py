"""PPO for the RLNM, CleanRL style: one file, read top to bottom, every hyperparameter a flag.

The environment is `crowdsim_py.VecCrowdEnv` (crowdsim stepped in Rust, features from
`crowdsim::features`, reward in the CrowdNav/DSRNN family, guidance from the episode's ground truth).
The network is `model.RLNM`, computed through `RLNM.train_features` (the same function and gradients
in fewer operations; `test_model.py`). A run writes into --run-dir: `checkpoint.pt` every --save-every updates
(and at the end; with --keep-every also `checkpoint-<update>.pt` snapshots to choose from), `curve.csv` (one row per update), `curve.png`, `eval.json` (deterministic policy on
held-out seeds) and `config.json`. `--resume` continues a run from its checkpoint, so a long training
survives a killed shell. Export with `export.py`.

    python training/ppo.py --run-dir runs/rlnm --total-timesteps 3000000
    python training/ppo.py --run-dir runs/navistar --no-guidance-conditioned --total-timesteps 3000000

`--humans MIN:MAX`, `--radius MIN:MAX`, `--user-probability P` and `--humans-per-metre C` train across
crowds and trips: each episode draws its crowd radius (the robot's trip, with the robot on the circle),
its pedestrian count (at most C per metre of that radius) and, in P2P, whether the user is there (`crowdsim::scenario::ScenarioMix`); the held-out evaluation
draws the same way.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

import crowdsim_py
from crowdsim_py import F_G, F_H, F_R, H, N_MAX, VecCrowdEnv
from model import RLNM, Agent, columns_in_use, load_agent_weights

KEYS = ("human", "mask", "robot", "guidance")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    a = p.add_argument
    a("--run-dir", default="runs/rlnm", help="where checkpoints, curves and the config go")
    a("--seed", type=int, default=1, help="seed for torch, numpy and the env episodes")
    a("--threads", type=int, default=1,
      help="torch CPU threads (1 is fastest on a shared 2-core machine: more threads spin against each other)")
    a("--total-timesteps", type=int, default=3_000_000, help="env steps to train for, all envs together")
    a("--num-envs", type=int, default=32, help="episodes stepped together")
    a("--num-steps", type=int, default=128, help="steps per env per rollout")
    a("--task", default="mixed", choices=["p2p", "hf", "mixed"], help="task of the training episodes")
    a("--scenario", default=None,
      help="scenario TOML file of the training (and evaluation) episodes; default: the simulator's circle crossing")
    a("--humans", type=int_range, default=None, metavar="MIN:MAX",
      help="draw each episode's pedestrians (not counting the user) from MIN..MAX (default: the scenario's count)")
    a("--radius", type=float_range, default=None, metavar="MIN:MAX",
      help="draw each episode's crowd radius in metres from [MIN, MAX]; with the robot on the circle its trip "
           "is the diameter (default: the scenario's radius)")
    a("--user-probability", type=float, default=None,
      help="chance a P2P episode has the user in the scene (HF always has them; default: always)")
    a("--humans-per-metre", type=float, default=None,
      help="cap each episode's pedestrians at this many per metre of its drawn radius (default: no cap)")
    a("--guidance-conditioned", action=argparse.BooleanOptionalAction, default=True,
      help="feed the guidance (SA-RLNM); --no-guidance-conditioned is NaviSTAR: fixed 0.4 m / 1.0 m/s")
    a("--randomize-guidance", type=float, default=0.7,
      help="chance an episode's initial social distance, speed limit and norm are re-drawn")
    a("--lr", type=float, default=3e-4, help="Adam learning rate")
    a("--anneal-lr", action=argparse.BooleanOptionalAction, default=True, help="linear LR decay to 0")
    a("--gamma", type=float, default=0.99, help="discount")
    a("--gae-lambda", type=float, default=0.95, help="GAE lambda")
    a("--num-minibatches", type=int, default=8, help="minibatches per epoch")
    a("--update-epochs", type=int, default=4, help="epochs per rollout")
    a("--clip-coef", type=float, default=0.2, help="PPO ratio clip")
    a("--ent-coef", type=float, default=0.0, help="entropy bonus")
    a("--vf-coef", type=float, default=0.5, help="value loss weight")
    a("--max-grad-norm", type=float, default=0.5, help="gradient clip")
    a("--target-kl", type=float, default=0.03, help="stop the epoch loop past this KL (0: never)")
    a("--init-log-std", type=float, default=-0.5, help="initial log std of the Gaussian policy")
    a("--d-model", type=int, default=32, help="transformer width")
    a("--heads", type=int, default=1, help="attention heads (1 keeps the exported graph small: no reshapes)")
    a("--save-every", type=int, default=10, help="checkpoint every this many updates")
    a("--keep-every", type=int, default=0,
      help="also keep a copy of the checkpoint every this many updates, as checkpoint-<update>.pt (0: none)")
    a("--eval-episodes", type=int, default=50, help="held-out episodes per task evaluated at the end")
    a("--resume", action="store_true", help="continue from --run-dir/checkpoint.pt")
    a("--init-from", default=None,
      help="start from this checkpoint's weights (a fine-tuning stage: fresh optimizer, LR schedule and step count)")
    a("--reward", type=json.loads, default=None,
      help='reward weight overrides as JSON, e.g. \'{"collision": -20}\' (names: crowdsim-py RewardConfig)')
    return p.parse_args(argv)


def int_range(text: str) -> list[int]:
    """`MIN:MAX` (or one number) as [min, max]."""
    lo, _, hi = text.partition(":")
    return [int(lo), int(hi or lo)]


def float_range(text: str) -> list[float]:
    lo, _, hi = text.partition(":")
    return [float(lo), float(hi or lo)]


def scenario_mix(args) -> dict | None:
    """The env's `scenario_mix` from --humans, --radius and --user-probability (None: no mix)."""
    mix = {"humans": getattr(args, "humans", None), "radius": getattr(args, "radius", None),
           "user_probability": getattr(args, "user_probability", None),
           "humans_per_metre": getattr(args, "humans_per_metre", None)}
    mix = {k: v for k, v in mix.items() if v is not None}
    return mix or None


def git_commit() -> str:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def to_torch(obs):
    return {k: torch.from_numpy(np.ascontiguousarray(obs[k])) for k in KEYS}


def build_agent(args) -> Agent:
    return Agent(RLNM(H, N_MAX, F_H, F_R, F_G, args.d_model, args.heads), args.init_log_std)


def make_env(args, n, autoreset=True, task=None):
    scenario = Path(args.scenario).read_text() if args.scenario else None
    return VecCrowdEnv(n, autoreset=autoreset, task=task or args.task,
                       guidance_conditioned=args.guidance_conditioned,
                       randomize_guidance=args.randomize_guidance, reward=args.reward,
                       scenario_toml=scenario, scenario_mix=scenario_mix(args))


def main(argv=None):
    args = parse_args(argv)
    args.training_commit = git_commit()
    run = Path(args.run_dir)
    run.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(args.threads)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)

    agent = build_agent(args)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5, fused=True)
    batch_size = args.num_envs * args.num_steps
    minibatch = batch_size // args.num_minibatches
    num_updates = args.total_timesteps // batch_size
    start_update, global_step, wall0 = 1, 0, 0.0
    ckpt_path = run / "checkpoint.pt"
    if args.resume and ckpt_path.exists():
        ckpt = torch.load(ckpt_path, weights_only=False)
        agent.load_state_dict(ckpt["agent"])
        optimizer.load_state_dict(ckpt["optimizer"])
        start_update, global_step, wall0 = ckpt["update"] + 1, ckpt["global_step"], ckpt["wall_s"]
        torch.set_rng_state(ckpt["torch_rng"])
        np.random.set_state(ckpt["numpy_rng"])
        print(f"resumed {ckpt_path} at update {ckpt['update']}, step {global_step}")
    elif args.init_from:
        filled = load_agent_weights(agent, torch.load(args.init_from, weights_only=False)["agent"])
        print(f"initialised from the weights in {args.init_from}" + (f" ({', '.join(filled)} new)" if filled else ""))
    (run / "config.json").write_text(json.dumps({**vars(args), "feature_spec": crowdsim_py.FEATURE_SPEC}, indent=2))

    env = make_env(args, args.num_envs)
    # Each (re)start draws fresh episodes, reproducibly from the seed and the update it starts at.
    obs, _ = env.reset(seed=args.seed * 1_000_003 + start_update * 7919)
    obs_buf = {k: torch.zeros((args.num_steps, args.num_envs) + v.shape[1:]) for k, v in obs.items()}
    actions = torch.zeros((args.num_steps, args.num_envs, 2))
    logprobs = torch.zeros((args.num_steps, args.num_envs))
    rewards = torch.zeros((args.num_steps, args.num_envs))
    dones = torch.zeros((args.num_steps, args.num_envs))
    values = torch.zeros((args.num_steps, args.num_envs))
    next_obs, next_done = to_torch(obs), torch.zeros(args.num_envs)

    curve = run / "curve.csv"
    fields = ["update", "global_step", "wall_s", "episodes", "return", "success", "collision", "timeout",
              "lost_user", "intrusion", "success_p2p", "success_hf", "pg_loss", "v_loss", "entropy", "kl", "lr"]
    if not (args.resume and curve.exists()):
        with curve.open("w", newline="") as f:
            csv.writer(f).writerow(fields)
    t_start = time.time()

    for update in range(start_update, num_updates + 1):
        lr = args.lr * (1.0 - (update - 1.0) / num_updates) if args.anneal_lr else args.lr
        optimizer.param_groups[0]["lr"] = lr
        finished = []  # (return, outcome, intrusion ratio, is_hf)
        with torch.inference_mode():
            folded = agent.net.folded()  # the parameters stand still for the whole rollout
        for step in range(args.num_steps):
            global_step += args.num_envs
            for k in KEYS:
                obs_buf[k][step] = next_obs[k]
            dones[step] = next_done
            with torch.inference_mode():
                mean, value = agent.mean_and_value(next_obs, folded)
                action = torch.normal(mean, agent.log_std.exp().expand_as(mean))  # as Normal.sample draws it
                logprob = agent.log_prob(mean, action)
            values[step] = value
            actions[step] = action
            logprobs[step] = logprob
            obs, reward, term, trunc, info = env.step(action.numpy())
            rewards[step] = torch.from_numpy(reward)
            next_obs, next_done = to_torch(obs), torch.from_numpy((term | trunc).astype(np.float32))
            for i in np.flatnonzero(term | trunc):
                finished.append((info["episode_return"][i], info["outcome"][i],
                                 info["episode_intrusion_ratio"][i], info["task_hf"][i]))

        with torch.inference_mode():
            _, next_value = agent.mean_and_value(next_obs, folded)
        with torch.no_grad():
            adv = torch.zeros_like(rewards)
            last = 0.0
            for t in reversed(range(args.num_steps)):
                nonterminal = 1.0 - (next_done if t == args.num_steps - 1 else dones[t + 1])
                nv = next_value if t == args.num_steps - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nv * nonterminal - values[t]
                last = delta + args.gamma * args.gae_lambda * nonterminal * last
                adv[t] = last
            returns = adv + values

        b_obs = {k: v.reshape((-1,) + v.shape[2:]) for k, v in obs_buf.items()}
        # Human columns no scene of the rollout holds are padding throughout: cut them once here.
        n_used = columns_in_use(b_obs["mask"])
        b_obs["human"] = b_obs["human"][:, :, :n_used].contiguous()
        b_obs["mask"] = b_obs["mask"][:, :, :n_used].contiguous()
        b_act, b_logp = actions.reshape(-1, 2), logprobs.reshape(-1)
        b_adv, b_ret = adv.reshape(-1), returns.reshape(-1)
        idx = np.arange(batch_size)
        kl = torch.tensor(0.0)
        for _epoch in range(args.update_epochs):
            np.random.shuffle(idx)
            for s in range(0, batch_size, minibatch):
                mb = torch.from_numpy(idx[s : s + minibatch])
                mean, v = agent.mean_and_value({k: b_obs[k].index_select(0, mb) for k in KEYS})
                logp = agent.log_prob(mean, b_act[mb])
                ratio = (logp - b_logp[mb]).exp()
                with torch.no_grad():
                    kl = ((ratio - 1) - (logp - b_logp[mb])).mean()
                a = b_adv[mb]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pg_loss = torch.max(-a * ratio, -a * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((v - b_ret[mb]) ** 2).mean()
                entropy = agent.entropy()
                loss = pg_loss - args.ent_coef * entropy + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm, foreach=True)
                optimizer.step()
            if args.target_kl and kl > args.target_kl:
                break

        wall = wall0 + time.time() - t_start
        fin = np.array(finished, dtype=np.float64).reshape(-1, 4)
        out = fin[:, 1] if len(fin) else np.array([])
        hf = fin[:, 3] > 0.5 if len(fin) else np.array([], bool)

        def rate(mask, code):
            return float((out[mask] == code).mean()) if mask.any() else float("nan")

        every = np.ones(len(out), bool)
        row = [update, global_step, round(wall, 1), len(out), float(fin[:, 0].mean()) if len(fin) else float("nan"),
               rate(every, 1), rate(every, 2), rate(every, 3), rate(every, 4),
               float(fin[:, 2].mean()) if len(fin) else float("nan"), rate(~hf, 1), rate(hf, 1),
               pg_loss.item(), v_loss.item(), entropy.item(), kl.item(), lr]
        with curve.open("a", newline="") as f:
            csv.writer(f).writerow(row)
        print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in zip(fields, row)), flush=True)

        if update % args.save_every == 0 or update == num_updates:
            save(ckpt_path, agent, optimizer, update, global_step, wall, args)
            plot(curve, run / "curve.png")
        if args.keep_every and update % args.keep_every == 0:
            save(run / f"checkpoint-{update:05d}.pt", agent, optimizer, update, global_step, wall, args)

    if args.eval_episodes > 0:
        result = evaluate_episodes(agent, args, args.eval_episodes)
        (run / "eval.json").write_text(json.dumps(result, indent=2))
        print(json.dumps(result))


def evaluate_episodes(agent: Agent, args, episodes: int, seed0: int = 1_000_000):
    """Deterministic policy (the exported action) on held-out seeds `seed0 ..`, per task. One
    non-resetting env per episode, stepped together while alive."""
    from crowdsim_py import CrowdEnv

    results = {}
    for task in ("p2p", "hf"):
        scenario = Path(args.scenario).read_text() if getattr(args, "scenario", None) else None
        envs = [CrowdEnv(task=task, guidance_conditioned=args.guidance_conditioned,
                         randomize_guidance=args.randomize_guidance, reward=args.reward,
                         scenario_toml=scenario, scenario_mix=scenario_mix(args)) for _ in range(episodes)]
        obs = [e.reset(seed=seed0 + i)[0] for i, e in enumerate(envs)]
        live = list(range(episodes))
        outcome, intr = {}, {}
        while live:
            batch = {k: torch.from_numpy(np.stack([obs[i][k] for i in live])) for k in KEYS}
            with torch.no_grad():
                action, _ = agent.net(**batch)
            still = []
            for j, i in enumerate(live):
                obs[i], _, term, trunc, info = envs[i].step(action[j].numpy())
                if term or trunc:
                    outcome[i], intr[i] = info["outcome"], info["episode_intrusion_ratio"]
                else:
                    still.append(i)
            live = still
        o = np.array([outcome[i] for i in range(episodes)])
        results[task] = {
            "episodes": episodes,
            "seeds": f"{seed0}..{seed0 + episodes - 1}",
            "success_rate": float((o == 1).mean()),
            "collision_rate": float((o == 2).mean()),
            "timeout_rate": float((o == 3).mean()),
            "lost_user_rate": float((o == 4).mean()),
            "intrusion_ratio": float(np.mean([intr[i] for i in range(episodes)])),
        }
    return results


def save(path: Path, agent, optimizer, update, global_step, wall, args):
    tmp = path.with_suffix(".tmp")
    torch.save({"agent": agent.state_dict(), "optimizer": optimizer.state_dict(), "update": update,
                "global_step": global_step, "wall_s": wall, "args": vars(args),
                "torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state()}, tmp)
    os.replace(tmp, path)  # a kill mid-write never leaves a torn checkpoint


def plot(csv_path: Path, png_path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(csv_path.open()))
    if not rows:
        return
    step = [int(r["global_step"]) for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(step, [float(r["return"]) for r in rows])
    ax1.set_xlabel("env steps")
    ax1.set_ylabel("mean episode return")
    for key in ("success", "collision", "timeout", "lost_user", "intrusion"):
        ax2.plot(step, [float(r[key]) for r in rows], label=key)
    ax2.set_xlabel("env steps")
    ax2.set_ylim(0, 1)
    ax2.legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()
