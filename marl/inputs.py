"""Agent inputs: what an agent adds to its own observation before its network sees it.

The env returns exactly the model's observations (`env.ObsLayout`); as in PyMARL's
`BasicMAC._build_inputs`, the agent side appends its extras (`InputConfig`), in this order:
UAV: observation, agent id (U), t/T, last move (one-hot), the local rule's advice (one-hot);
GU: observation, agent id (M), t/T, advice. The mixer's state gets t/T appended when `time`
is on. Everything here is what an agent holds on board: its index, the clock, its last move,
and for advice the rule's memory of its own past observations.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import torch.nn.functional as F

from env import EnvStep, ObsLayout, Scenario, UplinkEnv
from env.observations import RELATIVE_SEGMENTS
from marl.config import InputConfig, TrainConfig
from policies.local_rule import LocalRule


def effective_inputs(config: TrainConfig) -> InputConfig:
    """The inputs a config's agents take (MADDPG's shared actors always take their id)."""
    return dataclasses.replace(config.inputs, agent_id=config.agent_ids)


class AgentInputs:
    """Builds every agent's input for one batched env, slot after slot (stateful like the env:
    `reset` with the env, `observe` each env output, `played` each slot's UAV moves)."""

    def __init__(self, env: UplinkEnv, inputs: InputConfig) -> None:
        self.inputs = inputs
        self.scenario: Scenario = env.scenario
        self.layout: ObsLayout = env.obs_layout
        self.moves = env.layout.num_uav_actions
        self.num_user_actions = env.layout.num_user_actions
        s, u, m = env.scenario, env.num_uavs, env.num_users
        self.uav_dim = env.uav_obs_dim + (u if inputs.agent_id else 0) + int(inputs.time)
        self.uav_dim += self.moves * (int(inputs.last_action) + int(inputs.rule_advice))
        self.user_dim = env.user_obs_dim + (m if inputs.agent_id else 0) + int(inputs.time)
        self.user_dim += self.num_user_actions if inputs.rule_advice else 0
        self.state_dim = env.state_dim + int(inputs.time)
        self.rule = LocalRule(s, env.scheme) if inputs.rule_advice else None
        self.relative = s.area / s.sense_range if inputs.relative_scale == "sense" else None
        self.reset(env.num_envs)

    def reset(self, batch: int) -> None:
        """A new episode for `batch` envs: clock 0, no last move, empty rule memory."""
        self.t = 0
        self.last_move = np.full((batch, self.scenario.num_uavs), -1)
        self.memory = self.rule.initial_memory(self.last_move.shape) if self.rule else None

    def played(self, uav_actions: torch.Tensor) -> None:
        """The moves the UAVs just made (their next input's last move)."""
        self.last_move = uav_actions.cpu().numpy()

    def observe(self, out: EnvStep) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """(inputs [B, N, D] per agent type, the mixer's state [B, S]) for the env output of
        slot `t` (0 = after reset); advances the clock and the rule's memory."""
        inputs, s = self.inputs, self.scenario
        b, u = out.uav_obs.shape[:2]
        opts = {"device": out.uav_obs.device, "dtype": out.uav_obs.dtype}
        # t/T computed as the env's clock would (a float tensor over the horizon).
        time = (torch.tensor(float(self.t), **opts) / s.horizon).expand(b, 1)
        uav = [self._rescaled(out.uav_obs, "uav")]
        user = [self._rescaled(out.user_obs, "user")]
        n_user = out.user_obs.shape[1]
        if inputs.agent_id:
            uav.append(torch.eye(u, **opts).expand(b, u, u))
            user.append(torch.eye(s.num_users, **opts).expand(b, n_user, s.num_users))
        if inputs.time:
            uav.append(time.unsqueeze(1).expand(b, u, 1))
            user.append(time.unsqueeze(1).expand(b, n_user, 1))
        if inputs.last_action:
            moved = torch.from_numpy(self.last_move).to(opts["device"])
            one_hot = F.one_hot(moved.clamp(min=0), self.moves).to(opts["dtype"])
            uav.append(one_hot * (moved >= 0).unsqueeze(-1).to(opts["dtype"]))
        if self.rule is not None:
            advice, self.memory = self.rule.uav_actions(
                out.uav_obs.cpu().numpy(), self.last_move, self.memory
            )
            uav.append(self._one_hot(advice, self.moves, opts))
            if n_user:
                advice = self.rule.user_actions(out.user_obs.cpu().numpy())
                user.append(self._one_hot(advice, self.num_user_actions, opts))
        obs = {"uav": torch.cat(uav, -1)}
        if n_user:
            obs["user"] = torch.cat(user, -1)
        state = torch.cat([out.state, time], -1) if inputs.time else out.state
        self.t += 1
        return obs, state

    def _rescaled(self, obs: torch.Tensor, kind: str) -> torch.Tensor:
        if self.relative is None:
            return obs
        obs = obs.clone()
        lay = getattr(self.layout, kind)
        for name in RELATIVE_SEGMENTS[kind]:
            obs[..., lay[name]] *= self.relative
        return obs

    @staticmethod
    def _one_hot(actions: np.ndarray, count: int, opts: dict) -> torch.Tensor:
        index = torch.from_numpy(np.asarray(actions, dtype=np.int64)).to(opts["device"])
        return F.one_hot(index, count).to(opts["dtype"])
