"""Tests of the trainer's way of computing the RLNM (need torch and the crowdsim binding;
`python -m pytest -q training/test_model.py`): `RLNM.train_features` and the closed-form Gaussian
give the exported network's outputs, log-probabilities and PPO loss (within 1e-5, absolute and
relative) and gradients (within 1e-5 of each gradient tensor's largest entry; both within 2e-5 of
the float64 values) on real env states, with the committed weights and perturbed ones, padded
columns cut and kept, an empty scene and short histories; padding is a suffix of the human columns
as the cut assumes; weights folded once per rollout give what each forward folds; the sampling
draws what `Normal.sample` draws; a short training run goes through. The empty scene (every mask
entry 0) gives a finite output that no padded row changes, through the "nobody" token, in torch and in
the exported ONNX graph; a checkpoint trained before the token keeps its function where anyone is in
view; the scenario mix reaches the trainer's envs."""

import json

import numpy as np
import pytest
import torch
from pathlib import Path

import ppo
from crowdsim_py import N_MAX
from model import Agent, columns_in_use, load_agent_weights

HERE = Path(__file__).parent
ATOL = RTOL = 1e-5  # values reach tens with the committed weights: float32 keeps about 1e-6 of them


def env_batch(n=64, steps=3, seed=2):
    """Policy inputs from a vectorised env after `steps` random actions (short histories if small)."""
    args = ppo.parse_args([])
    env = ppo.make_env(args, n)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, (n, 2)).astype(np.float32))
    return ppo.to_torch(obs)


def agent_with(weights: str | None) -> Agent:
    args = ppo.parse_args([])
    torch.manual_seed(0)
    agent = ppo.build_agent(args)
    if weights == "committed":
        load_agent_weights(agent, torch.load(HERE / "checkpoints" / "rlnm-stage3.pt", weights_only=False)["agent"])
    elif weights == "perturbed":
        with torch.no_grad():  # the "nobody" token last: the others draw what they drew before it
            named = agent.named_parameters()
            for _, p in sorted(named, key=lambda np_: np_[0] in ("net.nobody", "net.nobody_logit")):
                p.add_(0.2 * torch.randn_like(p))
    return agent


def with_fewer_humans(obs, rows=slice(0, 8), keep=5, empty_row=8):
    """Some scenes cut to `keep` humans and (unless `empty_row` is None) one scene emptied, as the env
    writes them (zeros)."""
    obs = {k: v.clone() for k, v in obs.items()}
    obs["human"][rows, :, keep:] = 0
    obs["mask"][rows, :, keep:] = 0
    if empty_row is not None:
        obs["human"][empty_row] = 0
        obs["mask"][empty_row] = 0
    return obs


def reference_loss(agent, obs, act, old_logp, adv, ret, clip=0.2, vf=0.5, ent=0.01):
    """The minibatch loss as the trainer computed it through `Agent.dist_and_value`."""
    dist, v = agent.dist_and_value(obs)
    logp = dist.log_prob(act).sum(-1)
    ratio = (logp - old_logp).exp()
    a = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = torch.max(-a * ratio, -a * ratio.clamp(1 - clip, 1 + clip)).mean()
    return pg - ent * dist.entropy().sum(-1).mean() + vf * 0.5 * ((v - ret) ** 2).mean(), logp, v


def train_loss(agent, obs, act, old_logp, adv, ret, clip=0.2, vf=0.5, ent=0.01):
    """The same loss the way ppo.py computes it now."""
    mean, v = agent.mean_and_value(obs)
    logp = agent.log_prob(mean, act)
    ratio = (logp - old_logp).exp()
    a = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = torch.max(-a * ratio, -a * ratio.clamp(1 - clip, 1 + clip)).mean()
    return pg - ent * agent.entropy() + vf * 0.5 * ((v - ret) ** 2).mean(), logp, v


def grads(agent, loss):
    agent.zero_grad()
    loss.backward()
    return {n: p.grad.clone() for n, p in agent.named_parameters()}


def loss_inputs(agent, obs):
    b = obs["robot"].shape[0]
    g = torch.Generator().manual_seed(1)
    act = torch.randn(b, 2, generator=g) * 0.5
    with torch.no_grad():
        old_logp = agent.dist_and_value(obs)[0].log_prob(act).sum(-1) + 0.05 * torch.randn(b, generator=g)
    return act, old_logp, torch.randn(b, generator=g), torch.randn(b, generator=g)


