"""Acting: distributed execution (each agent on its own observation and GRU state) and the
collection of whole episodes from the batched UplinkEnv into an EpisodeBatch.

Agents of one type are evaluated together as rows of one batch purely for speed; each row
sees only its own observation and its own hidden state, so an agent's decision never depends
on another agent's observation (tested).
"""

from __future__ import annotations

from typing import Any, Protocol

import torch
from torch import nn

from env import Scenario, UplinkEnv
from marl.buffer import EpisodeBatch
from marl.config import TrainConfig

# Evaluation layouts come from this seed range, which training's collection seeds never reach.
EVAL_SEED = 2**62


def make_env(config: TrainConfig, scenario: Scenario, num_envs: int) -> UplinkEnv:
    """The batched env a policy of `config` plays: its scheme and observation options."""
    return UplinkEnv(
        scenario,
        num_envs=num_envs,
        scheme=config.scheme,
        device=config.device,
        obs_agent_id=config.agent_ids,
        obs_time=config.obs_time,
        obs_last_action=config.obs_last_action,
        obs_advice=config.obs_advice,
        obs_relative_scale=config.obs_relative_scale,
    )


def observations(out) -> dict[str, torch.Tensor]:
    obs = {"uav": out.uav_obs}
    if out.user_obs.shape[1]:
        obs["user"] = out.user_obs
    return obs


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
    """What plays episodes: the learned `Team` or a hand-written rule (`marl.teacher`)."""

    kinds: tuple[str, ...]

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


class Team:
    """The deployed policy: per-type Q-networks acting greedily (eq. (27)) or epsilon-greedily."""

    def __init__(self, agents: nn.ModuleDict) -> None:
        self.agents = agents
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
        actions, new_hidden = {}, {}
        for kind, net in self.agents.items():
            b, n, d = obs[kind].shape
            q, new_hidden[kind] = net.step(obs[kind].reshape(b * n, d), hidden[kind])
            q = q.view(b, n, -1).masked_fill(~avail[kind], -torch.inf)
            actions[kind] = explore(q.argmax(-1), avail[kind], epsilon, generator)
        return actions, new_hidden


def run_episodes(
    env: UplinkEnv,
    team: Actor,
    seed: int,
    epsilon=lambda t: 0.0,
    generator: torch.Generator | None = None,
    uav_start=None,
    user_xy=None,
) -> EpisodeBatch:
    """Play env.num_envs whole episodes; epsilon(t) gives the exploration rate at slot t."""
    horizon, b = env.scenario.horizon, env.num_envs
    out = env.reset(seed=seed, uav_start=uav_start, user_xy=user_xy)
    counts = {"uav": env.num_uavs, "user": env.num_user_agents}
    hidden = team.initial_state(b, counts)
    obs_seq = {k: [] for k in team.kinds}
    avail_seq = {k: [] for k in team.kinds}
    act_seq = {k: [] for k in team.kinds}
    states, rewards = [], []
    for t in range(horizon):
        obs, avail = observations(out), availability(out)
        for k in team.kinds:
            obs_seq[k].append(obs[k])
            avail_seq[k].append(avail[k])
        states.append(out.state)
        actions, hidden = team.act(obs, avail, hidden, epsilon(t), generator)
        for k in team.kinds:
            act_seq[k].append(actions[k])
        out = env.step(actions["uav"], actions.get("user"))
        rewards.append(out.reward)
    obs, avail = observations(out), availability(out)
    for k in team.kinds:
        obs_seq[k].append(obs[k])
        avail_seq[k].append(avail[k])
    states.append(out.state)
    return EpisodeBatch(
        obs={k: torch.stack(v, 1) for k, v in obs_seq.items()},
        avail={k: torch.stack(v, 1) for k, v in avail_seq.items()},
        actions={k: torch.stack(v, 1) for k, v in act_seq.items()},
        state=torch.stack(states, 1),
        reward=torch.stack(rewards, 1).float(),
        filled=torch.ones(b, horizon),
    )
