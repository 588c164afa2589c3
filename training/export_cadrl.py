"""Export a CADRL checkpoint (training/cadrl.py) to ONNX for the SALM server, and write parity fixtures.

The graph is the value network alone: input `joint_state` float32 [N, 13] (N dynamic; the layout is
`cadrl.JOINT_STATE_SPEC`, documented in cadrl.py), output `value` float32 [N, 1]. The server builds
the 81 x (humans) joint states of one decision itself and makes one batched call. Metadata
(`metadata_props`): joint_state_spec, joint_state_fields, actions (the 81 world velocities for
v_pref = 1 as JSON; scale by the robot's v_pref), speed_samples, rotation_samples, gamma, time_step,
v_pref, reward (the lookahead's reward as JSON), value_reduction ("min over humans"),
training_commit, config (the training config as JSON).

    python export_cadrl.py --checkpoint checkpoints/cadrl.pt --out ../models/cadrl.onnx \
        --fixtures ../tests/fixtures/cadrl_parity.json

The fixture file holds (1) joint-state batches of sizes 1, 2, 5, 81 and 405 taken from real
crowdsim states and the PyTorch values for them, and (2) whole decisions: the raw robot and human
states, the 81 x N joint states the lookahead built, each action's reward, min value and score, and
the chosen action, so the Rust side can test its joint-state construction and decision rule too.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import onnx
import torch
from crowdsim_py import cadrl_joint_states, cadrl_lookahead_rows

import cadrl
from cadrl import JOINT_STATE_SPEC, CrowdEnv, Lookahead, Params, action_set

OPSET = 17
FIELDS = "dg,v_pref,theta,radius,vx,vy,px1,py1,vx1,vy1,radius1,da,radius_sum"


def export(model, cfg: dict, out: Path, example: np.ndarray) -> dict:
    assert example.shape[0] >= 2, "trace with a batch of 2 or more, or the batch axis is baked in"
    batch = torch.export.Dim("batch", min=1, max=65536)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(
        model,
        (torch.from_numpy(example.astype(np.float32)),),
        str(out),
        input_names=["joint_state"],
        output_names=["value"],
        opset_version=OPSET,
        dynamo=True,
        dynamic_shapes={"state": {0: batch}},
        external_data=False,
    )
    m = onnx.load(str(out))
    reward = {
        "success": cfg["success_reward"],
        "collision": cfg["collision_penalty"],
        "discomfort_dist": cfg["discomfort_dist"],
        "discomfort_penalty_factor": cfg["discomfort_penalty_factor"],
    }
    acts = action_set(1.0, cfg["speed_samples"], cfg["rotation_samples"])
    meta = {
        "joint_state_spec": JOINT_STATE_SPEC,
        "joint_state_fields": FIELDS,
        "actions": json.dumps([[float(x), float(y)] for x, y in acts]),
        "speed_samples": str(cfg["speed_samples"]),
        "rotation_samples": str(cfg["rotation_samples"]),
        "gamma": str(cfg["gamma"]),
        "time_step": str(cfg["time_step"]),
        "v_pref": "1.0",
        "reward": json.dumps(reward, sort_keys=True),
        "value_reduction": "min over humans",
        "training_commit": cfg.get("training_commit", "unknown"),
        "config": json.dumps({k: v for k, v in cfg.items() if k != "train_scenario"}, sort_keys=True),
    }
    del m.metadata_props[:]
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.checker.check_model(m)
    onnx.save(m, str(out))
    return meta


def f32_list(a: np.ndarray) -> list:
    """float32 values as JSON numbers with their shortest round-trip digits."""
    return np.asarray(a, np.float32).astype(str).astype(np.float64).tolist()


def sample_states(model, params, scenario_text: str, seeds=(1000, 1001, 1002), at_steps=(0, 4, 8, 12, 16, 20)):
    """Raw states met while the greedy policy drives in the test scene."""
    env = CrowdEnv(task="p2p", scenario_toml=scenario_text)
    policy = Lookahead(model, params)
    out = []
    for seed in seeds:
        env.reset(seed=seed)
        for t in range(max(at_steps) + 1):
            s = env.raw_state()
            if t in at_steps:
                out.append(s)
            _, _, term, trunc, _ = env.step_velocity(policy.velocity(policy.act(s["robot"], s["humans"])))
            if term or trunc:
                break
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="checkpoint.pt written by cadrl.py train")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument("--fixtures", help="also write parity fixtures to this JSON")
    p.add_argument("--scenario", default=str(cadrl.ROOT / "scenarios" / "crowdnav.toml"))
    args = p.parse_args()
    torch.set_num_threads(1)
    model, ckpt = cadrl.load_model(args.checkpoint)
    cfg = dict(ckpt["config"])
    st = ckpt.get("state", {})
    cfg.update(rl_episodes_done=st.get("episode"), wall_s=round(st.get("wall_s", 0.0), 1))
    text = Path(args.scenario).read_text()
    params = Params(argparse.Namespace(**cfg), cfg["time_step"])
    states = sample_states(model, params, text)
    policy = Lookahead(model, params)
    policy.ensure_actions(float(states[0]["robot"][7]))
    all_js = np.concatenate([cadrl_joint_states(s["robot"], s["humans"]) for s in states])
    meta = export(model, cfg, Path(args.out), all_js[:8])

    import onnxruntime as ort

    sess = ort.InferenceSession(args.out, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    batches = []
    worst = 0.0
    for size in (1, 2, 5, 81, 405):
        if size == 405:  # one whole decision: 81 actions x 5 humans
            s = states[1]
            js = cadrl_lookahead_rows(s["robot"], s["humans"], policy.actions, params.dt)
        else:
            js = all_js[rng.choice(len(all_js), size, replace=len(all_js) < size)].astype(np.float32)
        with torch.no_grad():
            want = model(torch.from_numpy(js)).numpy()
        got = sess.run(["value"], {"joint_state": js})[0]
        assert got.shape == (size, 1)
        worst = max(worst, float(np.abs(got - want).max()))
        batches.append({"joint_states": f32_list(js), "values": f32_list(want[:, 0])})
    print(f"wrote {args.out} ({Path(args.out).stat().st_size} bytes), onnxruntime vs torch max |diff| = {worst:.2e}")
    print({k: v for k, v in meta.items() if k not in ("config", "actions")})
    if args.fixtures:
        decisions = []
        for s in states[:4]:
            scores, rewards, vmin = policy.scores(s["robot"], s["humans"])
            js = cadrl_lookahead_rows(s["robot"], s["humans"], policy.actions, params.dt)
            decisions.append({
                "robot": s["robot"].tolist(),
                "humans": s["humans"].tolist(),
                "time_step": float(s["time_step"]),
                "joint_states": f32_list(js),
                "rewards": rewards.tolist(),
                "min_values": vmin.tolist(),
                "scores": scores.tolist(),
                "action": int(policy.act(s["robot"], s["humans"])),
            })
        fixture = {
            "about": "CADRL value network parity (training/export_cadrl.py): joint-state batches with the "
                     "PyTorch values, and whole lookahead decisions from crowdsim states in scenarios/crowdnav.toml",
            "model": str(Path(args.out)),
            "joint_state_spec": JOINT_STATE_SPEC,
            "joint_state_fields": FIELDS.split(","),
            "robot_fields": ["px", "py", "vx", "vy", "radius", "gx", "gy", "v_pref"],
            "human_fields": ["px", "py", "vx", "vy", "radius"],
            "actions": policy.actions.tolist(),
            "gamma": params.gamma,
            "time_step": params.dt,
            "reward": json.loads(meta["reward"]),
            "batches": batches,
            "decisions": decisions,
        }
        Path(args.fixtures).parent.mkdir(parents=True, exist_ok=True)
        Path(args.fixtures).write_text(json.dumps(fixture))
        print(f"wrote {args.fixtures} ({Path(args.fixtures).stat().st_size} bytes)")


if __name__ == "__main__":
    main()
