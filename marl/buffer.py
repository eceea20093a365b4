"""A masked episode replay buffer holding each agent type's tensors [B, T, N_type, ...].

Episodes are stored whole (Section 5.3.1): observations and state for T+1 steps (the last is
the state after slot T), actions and rewards for T slots, and `filled` [B, T] marking the
slots that hold data, so that padded slots never enter the loss.
"""

from __future__ import annotations

import dataclasses

import torch


@dataclasses.dataclass
class EpisodeBatch:
    """A batch of whole episodes; keys of `obs`, `avail` and `actions` are agent types."""

    obs: dict[str, torch.Tensor]  # [B, T+1, N, obs_dim]
    avail: dict[str, torch.Tensor]  # [B, T+1, N, A] bool
    actions: dict[str, torch.Tensor]  # [B, T, N] long
    state: torch.Tensor  # [B, T+1, S]
    reward: torch.Tensor  # [B, T]
    filled: torch.Tensor  # [B, T] float (1 = real slot)

    def to(self, device: torch.device | str) -> EpisodeBatch:
        move = {
            k: {t: v.to(device) for t, v in getattr(self, k).items()}
            for k in ("obs", "avail", "actions")
        }
        return EpisodeBatch(
            **move,
            state=self.state.to(device),
            reward=self.reward.to(device),
            filled=self.filled.to(device),
        )


class EpisodeBuffer:
    """Ring buffer of the most recent `capacity` episodes."""

    def __init__(
        self,
        capacity: int,
        horizon: int,
        agent_shapes: dict[str, tuple[int, int, int]],  # type -> (N, obs_dim, num_actions)
        state_dim: int,
    ) -> None:
        self.capacity, self.horizon = capacity, horizon
        self.types = list(agent_shapes)
        t1 = horizon + 1
        self.obs = {k: torch.zeros(capacity, t1, n, d) for k, (n, d, _) in agent_shapes.items()}
        self.avail = {
            k: torch.zeros(capacity, t1, n, a, dtype=torch.bool)
            for k, (n, _, a) in agent_shapes.items()
        }
        self.actions = {
            k: torch.zeros(capacity, horizon, n, dtype=torch.long)
            for k, (n, _, _) in agent_shapes.items()
        }
        self.state = torch.zeros(capacity, t1, state_dim)
        self.reward = torch.zeros(capacity, horizon)
        self.filled = torch.zeros(capacity, horizon)
        self.size = 0
        self._next = 0

    def add(self, batch: EpisodeBatch) -> None:
        """Store a batch of episodes, overwriting the oldest when full."""
        b = batch.reward.shape[0]
        idx = (self._next + torch.arange(b)) % self.capacity
        for k in self.types:
            self.obs[k][idx] = batch.obs[k].cpu()
            self.avail[k][idx] = batch.avail[k].cpu()
            self.actions[k][idx] = batch.actions[k].cpu()
        self.state[idx] = batch.state.cpu()
        self.reward[idx] = batch.reward.cpu()
        self.filled[idx] = batch.filled.cpu()
        self._next = int((self._next + b) % self.capacity)
        self.size = min(self.size + b, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> EpisodeBatch:
        """Uniformly sampled episodes (without replacement within the batch)."""
        if self.size < batch_size:
            raise ValueError(f"buffer holds {self.size} episodes, fewer than batch {batch_size}")
        idx = torch.randperm(self.size, generator=generator)[:batch_size]
        return EpisodeBatch(
            obs={k: v[idx] for k, v in self.obs.items()},
            avail={k: v[idx] for k, v in self.avail.items()},
            actions={k: v[idx] for k, v in self.actions.items()},
            state=self.state[idx],
            reward=self.reward[idx],
            filled=self.filled[idx],
        )
