"""A PettingZoo `ParallelEnv` over one episode of `UplinkEnv` (batch of 1).

    from env.pettingzoo_env import parallel_env
    env = parallel_env("scenarios/paper.yaml", scheme="tapc")   # layouts="train" by default

Agents are `uav_0..uav_{U-1}` and, when the scheme gives GUs decisions, `user_0..user_{M-1}`.
Every agent is truncated at slot T; nobody terminates early. Rewards are the team reward.
`reset(seed=K)` plays layout K of the adapter's stream of `env.layouts`: `train` unless asked,
so that an outside trainer seeding its episodes 0, 1, 2, ... never trains on the evaluation
layouts (`eval`, what the solver and every evaluation play) it will be scored on.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from env.layouts import Split
from env.scenario import Scenario, load_scenario
from env.schemes import Scheme
from env.uplink_env import EnvStep, UplinkEnv


class UplinkParallelEnv(ParallelEnv):
    """The paper's Dec-POMDP (Section 4) through PettingZoo's parallel API."""

    metadata = {"name": "uav_uplink_v0", "render_modes": []}

    def __init__(
        self,
        scenario: Scenario,
        scheme: Scheme | str = Scheme.TAPC,
        layouts: Split | str = Split.TRAIN,
    ) -> None:
        try:
            self.layouts = Split(layouts)
        except ValueError:
            allowed = ", ".join(s.value for s in Split)
            raise ValueError(f"layouts: unknown value {layouts!r}; allowed: {allowed}") from None
        self._env = UplinkEnv(scenario, num_envs=1, scheme=scheme, dtype=torch.float64)
        self.scenario = scenario
        uavs = [f"uav_{i}" for i in range(scenario.num_uavs)]
        users = [f"user_{i}" for i in range(self._env.num_user_agents)]
        self.possible_agents = uavs + users
        self.agents: list[str] = []
        self._last: EnvStep | None = None

    @functools.cache  # noqa: B019 - spaces must be the same object each call
    def observation_space(self, agent: str) -> spaces.Box:
        dim = self._env.uav_obs_dim if agent.startswith("uav") else self._env.user_obs_dim
        return spaces.Box(-1.0, 1.0, shape=(dim,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        layout = self._env.layout
        n = layout.num_uav_actions if agent.startswith("uav") else layout.num_user_actions
        return spaces.Discrete(n)

    @functools.cached_property
    def state_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self._env.state_dim,), dtype=np.float32)

    def _observations(self, out: EnvStep) -> dict[str, np.ndarray]:
        uav = out.uav_obs[0].numpy().astype(np.float32)
        user = out.user_obs[0].numpy().astype(np.float32)
        obs = {f"uav_{i}": uav[i] for i in range(len(uav))}
        obs.update({f"user_{i}": user[i] for i in range(len(user))})
        return obs

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        options = options or {}
        self._last = self._env.reset(
            seed=seed,
            split=self.layouts,
            uav_start=options.get("uav_start"),
            user_xy=options.get("user_xy"),
        )
        self.agents = list(self.possible_agents)
        return self._observations(self._last), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: missing for agents {missing}")
        uav = torch.tensor([[int(actions[f"uav_{i}"]) for i in range(self.scenario.num_uavs)]])
        user = None
        if self._env.num_user_agents:
            user = torch.tensor(
                [[int(actions[f"user_{i}"]) for i in range(self._env.num_user_agents)]]
            )
        out = self._env.step(uav, user)
        self._last = out
        reward = float(out.reward[0])
        done = bool(out.done[0])
        observations = self._observations(out)
        rewards = {agent: reward for agent in self.agents}
        terminations = {agent: False for agent in self.agents}
        truncations = {agent: done for agent in self.agents}
        info = {
            "eta": float(out.info["eta"][0]),
            "collisions": int(out.info["collisions"][0]),
            "rates": out.info["rates"][0].numpy(),
        }
        infos = {agent: dict(info) for agent in self.agents}
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        if self._last is None:
            raise RuntimeError("call reset() before state()")
        return self._last.state[0].numpy().astype(np.float32)

    def plan(self):
        """The finished episode as a `Plan` (docs/model.md, "Plans"): score it with
        `env.evaluate_plan(env.episode_scenario(), env.plan())`."""
        return self._env.plan(0)

    def episode_scenario(self) -> Scenario:
        """The scenario with this episode's layout, against which its plan is checked."""
        return self._env.episode_scenario(0)


def parallel_env(
    scenario: Scenario | str = "scenarios/paper.yaml",
    scheme: Scheme | str = Scheme.TAPC,
    layouts: Split | str = Split.TRAIN,
) -> UplinkParallelEnv:
    """The parallel env of a scenario (a `Scenario` or a YAML path), PettingZoo's factory
    convention; `layouts` names the stream `reset(seed)` draws from (train, validation, eval)."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    return UplinkParallelEnv(scenario, scheme, layouts)


def env(
    scenario: Scenario | str = "scenarios/paper.yaml",
    scheme: Scheme | str = Scheme.TAPC,
    layouts: Split | str = Split.TRAIN,
):
    """The same env in PettingZoo's AEC form (agents act one after another), by PettingZoo's
    own conversion."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, scheme, layouts))
