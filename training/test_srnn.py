"""Tests of training/srnn.py and export_srnn.py (need torch; `python -m pytest -q training/test_srnn.py`):
the update's unrolled sequences equal stepping the network (resets included), the attention's
temperature follows the number of humans, the exported graph equals torch for any batch and number
of humans, the binding's SRNN input is what DS-RNN reads, and a short training run writes what
`--resume` needs."""

import json
import math

import numpy as np
import onnxruntime as ort
import torch

import export_srnn
import srnn


def small():
    torch.manual_seed(0)
    return srnn.SRNN(edge_rnn=16, node_rnn=16, node_out=32, embed=8, attention=8)


def test_unroll_equals_stepping_with_episode_starts():
    net = small()
    T, B, N = 12, 3, 4
    x = (torch.randn(T, B, 7), torch.randn(T, B, 2), torch.randn(T, B, N, 2))
    keeps = torch.ones(T, B)
    keeps[4, 0] = 0
    keeps[9, 2] = 0
    state = tuple(torch.randn_like(s) for s in net.initial_state(B, N))
    means, values = net.unroll(*x, state, keeps)
    s = state
    for t in range(T):
        s = srnn.mask_state(s, keeps[t])
        m, v, *s = net(x[0][t], x[1][t], x[2][t], *s)
        torch.testing.assert_close(means[t], m, atol=1e-5, rtol=0)
        torch.testing.assert_close(values[t], v, atol=1e-5, rtol=0)


def test_an_episode_start_forgets_the_state():
    net = small()
    x = (torch.randn(1, 7), torch.randn(1, 2), torch.randn(1, 3, 2))
    fresh = net(*x, *net.initial_state(1, 3))[0]
    carried = tuple(torch.randn_like(s) for s in net.initial_state(1, 3))
    masked = net(*x, *srnn.mask_state(carried, torch.zeros(1)))[0]
    torch.testing.assert_close(fresh, masked)
    assert not torch.allclose(fresh, net(*x, *carried)[0])


def test_the_temperature_is_the_number_of_humans_over_root_attention():
    net = small()
    out_t = torch.randn(1, 16)
    out_s = torch.randn(1, 5, 16)
    scores = (net.attention_temporal(out_t).unsqueeze(1) * net.attention_spatial(out_s)).sum(-1)
    want = torch.softmax(scores * 5 / math.sqrt(8), -1)
    count = torch.ones_like(scores).sum(-1, keepdim=True)
    torch.testing.assert_close(torch.softmax(scores * count * net.attention_scale, -1), want)


def test_the_exported_graph_equals_torch_for_any_batch_and_crowd(tmp_path):
    net = small().eval()
    out = tmp_path / "srnn.onnx"
    export_srnn.export(net, {"training_commit": "test"}, out)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    meta = sess.get_modelmeta().custom_metadata_map
    assert meta["input_spec"] == srnn.crowdsim_py.SRNN_INPUT_SPEC
    assert (int(meta["node_rnn"]), int(meta["edge_rnn"])) == (16, 16)
    for b, n in [(1, 1), (1, 5), (4, 11)]:
        x = (torch.randn(b, 7), torch.randn(b, 2), torch.randn(b, n, 2), *(torch.randn_like(s) for s in net.initial_state(b, n)))
        with torch.inference_mode():
            want = net(*x)
        got = sess.run(export_srnn.NAMES_OUT, {k: v.numpy() for k, v in zip(export_srnn.NAMES_IN, x)})
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w.numpy(), atol=1e-5)


def test_the_binding_gives_dsrnns_input():
    cfg = {"scenario": str(srnn.DSRNN_SCENARIO), "task": "p2p"}
    env = srnn.make_env(cfg, 2)
    env.reset(seed=7)
    x = env.srnn_input()
    raw = env.raw_state(0)
    px, py, vx, vy, radius, gx, gy, v_pref = raw["robot"]
    np.testing.assert_allclose(x["robot_node"][0], [px - gx, py - gy, radius, 0, 0, v_pref, math.pi / 2], atol=1e-5)
    np.testing.assert_allclose(x["temporal_edges"][0], [vx, vy], atol=1e-6)
    np.testing.assert_allclose(x["spatial_edges"][0], raw["humans"][:, :2] - [px, py], atol=1e-5)
    assert x["spatial_edges"].shape == (2, 5, 2)


def test_a_short_run_writes_its_checkpoint_curve_and_config(tmp_path):
    run = tmp_path / "run"
    srnn.main(["train", "--run-dir", str(run), "--total-timesteps", "720", "--num-envs", "4", "--num-steps", "30",
               "--edge-rnn", "16", "--node-rnn", "16", "--node-out", "32", "--save-every", "3", "--eval-episodes", "4"])
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    assert ckpt["update"] == 6 and ckpt["global_step"] == 720
    assert json.loads((run / "config.json").read_text())["input_spec"] == srnn.crowdsim_py.SRNN_INPUT_SPEC
    assert len((run / "curve.csv").read_text().splitlines()) == 7
    assert json.loads((run / "eval.json").read_text())["episodes"] == 4
