"""Tests of scripts/paired_difference.py on hand-made reports."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).with_name("paired_difference.py")


def report(tmp, name, method, task, ss, success):
    path = tmp / name
    episodes = [{"seed": i, "ss": s, "success": ok} for i, (s, ok) in enumerate(zip(ss, success))]
    path.write_text(json.dumps({"method": method, "task": task, "per_episode": episodes}))
    return str(path)


def run(*args):
    out = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)
    return out.returncode, out.stdout + out.stderr


def test_a_constant_gap_is_reported_exactly(tmp_path):
    a = [report(tmp_path, f"a-{t}.json", "salm", t, [80.0] * 20, [True] * 20) for t in ("p2p", "hf")]
    b = [report(tmp_path, f"b-{t}.json", "sa-lfm", t, [78.0] * 20, [True] * 10 + [False] * 10) for t in ("p2p", "hf")]
    code, out = run("--a", *a, "--b", *b)
    assert code == 0, out
    assert "salm - sa-lfm, ss: +2.00 SS (95 % interval +2.00 .. +2.00)" in out
    assert "success: +50.00 points of SR" in out


def test_reports_of_different_seeds_are_refused(tmp_path):
    a = report(tmp_path, "a.json", "salm", "p2p", [1.0, 2.0], [True, True])
    b = report(tmp_path, "b.json", "sa-lfm", "p2p", [1.0], [True])
    code, out = run("--a", a, "--b", b)
    assert code != 0 and "not the same task and seeds" in out
