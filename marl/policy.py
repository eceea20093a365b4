"""The deployed policy of the value-decomposition family: per-type local Q-networks acting
greedily on their own input (eq. (27)), alone (`Team`) or as a seed ensemble averaging several
trainings' Q-values (`EnsembleTeam`, written by `marl.ensemble`)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from marl.config import InputConfig
from marl.rollout import explore


def greedy_actions(step, kinds, obs, avail, hidden, epsilon, generator):
    """Each type's actions, greedy on its Q-values (eq. (27)) or epsilon-greedy, from
    `step(kind, x [B*N, D], hidden) -> (q [B*N, A], new hidden)`; (actions, new hidden)."""
    actions, new_hidden = {}, {}
    for kind in kinds:
        b, n, d = obs[kind].shape
        q, new_hidden[kind] = step(kind, obs[kind].reshape(b * n, d), hidden[kind])
        actions[kind] = explore(
            greedy(q.view(b, n, -1), avail[kind]), avail[kind], epsilon, generator
        )
    return actions, new_hidden


def greedy(q: torch.Tensor, avail: torch.Tensor) -> torch.Tensor:
    """The available action with the largest Q-value (eq. (27)); q and avail [..., A]."""
    return q.masked_fill(~avail, -torch.inf).argmax(-1)


def member_input(x: torch.Tensor, read: torch.Tensor | None) -> torch.Tensor:
    """The columns `read` of the last dimension of x (all of them for None): an ensemble
    member's own input within the inputs of every member (`EnsembleTeam`)."""
    return x if read is None else x[..., read]


class Team:
    """The deployed policy: per-type Q-networks acting greedily (eq. (27)) or epsilon-greedily."""

    def __init__(self, agents: nn.ModuleDict, inputs: InputConfig) -> None:
        self.agents = agents
        self.inputs = inputs
        self.kinds = tuple(agents)

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, torch.Tensor]:
        return {k: net.initial_state(batch * counts[k]) for k, net in self.agents.items()}

    @torch.no_grad()
    def act(
        self,
        obs: dict[str, torch.Tensor],
        avail: dict[str, torch.Tensor],
        hidden: dict[str, torch.Tensor],
        epsilon: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """obs [B, N, D] per type -> (actions [B, N], new hidden) per type."""
        return greedy_actions(self.q_step, self.kinds, obs, avail, hidden, epsilon, generator)

    def q_step(self, kind: str, x: torch.Tensor, hidden: torch.Tensor):
        """(Q-values, new hidden) of the `kind` network for inputs x [B, D]."""
        return self.agents[kind].step(x, hidden)


class EnsembleTeam:
    """A seed ensemble (`marl.ensemble`): agents acting greedily on the mean of the members'
    Q-values for their own input; each member keeps its own GRU state. `inputs` are every
    input any member takes; `reads[i][kind]` are the columns of them member i takes (None:
    all of them)."""

    def __init__(
        self,
        members: Sequence[nn.ModuleDict],
        inputs: InputConfig,
        reads: Sequence[dict[str, torch.Tensor | None]],
    ) -> None:
        self.members = tuple(members)
        self.inputs = inputs
        self.kinds = tuple(self.members[0])
        self.reads = tuple(reads)

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, list[torch.Tensor]]:
        return {
            k: [m[k].initial_state(batch * counts[k]) for m in self.members] for k in self.kinds
        }

    @torch.no_grad()
    def act(
        self,
        obs: dict[str, torch.Tensor],
        avail: dict[str, torch.Tensor],
        hidden: dict[str, list[torch.Tensor]],
        epsilon: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> tuple[dict[str, torch.Tensor], dict[str, list[torch.Tensor]]]:
        """obs [B, N, D] per type -> (actions [B, N], new hidden) per type."""
        return greedy_actions(self.q_step, self.kinds, obs, avail, hidden, epsilon, generator)

    def q_step(self, kind: str, x: torch.Tensor, hidden: list[torch.Tensor]):
        """(the members' mean Q-values, each member's new hidden) for inputs x [B, D]."""
        steps = [
            m[kind].step(member_input(x, r[kind]), h)
            for m, r, h in zip(self.members, self.reads, hidden, strict=True)
        ]
        return torch.stack([q for q, _ in steps]).mean(0), [h for _, h in steps]


def members_of(team: Team | EnsembleTeam) -> tuple[tuple[nn.ModuleDict, ...], tuple[dict, ...]]:
    """(networks, reads) of each member: one member reading its whole input for a `Team`."""
    if isinstance(team, EnsembleTeam):
        return team.members, team.reads
    return (team.agents,), (dict.fromkeys(team.agents),)
