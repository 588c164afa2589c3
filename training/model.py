"""The RLNM network (after NaviSTAR): a hybrid spatio-temporal transformer over the policy input of
`crowdsim::features`, conditioned on the guidance, with a Gaussian policy head and a value head.

    human [B, H, N, F_H] --embed + step embedding--> tokens [B, H, N, d]
      temporal attention, per human: the latest step attends over that human's H steps  -> X_T [B, N, d]
      spatial attention, across humans at the latest step (masked)                      -> X_S [B, N, d]
      cross-modal attention (CMAtten): X_S attends to X_T and X_T to X_S                 -> X_S', X_T'
    robot [B, F_R] -> robot token; guidance [B, F_G] -> guidance embedding (token)
      fusion: the robot and guidance tokens cross-attend over [X_S'; X_T'] (masked)
      head: MLP over [fused robot, fused guidance, robot, guidance] -> action mean (tanh), value

Attention masks use a large finite negative instead of -inf so a row with no human at all (an empty
scene, a padded column) gives a finite average of zero vectors, never NaN, and exports to ONNX as is.
Kept separate from ppo.py so export.py and the parity fixtures build exactly the same module.
"""

from __future__ import annotations

import math

import torch
from torch import nn

NEG = -1e9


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
        humans = torch.cat([x_s2, x_t2], dim=1)
        h_bias = torch.cat([s_bias, s_bias], dim=-1)
        r = self.robot_embed(robot)
        g = self.guidance_embed(guidance)
        queries = torch.stack([r, g], dim=1)  # [B, 2, d]
        fused = self.fusion(queries, humans, h_bias)
        return self.trunk(torch.cat([fused[:, 0], fused[:, 1], r, g], dim=-1))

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
