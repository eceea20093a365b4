"""Mixers: how individual Q-values combine into the value(s) the TD loss is taken on.

Every mixer maps chosen Q-values [B, T, N] (UAV agents first, then GU agents) and the state
[B, T, S] to [B, T, G]: G joint values, each with its own TD loss on the team reward.
- `QMixer`: HC-QMIX's shared mixing network over all agents (Section 5.2), G = 1.
- `GroupQMixer`: vanilla QMIX per group (one mixer over UAVs, one over GUs), G = 2.
- `VDNMixer`: the sum of all Q-values, G = 1.
- `IndependentMixer`: no mixing (IDQN), G = N: each agent's own TD loss.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


class QMixer(nn.Module):
    """Monotone mixing network, eqs. (21)-(25), weights from hypernetworks of the state.

    Weights pass through |.| so dQ_tot/dQ_i >= 0 (eq. (24)). Two-layer hypernetworks and
    the state-value final bias follow PyMARL's defaults where the paper is silent.
    """

    def __init__(
        self, num_agents: int, state_dim: int, embed: int = 32, hypernet_embed: int = 64
    ) -> None:
        super().__init__()
        self.num_agents, self.embed = num_agents, embed
        self.hyper_w_in = nn.Sequential(
            nn.Linear(state_dim, hypernet_embed),
            nn.ReLU(),
            nn.Linear(hypernet_embed, embed * num_agents),
        )
        self.hyper_w_out = nn.Sequential(
            nn.Linear(state_dim, hypernet_embed), nn.ReLU(), nn.Linear(hypernet_embed, embed)
        )
        self.hyper_b_in = nn.Linear(state_dim, embed)
        self.hyper_b_out = nn.Sequential(
            nn.Linear(state_dim, embed), nn.ReLU(), nn.Linear(embed, 1)
        )

    def forward(self, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """q [B, T, N], state [B, T, S] -> Q_tot [B, T, 1]."""
        b, t, n = q.shape
        w_in = self.hyper_w_in(state).abs().view(b, t, n, self.embed)
        b_in = self.hyper_b_in(state)
        hidden = F.elu(torch.einsum("btn,btne->bte", q, w_in) + b_in)  # eq. (21)
        w_out = self.hyper_w_out(state).abs()
        return (hidden * w_out).sum(-1, keepdim=True) + self.hyper_b_out(state)  # eq. (22)


class GroupQMixer(nn.Module):
    """Vanilla QMIX per agent group: a mixer over the UAVs and another over the GUs."""

    def __init__(
        self, group_sizes: list[int], state_dim: int, embed: int = 32, hypernet_embed: int = 64
    ):
        super().__init__()
        self.group_sizes = [n for n in group_sizes if n > 0]
        self.mixers = nn.ModuleList(
            QMixer(n, state_dim, embed, hypernet_embed) for n in self.group_sizes
        )

    def forward(self, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        parts = torch.split(q, self.group_sizes, dim=-1)
        return torch.cat([m(p, state) for m, p in zip(self.mixers, parts, strict=True)], -1)


class VDNMixer(nn.Module):
    """Q_tot = sum_i Q_i (value decomposition networks)."""

    def forward(self, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return q.sum(-1, keepdim=True)


class IndependentMixer(nn.Module):
    """No mixing: each agent's Q-value is regressed on the team reward (IDQN)."""

    def forward(self, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return q


def count_mixing_networks(mixer: nn.Module) -> int:
    """How many QMIX mixing networks a mixer holds (HC-QMIX 1, per-group QMIX 2)."""
    return sum(isinstance(m, QMixer) for m in mixer.modules())
