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
    """Multi-head attention with an optional key mask (1 = attend, 0 = ignore) and a residual + norm."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        assert d % heads == 0
        self.h, self.dh = heads, d // heads
        self.q, self.k, self.v, self.o = (nn.Linear(d, d) for _ in range(4))
        self.norm = nn.LayerNorm(d)
        self.ff = nn.Sequential(nn.Linear(d, 2 * d), nn.GELU(), nn.Linear(2 * d, d))
        self.norm2 = nn.LayerNorm(d)

    def forward(self, query: torch.Tensor, keys: torch.Tensor, key_mask: torch.Tensor | None) -> torch.Tensor:
        # query [B, Lq, d], keys [B, Lk, d], key_mask [B, Lk]
        b, lq, d = query.shape
        lk = keys.shape[1]
        q = self.q(query).reshape(b, lq, self.h, self.dh).transpose(1, 2)
        k = self.k(keys).reshape(b, lk, self.h, self.dh).transpose(1, 2)
        v = self.v(keys).reshape(b, lk, self.h, self.dh).transpose(1, 2)
        scores = q @ k.transpose(-1, -2) / math.sqrt(self.dh)
        if key_mask is not None:
            scores = scores + (1.0 - key_mask[:, None, None, :]) * NEG
        out = (scores.softmax(-1) @ v).transpose(1, 2).reshape(b, lq, d)
        x = self.norm(query + self.o(out))
        return self.norm2(x + self.ff(x))


class RLNM(nn.Module):
    def __init__(self, h: int, n_max: int, f_h: int, f_r: int, f_g: int, d_model: int = 64, heads: int = 4):
        super().__init__()
        self.h, self.n_max = h, n_max
        self.human_embed = nn.Sequential(nn.Linear(f_h, d_model), nn.GELU(), nn.Linear(d_model, d_model))
        self.step_embed = nn.Parameter(torch.zeros(h, d_model))
        self.robot_embed = nn.Sequential(nn.Linear(f_r, d_model), nn.GELU(), nn.Linear(d_model, d_model))
        self.guidance_embed = nn.Sequential(nn.Linear(f_g, d_model), nn.GELU(), nn.Linear(d_model, d_model))
        self.temporal = Attention(d_model, heads)
        self.spatial = Attention(d_model, heads)
        self.cross_s = Attention(d_model, heads)
        self.cross_t = Attention(d_model, heads)
        self.fusion = Attention(d_model, heads)
        self.trunk = nn.Sequential(nn.Linear(4 * d_model, 128), nn.GELU(), nn.Linear(128, 128), nn.GELU())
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
        per_human = tok.permute(0, 2, 1, 3).reshape(b * n, h, d)
        t_mask = mask.permute(0, 2, 1).reshape(b * n, h)
        x_t = self.temporal(per_human[:, h - 1 : h, :], per_human, t_mask).reshape(b, n, d)
        # Spatial: humans at the latest step attend over each other.
        latest_mask = mask[:, h - 1, :]
        x_s = self.spatial(tok[:, h - 1], tok[:, h - 1], latest_mask)
        # Cross-modal fusion of the two views.
        x_s2 = self.cross_s(x_s, x_t, latest_mask)
        x_t2 = self.cross_t(x_t, x_s, latest_mask)
        humans = torch.cat([x_s2, x_t2], dim=1)
        human_mask = torch.cat([latest_mask, latest_mask], dim=1)
        r = self.robot_embed(robot)
        g = self.guidance_embed(guidance)
        queries = torch.stack([r, g], dim=1)  # [B, 2, d]
        fused = self.fusion(queries, humans, human_mask)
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
