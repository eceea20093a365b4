"""Acting: distributed execution (each agent on its own observation and GRU state) and the
collection of whole episodes from the batched UplinkEnv into an EpisodeBatch.

Agents of one type are evaluated together as rows of one batch purely for speed; each row
sees only its own observation and its own hidden state, so an agent's decision never depends
on another agent's observation (tested).
"""

from __future__ import annotations

from typing import Any, Protocol

import torch

from env import Split, UplinkEnv
from marl.buffer import EpisodeBatch
from marl.config import InputConfig
from marl.inputs import AgentInputs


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
    # Drawn where the generator is (the trainer keeps it on its device).
    chosen = torch.rand(b, n, generator=generator, device=greedy.device) < epsilon
    random = torch.multinomial(avail.reshape(b * n, -1).float(), 1, generator=generator)
    return torch.where(chosen, random.view(b, n), greedy)


class Actor(Protocol):
    """What plays episodes: a learned team (`marl.policy`) or the hand-written rule
    (`marl.execution.RuleActor`)."""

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
        filled=torch.ones(b, horizon, device=env.device),
    )
