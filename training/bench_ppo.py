"""Where the PPO trainer's time went before `RLNM.train_features`, on the RLNM's own configuration
(`ppo.py`'s defaults in the paper's scenario), computing the network the exported way
(`Agent.dist_and_value`): the rollout (policy forward without autograd plus the Rust env step, per
env step) and the update (forward and backward of a minibatch, per sample and epoch), each measured
alone, and the trainer's throughput ceiling they imply. `bench_trainer.py` measures today's trainer
against that one, whole iterations side by side.

    steps/s = 1 / (1 / rollout + update_epochs / update)

The update is the larger cost: even with a free rollout the ceiling is update / update_epochs.
Options that do not change the algorithm are measured beside the default: more envs per rollout,
`torch.inference_mode`, two torch threads, bf16 autocast and `torch.compile` for the update.

    python bench_ppo.py --scenario ../scenarios/navistar.toml
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import ppo


def rollout_rate(agent, args, envs: int, steps: int, inference: bool) -> float:
    env = ppo.make_env(args, envs)
    obs, _ = env.reset(seed=1)
    o = ppo.to_torch(obs)
    ctx = torch.inference_mode if inference else torch.no_grad
    t0 = time.perf_counter()
    for _ in range(steps):
        with ctx():
            dist, _ = agent.dist_and_value(o)
            action = dist.sample()
        obs, *_ = env.step(action.numpy())
        o = ppo.to_torch(obs)
    return envs * steps / (time.perf_counter() - t0)


def update_rate(agent, args, minibatch: int, repeats: int, bf16=False, compiled=False) -> float:
    env = ppo.make_env(args, 64)
    obs, _ = env.reset(seed=2)
    o = ppo.to_torch(obs)
    batch = {k: v.repeat(minibatch // 64, *[1] * (v.dim() - 1)) for k, v in o.items()}
    action = torch.zeros(minibatch, 2)
    optimizer = torch.optim.Adam(agent.parameters(), lr=1e-5)

    def loss_of(b, a):
        dist, v = agent.dist_and_value(b)
        return -dist.log_prob(a).sum(-1).mean() + v.pow(2).mean() - dist.entropy().sum(-1).mean()

    f = torch.compile(loss_of) if compiled else loss_of

    def once():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = f(batch, action)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
        optimizer.step()

    once()
    once()  # warm-up (and compilation)
    t0 = time.perf_counter()
    for _ in range(repeats):
        once()
    return minibatch * repeats / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="../scenarios/navistar.toml")
    p.add_argument("--steps", type=int, default=60, help="rollout steps measured per setting")
    p.add_argument("--repeats", type=int, default=8, help="minibatch updates measured per setting")
    p.add_argument("--compile", action="store_true", help="also measure torch.compile (slow to start)")
    a = p.parse_args()
    args = ppo.parse_args(["--scenario", a.scenario])
    torch.manual_seed(0)
    np.random.seed(0)
    agent = ppo.build_agent(args)
    minibatch = args.num_envs * args.num_steps // args.num_minibatches
    rows = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for envs in (args.num_envs, 128):
            for inference in (False, True):
                r = rollout_rate(agent, args, envs, a.steps, inference)
                rows.append((f"rollout, {envs} envs, {'inference_mode' if inference else 'no_grad'}, {threads} thread(s)",
                             r, "env steps/s"))
        for bf16 in (False, True):
            r = update_rate(agent, args, minibatch, a.repeats, bf16=bf16)
            rows.append((f"update, minibatch {minibatch}, {'bf16' if bf16 else 'fp32'}, {threads} thread(s)",
                         r, "samples/s per epoch"))
        r = update_rate(agent, args, 4 * minibatch, max(2, a.repeats // 4))
        rows.append((f"update, minibatch {4 * minibatch}, fp32, {threads} thread(s)", r, "samples/s per epoch"))
        if a.compile:
            r = update_rate(agent, args, minibatch, a.repeats, compiled=True)
            rows.append((f"update, minibatch {minibatch}, torch.compile, {threads} thread(s)", r,
                         "samples/s per epoch"))
    for name, rate, unit in rows:
        print(f"{name:<62} {rate:9.0f} {unit}")
    torch.set_num_threads(1)
    roll = rows[0][1]
    upd = next(r for n, r, _ in rows if n.startswith(f"update, minibatch {minibatch}, fp32, 1"))
    best_upd = max(r for n, r, u in rows if n.startswith("update"))
    best_roll = max(r for n, r, u in rows if n.startswith("rollout"))
    e = args.update_epochs
    print(f"default ({args.num_envs} envs x {args.num_steps} steps, {e} epochs, minibatch {minibatch}, 1 thread): "
          f"{1 / (1 / roll + e / upd):.0f} env steps/s")
    print(f"best measured parts together: {1 / (1 / best_roll + e / best_upd):.0f} env steps/s; "
          f"ceiling with a free rollout: {best_upd / e:.0f}")


if __name__ == "__main__":
    main()
