#!/usr/bin/env python3
"""Paired difference between two methods run on the same seeds: method A minus method B, per episode,
for the social score and for success, averaged over the tasks with equal weight, with a 95 %
percentile-bootstrap interval (each task's episodes resampled on their own, 2,000 resamples, fixed
seed). On the same seeds both methods meet the same crowds, so the paired interval is much narrower
than the two methods' own intervals side by side.

    salm eval --method salm   --task p2p --scenario scenarios/navistar.toml --episodes 500 --seed 1000 --json a-p2p.json
    salm eval --method salm   --task hf  ... --json a-hf.json
    salm eval --method sa-lfm --task p2p ... --json b-p2p.json   (and b-hf.json)
    python3 scripts/paired_difference.py --a a-p2p.json a-hf.json --b b-p2p.json b-hf.json

Needs only the standard library.
"""

import argparse
import json
import random
import sys


def episodes(path):
    report = json.load(open(path))
    return report["method"], report["task"], {e["seed"]: e for e in report["per_episode"]}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--a", nargs="+", required=True, help="salm eval --json reports of method A, one per task")
    p.add_argument("--b", nargs="+", required=True, help="the same tasks and seeds for method B")
    p.add_argument("--resamples", type=int, default=2000)
    args = p.parse_args()
    if len(args.a) != len(args.b):
        sys.exit("--a and --b need one report per task each")
    groups = {"ss": [], "success": []}
    names = set()
    for pa, pb in zip(args.a, args.b):
        ma, ta, ea = episodes(pa)
        mb, tb, eb = episodes(pb)
        if ta != tb or set(ea) != set(eb):
            sys.exit(f"{pa} and {pb} are not the same task and seeds")
        names.add((ma, mb))
        for key in groups:
            groups[key].append([float(ea[s][key]) - float(eb[s][key]) for s in sorted(ea)])
    rng = random.Random(7)
    (ma, mb), = names
    for key, diffs in groups.items():
        mean = sum(sum(d) / len(d) for d in diffs) / len(diffs)
        boots = sorted(
            sum(sum(d[rng.randrange(len(d))] for _ in d) / len(d) for d in diffs) / len(diffs)
            for _ in range(args.resamples)
        )
        lo, hi = boots[int(0.025 * (len(boots) - 1))], boots[int(round(0.975 * (len(boots) - 1)))]
        unit = (100.0, " points of SR") if key == "success" else (1.0, " SS")
        print(f"{ma} - {mb}, {key}: {mean * unit[0]:+.2f}{unit[1]} (95 % interval {lo * unit[0]:+.2f} .. {hi * unit[0]:+.2f})")


if __name__ == "__main__":
    main()
