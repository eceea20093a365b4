"""Acting: distributed execution (each agent on its own observation and GRU state) and the
collection of whole episodes from the batched UplinkEnv into an EpisodeBatch.

Agents of one type are evaluated together as rows of one batch purely for speed; each row
sees only its own observation and its own hidden state, so an agent's decision never depends
on another agent's observation (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from env import Split, UplinkEnv
from marl.buffer import EpisodeBatch
from marl.config import InputConfig
from marl.inputs import AgentInputs
from policies.local_rule import LocalRule


def availability(out) -> dict[str, torch.Tensor]:
    avail = {"uav": out.uav_avail > 0}
    if out.user_obs.shape[1]:
        avail["user"] = out.user_avail > 0
    return avail


def explore(
    greedy: torch.Tensor,
    avail: torch.Tensor,
    epsilon: float,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Epsilon-greedy: each action [B, N] becomes a uniform available one with prob. epsilon."""
    if epsilon <= 0:
        return greedy
    b, n = greedy.shape
    chosen = torch.rand(b, n, generator=generator) < epsilon
    random = torch.multinomial(avail.reshape(b * n, -1).float(), 1, generator=generator)
    return torch.where(chosen, random.view(b, n), greedy)


class Actor(Protocol):
    """What plays episodes: the learned `Team` or the hand-written `RuleActor`."""

    kinds: tuple[str, ...]
    inputs: InputConfig
    """what the actor adds to each agent's observation (`marl.inputs`)"""

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, Any]:
        """Whatever the actor carries from slot to slot (GRU states, a rule's memory)."""
        ...

    def act(
        self,
        obs: dict[str, torch.Tensor],
        avail: dict[str, torch.Tensor],
        hidden: dict[str, Any],
        epsilon: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> tuple[dict[str, torch.Tensor], dict[str, Any]]: ...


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
        self.members = (agents,)  # as an `EnsembleTeam` of one, reading all its input
        self.reads = (dict.fromkeys(agents),)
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


class RuleActor:
    """The local rule (`policies.local_rule`) played as a policy on each agent's own
    observation, a UAV's last move and its memory of its own past observations."""

    inputs = InputConfig()  # the bare observations

    def __init__(self, env: UplinkEnv) -> None:
        self.rule = LocalRule(env.scenario, env.scheme)
        self.kinds = ("uav", "user") if env.num_user_agents else ("uav",)

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, Any]:
        """Each UAV's last move (-1 = none yet) and its empty memory."""
        shape = (batch, counts["uav"])
        return {"uav": np.full(shape, -1), "memory": self.rule.initial_memory(shape)}

    def act(
        self,
        obs: dict[str, torch.Tensor],
        avail: dict[str, torch.Tensor],
        hidden: dict[str, Any],
        epsilon: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        device = obs["uav"].device
        uav, memory = self.rule.uav_actions(
            obs["uav"].cpu().numpy(), hidden["uav"], hidden["memory"]
        )
        actions = {
            "uav": explore(torch.from_numpy(uav).to(device), avail["uav"], epsilon, generator)
        }
        if "user" in self.kinds:
            user = torch.from_numpy(self.rule.user_actions(obs["user"].cpu().numpy()))
            actions["user"] = explore(user.to(device), avail["user"], epsilon, generator)
        return actions, {"uav": actions["uav"].cpu().numpy(), "memory": memory}


class SwappedTeam:
    """A learned team with the local rule playing one agent type in its place (the swap
    test: which half of a learned policy loses against the rule). The rule reads each agent's
    bare observation, recovered from the team's inputs (`AgentInputs.bare`)."""

    def __init__(self, env: UplinkEnv, team: Team, rule_for: str) -> None:
        if rule_for not in team.kinds:
            raise ValueError(
                f"--rule-for: the policy has no {rule_for!r} agents; it has {', '.join(team.kinds)}"
            )
        self.team, self.rule, self.rule_for = team, RuleActor(env), rule_for
        self.inputs, self.kinds = team.inputs, team.kinds
        self.bare = AgentInputs(env, team.inputs).bare

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, Any]:
        return {
            "team": self.team.initial_state(batch, counts),
            "rule": self.rule.initial_state(batch, counts),
        }

    def act(self, obs, avail, hidden, epsilon=0.0, generator=None):
        learned, team_hidden = self.team.act(obs, avail, hidden["team"], epsilon, generator)
        bare = {k: self.bare(x, k) for k, x in obs.items()}
        ruled, rule_hidden = self.rule.act(bare, avail, hidden["rule"], epsilon, generator)
        actions = {k: ruled[k] if k == self.rule_for else learned[k] for k in self.kinds}
        # The rule's UAVs remember the move that was played.
        rule_hidden["uav"] = actions["uav"].cpu().numpy()
        return actions, {"team": team_hidden, "rule": rule_hidden}


def run_episodes(
    env: UplinkEnv,
    team: Actor,
    seed: int | list[int] | None,
    split: Split | str = Split.EVAL,
    epsilon=lambda t: 0.0,
    generator: torch.Generator | None = None,
    uav_start=None,
    user_xy=None,
) -> EpisodeBatch:
    """Play env.num_envs whole episodes on the layouts of `seed` (`UplinkEnv.reset`);
    epsilon(t) gives the exploration rate at slot t."""
    horizon, b = env.scenario.horizon, env.num_envs
    out = env.reset(seed=seed, split=split, uav_start=uav_start, user_xy=user_xy)
    inputs = AgentInputs(env, team.inputs)
    counts = {"uav": env.num_uavs, "user": env.num_user_agents}
    hidden = team.initial_state(b, counts)
    obs_seq = {k: [] for k in team.kinds}
    avail_seq = {k: [] for k in team.kinds}
    act_seq = {k: [] for k in team.kinds}
    states, rewards = [], []
    for t in range(horizon + 1):
        obs, state = inputs.observe(out)
        avail = availability(out)
        for k in team.kinds:
            obs_seq[k].append(obs[k])
            avail_seq[k].append(avail[k])
        states.append(state)
        if t == horizon:
            break
        actions, hidden = team.act(obs, avail, hidden, epsilon(t), generator)
        for k in team.kinds:
            act_seq[k].append(actions[k])
        inputs.played(actions["uav"])
        out = env.step(actions["uav"], actions.get("user"))
        rewards.append(out.reward)
    return EpisodeBatch(
        obs={k: torch.stack(v, 1) for k, v in obs_seq.items()},
        avail={k: torch.stack(v, 1) for k, v in avail_seq.items()},
        actions={k: torch.stack(v, 1) for k, v in act_seq.items()},
        state=torch.stack(states, 1),
        reward=torch.stack(rewards, 1).float(),
        filled=torch.ones(b, horizon),
    )
