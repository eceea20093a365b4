"""Local Q-networks (Section 5.1): FC -> GRU -> FC, one network per agent type.

Agents of one type share the parameters; they differ through their own observations and
their own GRU states. Training runs the fused `nn.GRU` over whole episodes (1.7x faster
than a GRUCell loop in a prototype); acting runs it one step at a time.
"""

from __future__ import annotations

import torch
from torch import nn


class AgentQNetwork(nn.Module):
    """Q^{xi}(o, .): obs [..., obs_dim] -> Q-values [..., num_actions], eq. (20)."""

    def __init__(self, obs_dim: int, num_actions: int, hidden: int = 128) -> None:
        super().__init__()
        self.obs_dim, self.num_actions, self.hidden = obs_dim, num_actions, hidden
        self.fc_in = nn.Linear(obs_dim, hidden)
        self.gru = nn.GRU(hidden, hidden, batch_first=True)
        self.fc_out = nn.Linear(hidden, num_actions)

    def initial_state(self, batch: int, device: torch.device | str = "cpu") -> torch.Tensor:
        """All-zero hidden state [1, batch, hidden] (Algorithm 1, line 5)."""
        return torch.zeros(1, batch, self.hidden, device=device)

    def forward(self, obs: torch.Tensor, h: torch.Tensor | None = None):
        """obs [N, L, obs_dim] (N sequences of length L) -> (Q [N, L, A], h [1, N, hidden])."""
        x = torch.relu(self.fc_in(obs))
        x, h = self.gru(x, h)
        return self.fc_out(x), h

    def step(self, obs: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One decision: obs [N, obs_dim], h [1, N, hidden] -> (Q [N, A], new h)."""
        q, h = self.forward(obs.unsqueeze(1), h)
        return q.squeeze(1), h
