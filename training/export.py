"""Export a PPO checkpoint to ONNX for the SALM server (`src/rlnm`), and write parity fixtures.

The graph is the deterministic policy: inputs `human [B, H, N_MAX, F_H]`, `mask [B, H, N_MAX]`,
`robot [B, F_R]`, `guidance [B, F_G]` (float32, batch axis dynamic), outputs `action [B, 2]` (target
frame, in [-1, 1]) and `value [B]`. Metadata (`metadata_props`) carries what the server checks before
it serves the model: feature_spec, H, N_max, F_H, F_R, F_G, guidance_conditioned, plus the training
commit and the training config as JSON.

    python training/export.py --checkpoint runs/rlnm/checkpoint.pt --out models/rlnm.onnx
    python training/export.py --checkpoint ... --out ... --fixtures tests/fixtures/rlnm_parity.json

The fixture file holds policy inputs taken from real env states (crowdsim_py, i.e. crowdsim::features),
an empty scene (nobody in view) and a crowd of twenty among them, and the PyTorch outputs for them; the Rust parity test runs the same inputs through ONNX Runtime.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

import crowdsim_py
from crowdsim_py import F_G, F_H, F_R, H, N_MAX, CrowdEnv
from model import RLNM, Agent, load_agent_weights

INPUTS = ("human", "mask", "robot", "guidance")
OUTPUTS = ("action", "value")
OPSET = 17


class Policy(nn.Module):
    def __init__(self, net: RLNM):
        super().__init__()
        self.net = net

    def forward(self, human, mask, robot, guidance):
        return self.net(human, mask, robot, guidance)


def load_agent(path: Path):
    ckpt = torch.load(path, weights_only=False)
    cfg = ckpt["args"]
    agent = Agent(RLNM(H, N_MAX, F_H, F_R, F_G, cfg["d_model"], cfg["heads"]))
    load_agent_weights(agent, ckpt["agent"])
    agent.eval()
    return agent, cfg, ckpt


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


# Scenes the fixtures add to the default ones (seed, task, scenario_mix): nobody in view at all,
# and twenty pedestrians (every column in use).
EXTRA_SCENES = ((10, "p2p", {"humans": [0, 0], "user_probability": 0.0}), (11, "hf", {"humans": [20, 20]}))


def sample_inputs(cfg, seeds=(0, 1, 2, 3), at_steps=(0, 2, 6), agent: Agent | None = None, extra=()):
    """Policy inputs from real episodes: for each seed, the observations at `at_steps` while the
    (deterministic) policy drives, so the states look like those the server will see; `extra` adds
    `EXTRA_SCENES`-like (seed, task, scenario_mix) episodes."""
    batch = {k: [] for k in INPUTS}
    scenes = [(seed, "p2p" if seed % 2 == 0 else "hf", None) for seed in seeds] + list(extra)
    for seed, task, mix in scenes:
        env = CrowdEnv(task=task, guidance_conditioned=cfg["guidance_conditioned"], randomize_guidance=1.0,
                       scenario_mix=mix)
        obs, _ = env.reset(seed=seed)
        for t in range(max(at_steps) + 1):
            if t in at_steps:
                for k in INPUTS:
                    batch[k].append(obs[k])
            if agent is None:
                action = np.array([1.0, 0.0], np.float32)
            else:
                with torch.no_grad():
                    action = agent.net(**{k: torch.from_numpy(obs[k][None]) for k in INPUTS})[0][0].numpy()
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
    return {k: np.stack(v).astype(np.float32) for k, v in batch.items()}


def export(agent: Agent, cfg: dict, out: Path):
    policy = Policy(agent.net).eval()
    example = sample_inputs(cfg, seeds=(0, 1), at_steps=(0, 1), agent=None)
    args = tuple(torch.from_numpy(example[k]) for k in INPUTS)
    batch = torch.export.Dim("batch", min=1, max=4096)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(
        policy,
        args,
        str(out),
        input_names=list(INPUTS),
        output_names=list(OUTPUTS),
        opset_version=OPSET,
        dynamo=True,
        dynamic_shapes={k: {0: batch} for k in INPUTS},
        external_data=False,
    )
    model = onnx.load(str(out))
    meta = {
        "feature_spec": crowdsim_py.FEATURE_SPEC,
        "H": str(H),
        "N_max": str(N_MAX),
        "F_H": str(F_H),
        "F_R": str(F_R),
        "F_G": str(F_G),
        "guidance_conditioned": "true" if cfg["guidance_conditioned"] else "false",
        "training_commit": cfg.get("training_commit") or git_commit(),
        "config": json.dumps(cfg, sort_keys=True),
    }
    del model.metadata_props[:]
    for k, v in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, str(out))
    return meta


def check_with_onnxruntime(path: Path, agent: Agent, inputs: dict) -> float:
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(list(OUTPUTS), {k: inputs[k] for k in INPUTS})
    with torch.no_grad():
        want = agent.net(**{k: torch.from_numpy(inputs[k]) for k in INPUTS})
    return max(float(np.abs(g - w.numpy()).max()) for g, w in zip(got, want))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="checkpoint.pt written by ppo.py")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument("--fixtures", help="also write parity fixtures (inputs + PyTorch outputs) to this JSON")
    args = p.parse_args()
    agent, cfg, ckpt = load_agent(Path(args.checkpoint))
    cfg = {**cfg, "global_step": ckpt["global_step"], "updates": ckpt["update"], "wall_s": round(ckpt["wall_s"], 1)}
    meta = export(agent, cfg, Path(args.out))
    inputs = sample_inputs(cfg, agent=agent, extra=EXTRA_SCENES)
    err = check_with_onnxruntime(Path(args.out), agent, inputs)
    print(f"wrote {args.out} ({Path(args.out).stat().st_size} bytes), onnxruntime vs torch max |diff| = {err:.2e}")
    print({k: v for k, v in meta.items() if k != "config"})
    if args.fixtures:
        with torch.no_grad():
            action, value = agent.net(**{k: torch.from_numpy(inputs[k]) for k in INPUTS})
        fixture = {
            "about": "policy inputs from crowdsim episodes and the PyTorch outputs for them (training/export.py)",
            "model": str(Path(args.out)),
            "feature_spec": crowdsim_py.FEATURE_SPEC,
            "batch": int(inputs["human"].shape[0]),
            "inputs": {k: inputs[k].ravel().tolist() for k in INPUTS},
            "shapes": {k: list(inputs[k].shape) for k in INPUTS},
            "action": action.numpy().ravel().tolist(),
            "value": value.numpy().ravel().tolist(),
        }
        Path(args.fixtures).parent.mkdir(parents=True, exist_ok=True)
        Path(args.fixtures).write_text(json.dumps(fixture))
        print(f"wrote {args.fixtures}")


if __name__ == "__main__":
    main()
