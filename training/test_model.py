"""Tests of the trainer's way of computing the RLNM (need torch and the crowdsim binding;
`python -m pytest -q training/test_model.py`): `RLNM.train_features` and the closed-form Gaussian
give the exported network's outputs, log-probabilities and PPO loss (within 1e-5, absolute and
relative) and gradients (within 1e-5 of each gradient tensor's largest entry; both within 2e-5 of
the float64 values) on real env states, with the committed weights and perturbed ones, padded
columns cut and kept, an empty scene and short histories; padding is a suffix of the human columns
as the cut assumes; weights folded once per rollout give what each forward folds; the sampling
draws what `Normal.sample` draws; a short training run goes through."""

import json

import numpy as np
import pytest
import torch
from pathlib import Path

import ppo
from crowdsim_py import N_MAX
from model import Agent, columns_in_use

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
        agent.load_state_dict(torch.load(HERE / "checkpoints" / "rlnm-stage3.pt", weights_only=False)["agent"])
    elif weights == "perturbed":
        with torch.no_grad():
            for p in agent.parameters():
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
    itself is up to 7e-6 off in float32, the trainer's way up to 1.2e-5). No empty scene here:
    in float64 a score plus NEG keeps the score, so an all-masked row is not the uniform average it
    is in float32 (the precision the model is trained, exported and served in)."""
    torch.set_num_threads(1)
    agent = agent_with(weights)
    obs = env_batch(steps=steps)
    if fewer:
        obs = with_fewer_humans(obs, empty_row=None)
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
