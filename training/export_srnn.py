"""Export an SRNN checkpoint (training/srnn.py) to ONNX for the SALM server, and write parity fixtures.

The graph is one step of the network at any batch and any number of humans N:

    inputs   robot_node [B, 7], temporal_edges [B, 2], spatial_edges [B, N, 2],
             h_node [B, node_rnn], h_temporal [B, edge_rnn], h_spatial [B, N, edge_rnn]
    outputs  action [B, 2] (the Gaussian's mean: world velocity, m/s, before the v_pref clip),
             value [B], h_node_out, h_temporal_out, h_spatial_out (the next step's states)

Metadata (`metadata_props`): input_spec (`crowdsim::srnn::INPUT_SPEC`), node_rnn, edge_rnn, the
training config and commit. The GRUs are exported as ONNX `GRU` nodes (TorchScript exporter).

    python export_srnn.py --checkpoint checkpoints/srnn.pt --out ../models/srnn.onnx \
        --fixtures ../tests/fixtures/srnn_parity.json

The fixture file holds whole stretches of real episodes (the DS-RNN scene, and the paper's with 11
people so that N differs), stepped with the exported graph from zero states: each step's inputs and
the torch action, so the Rust test can replay a sequence through the server's own state handling.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import onnx
import torch

import crowdsim_py
from srnn import INPUTS, ROOT, SRNN, build, make_env, to_torch

OPSET = 17
NAMES_IN = ["robot_node", "temporal_edges", "spatial_edges", "h_node", "h_temporal", "h_spatial"]
NAMES_OUT = ["action", "value", "h_node_out", "h_temporal_out", "h_spatial_out"]


class Step(torch.nn.Module):
    def __init__(self, net: SRNN):
        super().__init__()
        self.net = net

    def forward(self, robot_node, temporal_edges, spatial_edges, h_node, h_temporal, h_spatial):
        return self.net(robot_node, temporal_edges, spatial_edges, h_node, h_temporal, h_spatial)


def export(net: SRNN, cfg: dict, out: Path) -> None:
    b, n = 2, 5  # a batch of 2 or more, or the tracer bakes the batch axis in
    example = (torch.randn(b, 7), torch.randn(b, 2), torch.randn(b, n, 2), *net.initial_state(b, n))
    dyn = {"robot_node": {0: "batch"}, "temporal_edges": {0: "batch"}, "spatial_edges": {0: "batch", 1: "humans"},
           "h_node": {0: "batch"}, "h_temporal": {0: "batch"}, "h_spatial": {0: "batch", 1: "humans"},
           "action": {0: "batch"}, "value": {0: "batch"}, "h_node_out": {0: "batch"},
           "h_temporal_out": {0: "batch"}, "h_spatial_out": {0: "batch", 1: "humans"}}
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(Step(net).eval(), example, str(out), input_names=NAMES_IN, output_names=NAMES_OUT,
                      opset_version=OPSET, dynamic_axes=dyn, dynamo=False)
    m = onnx.load(str(out))
    meta = {
        "input_spec": crowdsim_py.SRNN_INPUT_SPEC,
        "node_rnn": str(net.sizes["node_rnn"]),
        "edge_rnn": str(net.sizes["edge_rnn"]),
        "sizes": json.dumps(net.sizes, sort_keys=True),
        "action": "mean of the Gaussian: world velocity (vx, vy), m/s; clip to v_pref by norm",
        "training_commit": cfg.get("training_commit", "unknown"),
        "config": json.dumps(cfg, sort_keys=True),
    }
    del m.metadata_props[:]
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.checker.check_model(m)
    onnx.save(m, str(out))


def f32(a) -> list:
    return [float(x) for x in np.asarray(a, dtype=np.float32).ravel()]


def sequences(net: SRNN, cfg: dict, scenario: Path, count: int, steps: int) -> list:
    """Up to `steps` steps of the first `count` episodes (seeds 1000..) that last 10 steps or more, the
    policy's mean driving the robot from zero states."""
    out = []
    for seed in range(1000, 1100):
        if len(out) == count:
            break
        env = make_env({**cfg, "scenario": str(scenario)}, 1, autoreset=False, task="p2p")
        env.reset(seed=seed)
        inp = to_torch(env.srnn_input())
        state = net.initial_state(1, inp["spatial_edges"].shape[1])
        rows = []
        for _ in range(steps):
            with torch.inference_mode():
                mean, _, *state = net(*(inp[k] for k in INPUTS), *state)
            raw = env.srnn_input()
            rows.append({"robot_node": f32(raw["robot_node"]), "temporal_edges": f32(raw["temporal_edges"]),
                         "spatial_edges": f32(raw["spatial_edges"]), "human_ids": [int(i) for i in raw["human_ids"][0]],
                         "action": f32(mean)})
            _, _, term, trunc, _ = env.step_velocity(mean.numpy().astype(np.float64))
            if term[0] or trunc[0]:
                break
            inp = to_torch(env.srnn_input())
        if len(rows) >= 10:
            out.append({"scenario": scenario.name, "seed": seed, "steps": rows})
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--out", default=str(ROOT / "models" / "srnn.onnx"))
    p.add_argument("--fixtures", help="also write parity fixtures to this JSON")
    args = p.parse_args()
    torch.manual_seed(0)
    ckpt = torch.load(args.checkpoint, weights_only=False)
    cfg = ckpt["config"]
    net = build(cfg)
    net.load_state_dict(ckpt["net"])
    net.eval()
    export(net, cfg, Path(args.out))

    import onnxruntime as ort

    sess = ort.InferenceSession(args.out, providers=["CPUExecutionProvider"])
    worst = 0.0
    for b, n in [(1, 1), (1, 5), (3, 11)]:
        x = (torch.randn(b, 7), torch.randn(b, 2), torch.randn(b, n, 2) * 3,
             torch.randn(b, net.sizes["node_rnn"]) * 0.3, torch.randn(b, net.sizes["edge_rnn"]) * 0.3,
             torch.randn(b, n, net.sizes["edge_rnn"]) * 0.3)
        with torch.inference_mode():
            want = net(*x)
        got = sess.run(NAMES_OUT, {k: v.numpy() for k, v in zip(NAMES_IN, x)})
        worst = max(worst, max(float(np.abs(g - w.numpy()).max()) for g, w in zip(got, want)))
    print(f"wrote {args.out} ({Path(args.out).stat().st_size} bytes), onnxruntime vs torch max |diff| = {worst:.2e}")
    assert worst < 1e-4, worst

    if args.fixtures:
        fixture = {
            "input_spec": crowdsim_py.SRNN_INPUT_SPEC,
            "sizes": net.sizes,
            "sequences": sequences(net, cfg, ROOT / "scenarios" / "dsrnn.toml", 2, 40)
            + sequences(net, cfg, ROOT / "scenarios" / "navistar.toml", 1, 30),
        }
        Path(args.fixtures).parent.mkdir(parents=True, exist_ok=True)
        Path(args.fixtures).write_text(json.dumps(fixture))
        print(f"wrote {args.fixtures} ({Path(args.fixtures).stat().st_size} bytes)")


if __name__ == "__main__":
    main()