def assert_grads_close(got, want, tol, what):
    assert got.keys() == want.keys()
    for name, w in want.items():
        scale = max(1.0, float(w.abs().max()))
        torch.testing.assert_close(got[name].to(w.dtype), w, atol=tol * scale, rtol=0, msg=f"{what}: {name}")


@pytest.mark.parametrize("weights", ["committed", "perturbed"])
@pytest.mark.parametrize("steps", [0, 1, 6])
@pytest.mark.parametrize("fewer", [False, True])
def test_train_features_and_loss_equal_the_exported_network(weights, steps, fewer):
    torch.set_num_threads(1)
    agent = agent_with(weights)
    obs = env_batch(steps=steps)
    if fewer:
        obs = with_fewer_humans(obs)  # an empty scene included
    batch = loss_inputs(agent, obs)
    with torch.no_grad():
        z_ref = agent.net.features(obs["human"], obs["mask"], obs["robot"], obs["guidance"])
        z_new = agent.net.train_features(obs["human"], obs["mask"], obs["robot"], obs["guidance"])
        z_uncut = agent.net.train_features_uncut(obs["human"], obs["mask"], obs["robot"], obs["guidance"])
    torch.testing.assert_close(z_new, z_ref, atol=ATOL, rtol=RTOL)
    torch.testing.assert_close(z_uncut, z_ref, atol=ATOL, rtol=RTOL)
    loss_ref, logp_ref, v_ref = reference_loss(agent, obs, *batch)
    g_ref = grads(agent, loss_ref)
    loss_new, logp_new, v_new = train_loss(agent, obs, *batch)
    g_new = grads(agent, loss_new)
    torch.testing.assert_close(logp_new, logp_ref, atol=ATOL, rtol=RTOL)
    torch.testing.assert_close(v_new, v_ref, atol=ATOL, rtol=RTOL)
    torch.testing.assert_close(loss_new, loss_ref, atol=ATOL, rtol=RTOL)
    assert_grads_close(g_new, g_ref, ATOL, "trainer vs exported, float32")


@pytest.mark.parametrize("weights", ["committed", "perturbed"])
@pytest.mark.parametrize("steps", [0, 6])
@pytest.mark.parametrize("fewer", [False, True])
def test_gradients_are_as_close_to_float64_as_the_exported_networks(weights, steps, fewer):
    """Against the exported network in float64, both float32 ways are within 2e-5 of each gradient
    tensor's largest entry (gradients reach tens with the committed weights; the exported network
    itself is up to 7e-6 off in float32, the trainer's way up to 1.2e-5), an empty scene included
    (its fusion attends to the "nobody" token alone in either precision)."""
    torch.set_num_threads(1)
    agent = agent_with(weights)
    obs = env_batch(steps=steps)
    if fewer:
        obs = with_fewer_humans(obs)
    batch = loss_inputs(agent, obs)
    exact = agent_with(weights).double()
    loss64, logp64, v64 = reference_loss(exact, {k: v.double() for k, v in obs.items()}, *(x.double() for x in batch))
    g64 = grads(exact, loss64)
    for loss_fn in (reference_loss, train_loss):
        loss, logp, v = loss_fn(agent, obs, *batch)
        torch.testing.assert_close(logp.double(), logp64, atol=ATOL, rtol=RTOL)
        torch.testing.assert_close(v.double(), v64, atol=ATOL, rtol=RTOL)
        torch.testing.assert_close(loss.double(), loss64, atol=ATOL, rtol=RTOL)
        assert_grads_close(grads(agent, loss), g64, 2 * ATOL, loss_fn.__name__)


def test_weights_folded_once_give_what_each_forward_folds():
    agent = agent_with("perturbed")
    obs = env_batch(n=16)
    with torch.inference_mode():
        folded = agent.net.folded()
        once = agent.mean_and_value(obs, folded)
        each = agent.mean_and_value(obs)
    for x, y in zip(once, each):
        torch.testing.assert_close(x, y, atol=0, rtol=0)


