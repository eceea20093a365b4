"""A masked episode replay buffer holding each agent type's tensors [B, T, N_type, ...].

Episodes are stored whole (Section 5.3.1): observations and state for T+1 steps (the last is
the state after slot T), actions and rewards for T slots, and `filled` [B, T] marking the
slots that hold data, so that padded slots never enter the loss. Updates take either whole
episodes (`sample`) or windows of them (`sample_windows`: truncated backpropagation through
time, each window led by burn-in slots that only rebuild the GRU state, as in R2D2).
"""

from __future__ import annotations

import dataclasses
import functools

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
    loss_mask: torch.Tensor | None = None
    """[B, T] float: the slots the TD loss is taken on (None = every filled slot); a window's
    burn-in slots are filled but not in the loss"""
    truncated: torch.Tensor | None = None
    """[B] bool: the batch's last slot is not its episode's last (its target bootstraps from
    the step after it; None = whole episodes)"""

    @property
    def trained(self) -> torch.Tensor:
        return self.filled if self.loss_mask is None else self.loss_mask

    def to(self, device: torch.device | str) -> EpisodeBatch:
        move = {
            k: {t: v.to(device) for t, v in getattr(self, k).items()}
            for k in ("obs", "avail", "actions")
        }
        optional = {
            k: None if getattr(self, k) is None else getattr(self, k).to(device)
            for k in ("loss_mask", "truncated")
        }
        return EpisodeBatch(
            **move,
            state=self.state.to(device),
            reward=self.reward.to(device),
            filled=self.filled.to(device),
            **optional,
        )


def check_window(slots: int, burn_in: int, horizon: int) -> None:
    """A window of `slots` after `burn_in` slots must fit in an episode."""
    if slots + burn_in > horizon:
        raise ValueError(
            f"--chunk-slots + --burn-in-slots: {slots} + {burn_in} exceeds the horizon {horizon}"
        )


class EpisodeBuffer:
    """Ring buffer of the most recent `capacity` episodes, on `device` (where the learner is,
    so that a sampled batch needs no copy)."""

    def __init__(
        self,
        capacity: int,
        horizon: int,
        agent_shapes: dict[str, tuple[int, int, int]],  # type -> (N, obs_dim, num_actions)
        state_dim: int,
        device: torch.device | str = "cpu",
    ) -> None:
        self.capacity, self.horizon, self.device = capacity, horizon, torch.device(device)
        self.types = list(agent_shapes)
        t1 = horizon + 1
        zeros = functools.partial(torch.zeros, device=self.device)
        self.obs = {k: zeros(capacity, t1, n, d) for k, (n, d, _) in agent_shapes.items()}
        self.avail = {
            k: zeros(capacity, t1, n, a, dtype=torch.bool) for k, (n, _, a) in agent_shapes.items()
        }
        self.actions = {
            k: zeros(capacity, horizon, n, dtype=torch.long)
            for k, (n, _, _) in agent_shapes.items()
        }
        self.state = zeros(capacity, t1, state_dim)
        self.reward = zeros(capacity, horizon)
        self.filled = zeros(capacity, horizon)
        self.size = 0
        self._next = 0

    def add(self, batch: EpisodeBatch) -> None:
        """Store a batch of episodes, overwriting the oldest when full."""
        b = batch.reward.shape[0]
        idx = (self._next + torch.arange(b, device=self.device)) % self.capacity
        for k in self.types:
            self.obs[k][idx] = batch.obs[k].to(self.device)
            self.avail[k][idx] = batch.avail[k].to(self.device)
            self.actions[k][idx] = batch.actions[k].to(self.device)
        self.state[idx] = batch.state.to(self.device)
        self.reward[idx] = batch.reward.to(self.device)
        self.filled[idx] = batch.filled.to(self.device)
        self._next = int((self._next + b) % self.capacity)
        self.size = min(self.size + b, self.capacity)

    def _drawn_on(self, generator: torch.Generator | None) -> torch.device:
        """Where random draws are made: the generator's device (the buffer's without one)."""
        return generator.device if generator is not None else self.device

    def _draw_episodes(self, batch_size: int, generator: torch.Generator | None) -> torch.Tensor:
        """`batch_size` distinct stored episodes."""
        drawn = torch.randperm(self.size, generator=generator, device=self._drawn_on(generator))
        return drawn[:batch_size].to(self.device)

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> EpisodeBatch:
        """Uniformly sampled episodes (without replacement within the batch)."""
        if self.size < batch_size:
            raise ValueError(f"buffer holds {self.size} episodes, fewer than batch {batch_size}")
        idx = self._draw_episodes(batch_size, generator)
        return EpisodeBatch(
            obs={k: v[idx] for k, v in self.obs.items()},
            avail={k: v[idx] for k, v in self.avail.items()},
            actions={k: v[idx] for k, v in self.actions.items()},
            state=self.state[idx],
            reward=self.reward[idx],
            filled=self.filled[idx],
        )

    def sample_windows(
        self,
        batch_size: int,
        slots: int,
        burn_in: int,
        generator: torch.Generator | None = None,
    ) -> EpisodeBatch:
        """Windows of `slots` trained slots from uniformly sampled episodes, each after up to
        `burn_in` slots of the same episode that rebuild the GRU state from zero and stay out
        of the loss. The trained part starts uniformly in [0, T - slots]; one that starts
        earlier than `burn_in` has the episode's own start before it (the true initial state)."""
        horizon = self.horizon
        check_window(slots, burn_in, horizon)
        if self.size < batch_size:
            raise ValueError(f"buffer holds {self.size} episodes, fewer than batch {batch_size}")
        width = slots + burn_in
        idx = self._draw_episodes(batch_size, generator)
        start = torch.randint(
            0,
            horizon - slots + 1,
            (batch_size,),
            generator=generator,
            device=self._drawn_on(generator),
        ).to(self.device)
        first = (start - burn_in).clamp(min=0)  # the window's first slot
        steps = first[:, None] + torch.arange(width + 1, device=self.device)  # [B, W+1]: + next
        rows = idx[:, None]
        trained = (steps[:, :-1] >= start[:, None]) & (steps[:, :-1] < (start + slots)[:, None])
        return EpisodeBatch(
            obs={k: v[rows, steps] for k, v in self.obs.items()},
            avail={k: v[rows, steps] for k, v in self.avail.items()},
            actions={k: v[rows, steps[:, :-1]] for k, v in self.actions.items()},
            state=self.state[rows, steps],
            reward=self.reward[rows, steps[:, :-1]],
            filled=self.filled[rows, steps[:, :-1]],
            loss_mask=self.filled[rows, steps[:, :-1]] * trained,
            truncated=first + width < horizon,
        )
