"""The PPO trainer side by side with an earlier one (by default the trainer before
`RLNM.train_features`), on the RLNM's own configuration (`ppo.py`'s defaults: 32 envs x 128 steps,
4 epochs of 8 minibatches, one torch thread).

`speed`: runs the two trainers in turn, ABAB..., each for `--updates` full PPO iterations (rollout and
update) from the same seed, as separate processes, and reads each iteration's wall time from the
run's `curve.csv`; the first iteration is left out (warm-up), so a run's figure is env steps over the
wall time of iterations 2..N. Prints every run (with the load average beside it: other work on the
machine shows there), the median and spread of each trainer and the ratio of every A/B pair.

`curves`: trains both from the same seed for `--steps` env steps and prints their learning curves
side by side (mean episode return and success rate per iteration, every `--every` iterations).

    python bench_trainer.py speed --repeats 5 --updates 6
    python bench_trainer.py curves --steps 200000

The earlier trainer (`ppo.py` and `model.py` at `--reference`) is taken from git into a temporary
folder; both run in this interpreter's environment.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REFERENCE = "1da72c4"  # the trainer before train_features


def reference_dir(rev: str, into: Path) -> Path:
    for name in ("ppo.py", "model.py"):
        text = subprocess.run(["git", "show", f"{rev}:training/{name}"], cwd=HERE, check=True,
                              capture_output=True, text=True).stdout
        (into / name).write_text(text)
    return into


def train(code_dir: Path, run_dir: Path, steps: int, extra=()) -> list[dict]:
    cmd = [sys.executable, str(code_dir / "ppo.py"), "--run-dir", str(run_dir), "--total-timesteps", str(steps),
           "--eval-episodes", "0", *extra]
    subprocess.run(cmd, cwd=HERE, check=True, stdout=subprocess.DEVNULL)
    return list(csv.DictReader((run_dir / "curve.csv").open()))


def speed(args, ref: Path, out: Path):
    batch = 32 * 128
    rates = {"reference": [], "new": []}
    print(f"{'run':>4} {'trainer':>10} {'env steps/s':>12} {'load avg (1 min) before, after':>32}")
    for rep in range(args.repeats):
        for name, code in (("reference", ref), ("new", HERE)):
            before = os.getloadavg()[0]
            rows = train(code, out / f"{name}-{rep}", args.updates * batch)
            after = os.getloadavg()[0]
            wall = float(rows[-1]["wall_s"]) - float(rows[0]["wall_s"])
            rate = (len(rows) - 1) * batch / wall
            rates[name].append(rate)
            print(f"{rep:>4} {name:>10} {rate:12.0f} {before:15.2f}, {after:.2f}", flush=True)
    ratios = [n / r for n, r in zip(rates["new"], rates["reference"])]
    for name, r in rates.items():
        print(f"{name:>10}: median {statistics.median(r):.0f} env steps/s (min {min(r):.0f}, max {max(r):.0f})")
    print(f"ratio new / reference per pair: {', '.join(f'{x:.2f}' for x in ratios)}; "
          f"median {statistics.median(ratios):.2f} (min {min(ratios):.2f}, max {max(ratios):.2f})")


def curves(args, ref: Path, out: Path):
    runs = {}
    for name, code in (("reference", ref), ("new", HERE)):
        t0 = time.time()
        runs[name] = train(code, out / f"curve-{name}", args.steps, ("--seed", str(args.seed)))
        print(f"{name}: {args.steps} env steps in {time.time() - t0:.0f} s (process wall, start-up included)",
              flush=True)
    a, b = runs["reference"], runs["new"]
    print("| update | env steps | return, reference | return, new | success, reference | success, new |")
    print("|---|---|---|---|---|---|")
    for i in range(len(a)):
        if (i + 1) % args.every == 0 or i == len(a) - 1:
            print(f"| {a[i]['update']} | {a[i]['global_step']} | {float(a[i]['return']):.2f} | {float(b[i]['return']):.2f} "
                  f"| {float(a[i]['success']):.2f} | {float(b[i]['success']):.2f} |")
    for key in ("return", "success", "collision"):
        for lo, hi in ((0, len(a) // 2), (len(a) // 2, len(a))):
            ma = statistics.mean(float(r[key]) for r in a[lo:hi])
            mb = statistics.mean(float(r[key]) for r in b[lo:hi])
            print(f"mean {key} over updates {lo + 1}..{hi}: reference {ma:.3f}, new {mb:.3f}")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["speed", "curves"])
    p.add_argument("--reference", default=REFERENCE, help="git revision of the earlier trainer")
    p.add_argument("--out", default="runs/bench-trainer", help="where the runs go")
    p.add_argument("--repeats", type=int, default=5, help="speed: A/B pairs")
    p.add_argument("--updates", type=int, default=6, help="speed: PPO iterations per run (the first is left out)")
    p.add_argument("--steps", type=int, default=200_000, help="curves: env steps per trainer")
    p.add_argument("--seed", type=int, default=1, help="curves: the seed of both runs")
    p.add_argument("--every", type=int, default=5, help="curves: print every this many iterations")
    args = p.parse_args()
    out = (HERE / args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        ref = reference_dir(args.reference, Path(tmp))
        (speed if args.mode == "speed" else curves)(args, ref, out)


if __name__ == "__main__":
    main()