def test_padding_is_a_suffix_of_the_human_columns():
    obs = env_batch(n=128, steps=4)
    mask, human = obs["mask"].numpy(), obs["human"].numpy()
    n = mask[:, -1].sum(-1).astype(int)
    for i in range(len(n)):
        assert (mask[i, -1, : n[i]] == 1).all()
        assert (mask[i, :, n[i]:] == 0).all() and (human[i, :, n[i]:] == 0).all()
    assert columns_in_use(obs["mask"]) == max(1, int(n.max())) <= N_MAX
    assert columns_in_use(torch.zeros(3, 5, N_MAX)) == 1


def test_sampling_draws_what_normal_sample_draws():
    agent = agent_with("perturbed")
    obs = env_batch(n=16)
    with torch.no_grad():
        dist, _ = agent.dist_and_value(obs)
        torch.manual_seed(7)
        want = dist.sample()
    with torch.inference_mode():
        mean, _ = agent.mean_and_value(obs)
        torch.manual_seed(7)
        got = torch.normal(mean, agent.log_std.exp().expand_as(mean))
        logp = agent.log_prob(mean, got)
    torch.testing.assert_close(got, want, atol=ATOL, rtol=RTOL)
    torch.testing.assert_close(logp, dist.log_prob(want).sum(-1), atol=ATOL, rtol=RTOL)


def test_a_short_training_run(tmp_path):
    run = tmp_path / "run"
    ppo.main(["--run-dir", str(run), "--num-envs", "4", "--num-steps", "16", "--num-minibatches", "2",
              "--update-epochs", "2", "--total-timesteps", "128", "--eval-episodes", "1"])
    rows = (run / "curve.csv").read_text().splitlines()
    assert len(rows) == 3  # header and two updates
    assert torch.load(run / "checkpoint.pt", weights_only=False)["global_step"] == 128
    assert set(json.loads((run / "eval.json").read_text())) == {"p2p", "hf"}


def with_garbage_in_padding(obs, seed=3, scale=50.0):
    """`obs` with every padded human entry (mask 0) filled with large random values."""
    obs = {k: v.clone() for k, v in obs.items()}
    g = torch.Generator().manual_seed(seed)
    pad = obs["mask"] == 0
    noise = scale * torch.randn(obs["human"].shape, generator=g)
    obs["human"] = torch.where(pad[..., None], noise, obs["human"])
    return obs


def empty_and_crowded(n=16):
    """Scenes from the env, rows 0-3 emptied (every mask entry 0, as the env writes a scene with no
    one in view), rows 4-7 cut to two humans, the rest as they are."""
    obs = with_fewer_humans(env_batch(n=n, steps=4), rows=slice(4, 8), keep=2, empty_row=None)
    obs["human"][:4] = 0
    obs["mask"][:4] = 0
    return obs


@pytest.mark.parametrize("weights", ["committed", "perturbed"])
def test_an_empty_scene_gives_a_finite_output_that_padded_rows_do_not_change(weights):
    torch.set_num_threads(1)
    agent = agent_with(weights)
    obs = empty_and_crowded()
    noisy = with_garbage_in_padding(obs)
    net = agent.net
    with torch.no_grad():
        for fn in (net.features, net.train_features, net.train_features_uncut):
            clean, dirty = (fn(o["human"], o["mask"], o["robot"], o["guidance"]) for o in (obs, noisy))
            assert torch.isfinite(clean).all() and torch.isfinite(dirty).all()
            torch.testing.assert_close(dirty, clean, atol=1e-6, rtol=1e-6)
        action, value = net(**obs)
    assert torch.isfinite(action).all() and torch.isfinite(value).all()
    # Empty scenes are told apart only by the robot and the guidance: the same robot state and
    # guidance give the same output whatever the padding held.
    one = {k: v[:1].repeat((4,) + (1,) * (v.dim() - 1)) for k, v in obs.items()}
    one = with_garbage_in_padding(one, seed=9, scale=1e3)
    with torch.no_grad():
        a, v = net(**one)
    torch.testing.assert_close(a, a[:1].expand_as(a), atol=1e-6, rtol=0)
    torch.testing.assert_close(v, v[:1].expand_as(v), atol=1e-6, rtol=0)


