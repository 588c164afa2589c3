"""The RLNM network (after NaviSTAR): a hybrid spatio-temporal transformer over the policy input of
`crowdsim::features`, conditioned on the guidance, with a Gaussian policy head and a value head.

    human [B, H, N, F_H] --embed + step embedding--> tokens [B, H, N, d]
      temporal attention, per human: the latest step attends over that human's H steps  -> X_T [B, N, d]
      spatial attention, across humans at the latest step (masked)                      -> X_S [B, N, d]
      cross-modal attention (CMAtten): X_S attends to X_T and X_T to X_S                 -> X_S', X_T'
    robot [B, F_R] -> robot token; guidance [B, F_G] -> guidance embedding (token)
      fusion: the robot and guidance tokens cross-attend over [X_S'; X_T'; nobody] (masked)
      head: MLP over [fused robot, fused guidance, robot, guidance] -> action mean (tanh), value

The empty scene is defined in the network: the fusion's keys end with a learned "nobody" token
(`nobody`, with its own learned score offset `nobody_logit`) that is never masked. With no human in
view (every mask entry 0) the robot and guidance tokens attend to it alone, so the human stream
contributes that token, not a softmax over padding; with humans in view it is one more key, which
starts out nearly ignored (`NOBODY_LOGIT_INIT`) so that weights trained without it keep their
function (`load_agent_weights` fills it in for such checkpoints). Attention masks use a large finite
negative instead of -inf: a masked key's weight is exactly 0 in float32 (so padded rows change
nothing), a row whose keys are all masked (a padded column's own temporal or spatial row, which
nothing downstream attends to) stays finite, and the graph exports to ONNX as is.
Kept separate from ppo.py so export.py and the parity fixtures build exactly the same module.

`RLNM.forward` / `RLNM.features` are the network as exported. `RLNM.train_features` is the same
function computed in fewer operations for the trainer (one head only; `test_model.py` checks that
outputs and gradients agree): the human columns are cut to the largest number any scene in the batch
holds (the columns are the latest step's humans, nearest first, so padding is a suffix and every
padded column is identical), and the attention projections are folded into each other: scores are
linear in the keys and outputs linear in the values (whose softmax weights sum to 1), so keys and
values are never projected per key (the query goes through Wk instead, the weighted keys through
Wo Wv), and the temporal history is never embedded past the first layer (its second layer is folded
in the same way). The softmaxes over the few keys run along a middle axis (torch's CPU softmax is
several times slower along a last axis shorter than a vector register).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

NEG = -1e9
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
# Score offset the "nobody" key starts with: against the scores of real humans (a few units) its
# weight starts near e^-10, so a checkpoint trained without it behaves as before wherever someone is
# in view; with no one in view it takes all the weight whatever the offset.
NOBODY_LOGIT_INIT = -10.0
NOBODY_KEYS = ("net.nobody", "net.nobody_logit")


class Attention(nn.Module):
    """Attention with an additive key mask, a residual and a layer norm, and optionally a feed-forward
    sublayer. Built for a small ONNX graph, since the batch-1 cost through ONNX Runtime is mostly per
    node: one head needs no reshapes, the masks come in as additive biases computed once per forward,
    and ReLU is one node where GELU is five.

    query [B, Lq, d], keys [B, Lk, d], bias [B, 1, Lk] (0 = attend, NEG = ignore)."""

    def __init__(self, d: int, heads: int, feed_forward: bool = True):
        super().__init__()
        assert d % heads == 0
        self.h, self.dh = heads, d // heads
        self.q, self.k, self.v, self.o = (nn.Linear(d, d) for _ in range(4))
        self.norm = nn.LayerNorm(d)
        self.ff = nn.Sequential(nn.Linear(d, 2 * d), nn.ReLU(), nn.Linear(2 * d, d)) if feed_forward else None
        self.norm2 = nn.LayerNorm(d) if feed_forward else None

    def forward(self, query: torch.Tensor, keys: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        d = query.shape[-1]
        q = self.q(query) * (1.0 / math.sqrt(self.dh))
        k, v = self.k(keys), self.v(keys)
        if self.h == 1:
            out = ((q @ k.transpose(-1, -2)) + bias).softmax(-1) @ v
        else:
            b, lq, lk = query.shape[0], query.shape[1], keys.shape[1]
            q = q.reshape(b, lq, self.h, self.dh).transpose(1, 2)
            k = k.reshape(b, lk, self.h, self.dh).transpose(1, 2)
            v = v.reshape(b, lk, self.h, self.dh).transpose(1, 2)
            out = ((q @ k.transpose(-1, -2)) + bias[:, None]).softmax(-1) @ v
            out = out.transpose(1, 2).reshape(b, lq, d)
        x = self.norm(query + self.o(out))
        if self.ff is None:
            return x
        return self.norm2(x + self.ff(x))


def mask_bias(mask: torch.Tensor) -> torch.Tensor:
    """[B, L] with 1 = attend into the additive bias [B, 1, L]."""
    return ((1.0 - mask) * NEG)[:, None, :]


def columns_in_use(mask: torch.Tensor) -> int:
    """Human columns any scene in the batch holds at the latest step (at least one). Columns are the
    latest step's humans nearest first, so the rest are padding at every step: all zero, all masked,
    and attention to them adds nothing (their weight is exactly 0; an empty scene's fusion attends
    to the "nobody" token alone)."""
    return max(1, int(mask[:, -1].sum(-1).max()))


class _InputLinear(torch.autograd.Function):
    """`F.linear` of an input that needs no gradient (the policy input), whose weight gradient is
    taken as (x^T g)^T: MKL is about four times faster at that than at g^T x for a long, narrow x
    (tens of thousands of rows, F_H = 9 columns)."""

    @staticmethod
    def forward(ctx, x, weight, bias):
        ctx.save_for_backward(x)
        return F.linear(x, weight, bias)

    @staticmethod
    def backward(ctx, grad):
        (x,) = ctx.saved_tensors
        g = grad.reshape(-1, grad.shape[-1])
        return None, (x.reshape(-1, x.shape[-1]).T @ g).T, g.sum(0)


def _input_linear(x: torch.Tensor, layer: nn.Linear) -> torch.Tensor:
    if x.requires_grad or not (layer.weight.requires_grad and torch.is_grad_enabled()):
        return layer(x)
    return _InputLinear.apply(x, layer.weight, layer.bias)


def _fold(att: "Attention", scale: float):
    """The folded weights of one `Attention` (one head): q . k_j = (q Wk) . xk_j + q . bk, both from the
    query input in one linear map (weight, bias); the softmax weights sum to 1, so o(sum_j a_j v_j) =
    (sum_j a_j xk_j) (Wo Wv)^T + Wo bv + bo (weight, bias)."""
    fold = torch.cat([att.k.weight, att.k.bias[:, None]], dim=1)  # [d, d + 1]
    return (fold.T @ att.q.weight * scale, fold.T @ att.q.bias * scale,
            att.o.weight @ att.v.weight, att.o.weight @ att.v.bias + att.o.bias)


def _attend(att: "Attention", folded, xq: torch.Tensor, xk: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """`att` for queries xq [B, Lq, d] over keys xk [B, Lk, d], bias [B, Lk, 1], through its folded
    weights (`_fold`), the softmax over the keys on the middle axis."""
    wg, bg, wov, bov = folded
    g, qb = F.linear(xq, wg, bg).split([xq.shape[-1], 1], dim=-1)
    a = (xk @ g.transpose(1, 2) + qb.transpose(1, 2) + bias).softmax(1)  # [B, Lk, Lq]
    return _finish(att, xq, F.linear(a.transpose(1, 2) @ xk, wov, bov))


def _finish(att: "Attention", query: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """`Attention.forward` after the output projection: residual, norms, feed-forward."""
    x = att.norm(query + out)
    if att.ff is None:
        return x
    return att.norm2(x + att.ff(x))


class RLNM(nn.Module):
    def __init__(self, h: int, n_max: int, f_h: int, f_r: int, f_g: int, d_model: int = 32, heads: int = 1):
        super().__init__()
        self.h, self.n_max = h, n_max
        self.human_embed = nn.Sequential(nn.Linear(f_h, d_model), nn.ReLU(), nn.Linear(d_model, d_model))
        self.step_embed = nn.Parameter(torch.zeros(h, d_model))
        self.robot_embed = nn.Sequential(nn.Linear(f_r, d_model), nn.ReLU(), nn.Linear(d_model, d_model))
        self.guidance_embed = nn.Sequential(nn.Linear(f_g, d_model), nn.ReLU(), nn.Linear(d_model, d_model))
        self.temporal = Attention(d_model, heads)
        self.spatial = Attention(d_model, heads)
        self.cross_s = Attention(d_model, heads, feed_forward=False)
        self.cross_t = Attention(d_model, heads, feed_forward=False)
        self.fusion = Attention(d_model, heads)
        self.trunk = nn.Sequential(nn.Linear(4 * d_model, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU())
        self.mean = nn.Linear(128, 2)
        self.value = nn.Linear(128, 1)
        nn.init.orthogonal_(self.mean.weight, 0.01)
        nn.init.zeros_(self.mean.bias)
        nn.init.orthogonal_(self.value.weight, 1.0)
        nn.init.zeros_(self.value.bias)
        # The fusion's always-present key: what the human stream says when no one is in view (made
        # last, so that the other parameters draw their initial values as before it existed).
        self.nobody = nn.Parameter(torch.zeros(1, 1, d_model))
        self.nobody_logit = nn.Parameter(torch.full((1, 1, 1), NOBODY_LOGIT_INIT))

    def features(self, human, mask, robot, guidance):
        b, h, n, _ = human.shape
        tok = self.human_embed(human) + self.step_embed[None, :, None, :]  # [B, H, N, d]
        d = tok.shape[-1]
        # Temporal: each human's latest step attends over its own history.
        per_human = tok.transpose(1, 2).reshape(b * n, h, d)
        t_bias = mask_bias(mask.transpose(1, 2).reshape(b * n, h))
        x_t = self.temporal(per_human[:, h - 1 : h, :], per_human, t_bias).reshape(b, n, d)
        # Spatial: humans at the latest step attend over each other.
        latest = tok[:, h - 1]
        s_bias = mask_bias(mask[:, h - 1, :])
        x_s = self.spatial(latest, latest, s_bias)
        # Cross-modal fusion of the two views.
        x_s2 = self.cross_s(x_s, x_t, s_bias)
        x_t2 = self.cross_t(x_t, x_s, s_bias)
        humans = torch.cat([x_s2, x_t2, self.nobody.expand(b, 1, d)], dim=1)
        h_bias = torch.cat([s_bias, s_bias, self.nobody_logit.expand(b, 1, 1)], dim=-1)
        r = self.robot_embed(robot)
        g = self.guidance_embed(guidance)
        queries = torch.stack([r, g], dim=1)  # [B, 2, d]
        fused = self.fusion(queries, humans, h_bias)
        return self.trunk(torch.cat([fused[:, 0], fused[:, 1], r, g], dim=-1))

    def train_features(self, human, mask, robot, guidance, folded: dict | None = None):
        """`features` computed the trainer's way (see the module docstring); same values and
        gradients. `folded`: `self.folded()` if already computed for the current parameters."""
        if self.temporal.h != 1:
            return self.features(human, mask, robot, guidance)
        n = columns_in_use(mask)
        if n < human.shape[2]:
            human, mask = human[:, :, :n], mask[:, :, :n]
        return self.train_features_uncut(human, mask, robot, guidance, folded)

    def folded(self) -> dict:
        """The weight products `train_features` uses, functions of the parameters only: computed
        inside each training forward (so gradients flow through them), or once per rollout while
        the parameters stand still."""
        d = self.step_embed.shape[1]
        scale = 1.0 / math.sqrt(d)
        e2, step, tm = self.human_embed[2], self.step_embed, self.temporal
        # Temporal: q . k_t = q Wk (r_t W2^T + b2 + step_t) + q . bk = (q Wk W2) . r_t + q c_t with
        # c_t = Wk (b2 + step_t) + bk, both products of q computed from the latest tokens in one
        # linear map. The softmax weights sum to 1, so o(v(sum_t a_t tok_t)) = (sum_t a_t r_t)
        # (Wo Wv W2)^T + sum_t a_t step_t (Wo Wv)^T + Wo Wv b2 + Wo bv + bo.
        per_step = tm.k.weight @ (e2.bias + step).T + tm.k.bias[:, None]  # [d, H]
        fold = torch.cat([tm.k.weight @ e2.weight, per_step], dim=1)  # [d, d + H]
        ov = tm.o.weight @ tm.v.weight
        return {
            "temporal": (fold.T @ tm.q.weight * scale, fold.T @ tm.q.bias * scale, ov @ e2.weight,
                         ov @ e2.bias + tm.o.weight @ tm.v.bias + tm.o.bias, step @ ov.T),
            **{name: _fold(getattr(self, name), scale) for name in ("spatial", "cross_s", "cross_t", "fusion")},
        }

    def train_features_uncut(self, human, mask, robot, guidance, folded: dict | None = None):
        """`train_features` without cutting padded columns (for inputs already cut); `folded` is
        `self.folded()`, computed here when not given."""
        f = self.folded() if folded is None else folded
        h, d = human.shape[1], self.step_embed.shape[1]
        r = F.relu(_input_linear(human, self.human_embed[0]))  # [B, H, N, d], before the second embed layer
        # The latest step's tokens from the input again: cheaper than slicing r, whose gradient would
        # be a zero-filled full-size tensor.
        latest = self.human_embed(human[:, h - 1]) + self.step_embed[h - 1]  # [B, N, d]
        wq, bq, wr, br, ws = f["temporal"]
        w, c = F.linear(latest, wq, bq).split([d, h], dim=-1)
        a = ((r * w[:, None]).sum(-1) + c.transpose(1, 2) + (1.0 - mask) * NEG).softmax(1)  # [B, H, N]
        out = F.linear((r * a[..., None]).sum(1), wr, br) + a.transpose(1, 2) @ ws
        x_t = _finish(self.temporal, latest, out)
        # Spatial, cross-modal and fusion attention, keys on the middle axis: bias [B, N, 1].
        bias = ((1.0 - mask[:, h - 1]) * NEG)[:, :, None]
        x_s = _attend(self.spatial, f["spatial"], latest, latest, bias)
        x_s2 = _attend(self.cross_s, f["cross_s"], x_s, x_t, bias)
        x_t2 = _attend(self.cross_t, f["cross_t"], x_t, x_s, bias)
        rt = self.robot_embed(robot)
        g = self.guidance_embed(guidance)
        queries = torch.stack([rt, g], dim=1)  # [B, 2, d]
        b = human.shape[0]
        humans = torch.cat([x_s2, x_t2, self.nobody.expand(b, 1, d)], dim=1)
        h_bias = torch.cat([bias, bias, self.nobody_logit.expand(b, 1, 1)], dim=1)
        fused = _attend(self.fusion, f["fusion"], queries, humans, h_bias)
        return self.trunk(torch.cat([fused[:, 0], fused[:, 1], rt, g], dim=-1))

    def forward(self, human, mask, robot, guidance):
        """Deterministic action (tanh of the mean, in [-1, 1]) and value: what is exported."""
        z = self.features(human, mask, robot, guidance)
        return torch.tanh(self.mean(z)), self.value(z).squeeze(-1)


class Agent(nn.Module):
    """RLNM plus the state-independent log-std of the Gaussian policy used in training."""

    def __init__(self, net: RLNM, init_log_std: float = -0.5):
        super().__init__()
        self.net = net
        self.log_std = nn.Parameter(torch.full((2,), init_log_std))

    def dist_and_value(self, obs):
        z = self.net.features(obs["human"], obs["mask"], obs["robot"], obs["guidance"])
        mean = torch.tanh(self.net.mean(z))
        std = self.log_std.exp().expand_as(mean)
        return torch.distributions.Normal(mean, std), self.net.value(z).squeeze(-1)

    def mean_and_value(self, obs, folded: dict | None = None):
        """Policy mean and value through `RLNM.train_features` (what `dist_and_value` gives, faster);
        `folded` as there."""
        z = self.net.train_features(obs["human"], obs["mask"], obs["robot"], obs["guidance"], folded)
        return torch.tanh(self.net.mean(z)), self.net.value(z).squeeze(-1)

    def log_prob(self, mean: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Log density of `action` under the policy at `mean`, summed over the action axes (as
        `Normal(mean, exp(log_std)).log_prob(action).sum(-1)`)."""
        scale = self.log_std.exp()  # Normal's own formula, term for term
        return (-((action - mean) ** 2) / (2 * scale**2) - scale.log() - HALF_LOG_2PI).sum(-1)

    def entropy(self) -> torch.Tensor:
        """Entropy of the policy (state independent), summed over the action axes."""
        return (0.5 + HALF_LOG_2PI + self.log_std.exp().log()).sum()


def load_agent_weights(agent: Agent, state: dict) -> list[str]:
    """Loads an `Agent` state dict; one written before the "nobody" token existed loads with the
    token at its initial value (zeros, score offset `NOBODY_LOGIT_INIT`), which leaves the function
    where anyone is in view as it was (to about e^-10) and defines it where no one is. Returns the
    keys filled in that way; any other mismatch is an error."""
    missing, unexpected = agent.load_state_dict(state, strict=False)
    if unexpected or set(missing) - set(NOBODY_KEYS):
        raise RuntimeError(f"checkpoint does not fit the network: missing {missing}, unexpected {unexpected}")
    return list(missing)