def test_the_empty_scene_is_the_nobody_token():
    """With no one in view the fusion sees the token alone: changing it changes the output, changing
    its score offset does not (it has no competitor); with people in view the offset matters."""
    agent = agent_with("perturbed")
    obs = empty_and_crowded()
    net = agent.net
    with torch.no_grad():
        a0, _ = net(**obs)
        net.nobody_logit.fill_(3.0)
        a1, _ = net(**obs)
        torch.testing.assert_close(a1[:4], a0[:4], atol=1e-6, rtol=0)
        assert (a1[4:] - a0[4:]).abs().max() > 1e-3
        net.nobody.add_(1.0)
        a2, _ = net(**obs)
        assert (a2[:4] - a1[:4]).abs().max() > 1e-3


def test_a_checkpoint_without_the_token_keeps_its_function_where_anyone_is_in_view():
    state = torch.load(HERE / "checkpoints" / "rlnm-stage3.pt", weights_only=False)["agent"]
    assert not any(k.startswith("net.nobody") for k in state)
    agent = ppo.build_agent(ppo.parse_args([]))
    assert sorted(load_agent_weights(agent, state)) == ["net.nobody", "net.nobody_logit"]
    obs = env_batch(n=32, steps=4)
    assert (obs["mask"][:, -1].sum(-1) > 0).all()
    with torch.no_grad():
        a, v = agent.net(**obs)
        agent.net.nobody_logit.fill_(-1e4)  # the token out of reach: the network as trained
        a_old, v_old = agent.net(**obs)
    torch.testing.assert_close(a, a_old, atol=1e-3, rtol=0)
    torch.testing.assert_close(v, v_old, atol=1e-2, rtol=1e-3)
    bad = dict(state, **{"net.extra": torch.zeros(1)})
    with pytest.raises(RuntimeError):
        load_agent_weights(ppo.build_agent(ppo.parse_args([])), bad)


def test_the_exported_graph_gives_the_empty_and_the_crowded_scene(tmp_path):
    """ONNX export (torch's exporter, a batch of several scenes) of a network with the token; ONNX
    Runtime agrees with torch on empty, cut and full scenes, padded rows filled with garbage."""
    import onnx
    import onnxruntime as ort

    import export

    agent = agent_with("perturbed")
    cfg = {**vars(ppo.parse_args([])), "training_commit": "test"}
    out = tmp_path / "rlnm.onnx"
    export.export(agent, cfg, out)
    nodes = len(onnx.load(str(out)).graph.node)
    assert nodes <= 160, nodes  # sized for batch-1 inference: the graph stays small
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    obs = with_garbage_in_padding(empty_and_crowded())
    fixture = export.sample_inputs(cfg, seeds=(0,), at_steps=(0, 2), agent=agent, extra=export.EXTRA_SCENES)
    masks = fixture["mask"][:, -1].sum(-1)
    assert (masks == 0).any() and (masks == N_MAX).any(), masks  # the parity fixture's empty and full scenes
    fixture = {k: torch.from_numpy(v) for k, v in fixture.items()}
    for rows in (slice(0, 1), slice(0, 4), slice(0, 16), "fixture"):
        if rows == "fixture":
            obs, rows = fixture, slice(None)
        feed = {k: obs[k][rows].numpy() for k in export.INPUTS}
        got = sess.run(list(export.OUTPUTS), feed)
        with torch.no_grad():
            want = agent.net(**{k: obs[k][rows] for k in export.INPUTS})
        for g, w in zip(got, want):
            assert np.isfinite(g).all()
            np.testing.assert_allclose(g, w.numpy(), atol=1e-5, rtol=1e-5)


def test_the_scenario_mix_reaches_the_trainers_envs():
    args = ppo.parse_args(["--scenario", str(HERE.parent / "scenarios" / "navistar.toml"), "--humans", "0:20",
                           "--radius", "2:9", "--user-probability", "0.5", "--humans-per-metre", "2.25"])
    assert ppo.scenario_mix(args) == {"humans": [0, 20], "radius": [2.0, 9.0], "user_probability": 0.5,
                                      "humans_per_metre": 2.25}
    assert ppo.scenario_mix(ppo.parse_args([])) is None
    env = ppo.make_env(args, 512)  # an empty scene is P2P (half), no user (half), no pedestrian (1/21)
    obs, _ = env.reset(seed=5)
    counts = obs["mask"][:, -1].sum(-1)
    assert (counts == 0).any() and (counts == N_MAX).any(), counts
    with pytest.raises(ValueError):
        ppo.make_env(ppo.parse_args(["--radius", "1:9"]), 2)
