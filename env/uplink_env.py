"""The batched environment: B episodes of the paper's system stepped at once, on CPU or GPU.

Each step moves the UAVs first, then computes the slot's physics at the new positions
(SPEC.md "Mobility"), using the pure functions of `env.physics`. Observations follow
SPEC.md "Observations and state"; every finished episode can be turned into a `Plan`
that `env.evaluate_plan` scores to the same numbers.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from env import physics
from env.local_rule import LocalGreedyRule
from env.plan import Plan
from env.scenario import Scenario
from env.schemes import ActionLayout, Scheme, action_layout, decode_user_actions


@dataclasses.dataclass
class EnvStep:
    """What `reset` and `step` return; batch first everywhere.

    uav_obs [B,U,obs_uav], user_obs [B,N_user,obs_user] (N_user = 0 when GUs are not agents),
    state [B,S], uav_avail [B,U,A_uav] and user_avail [B,N_user,A_user] (all actions are
    always available in this system: a move at the edge stops there), reward [B],
    done [B], info: per-slot tensors (rates, eta, collisions, association, power, uav_xy).
    """

    uav_obs: torch.Tensor
    user_obs: torch.Tensor
    state: torch.Tensor
    uav_avail: torch.Tensor
    user_avail: torch.Tensor
    reward: torch.Tensor
    done: torch.Tensor
    info: dict[str, torch.Tensor]


# How observations scale relative positions: by the area (SPEC.md) or by the sensing range.
RELATIVE_SCALES = ("area", "sense")


class UplinkEnv:
    """B independent episodes of one scenario under one scheme.

    Each episode's layout (UAV starts and GU positions) is the scenario's explicit one when it
    gives positions, otherwise drawn uniformly in the area at `reset(seed)`, as in the paper's
    training (Section 6.1); pass `uav_start`/`user_xy` to `reset` to fix layouts per episode.
    Extra observation features (`obs_agent_id`, `obs_time`, `obs_last_action`: a UAV's last
    move, one-hot, as PyMARL's agents see by default; `obs_advice`: the action the local
    greedy rule of `env.local_rule` suggests from the agent's own observations, one-hot, for
    residual learning on top of it; the env keeps each UAV's memory for the rule) are opt-in
    departures, and so is `obs_relative_scale="sense"`: relative positions divided by the
    sensing range (in [-1, 1]) instead of SPEC.md's area (in [-0.25, 0.25] at the paper's 500 m
    of 2000 m).
    `compile=True` runs each slot through `torch.compile` (same numbers, faster at large B).

    Observation vectors are laid out feature-major: e.g. a UAV sees its own xy, then the
    visibility flags of the other UAVs (cyclic order u+1, u+2, ... mod U), their relative x,
    their relative y, then the GUs' visibility flags, relative x, relative y, average
    throughputs and last powers. Out-of-range entities are zeros with a 0 flag.
    """

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int = 1,
        scheme: Scheme | str = Scheme.TAPC,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        obs_agent_id: bool = False,
        obs_time: bool = False,
        obs_last_action: bool = False,
        obs_advice: bool = False,
        obs_relative_scale: str = "area",
        record_plans: bool = True,
        compile: bool = False,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs: must be >= 1, got {num_envs}")
        self.scenario = scenario
        self.num_envs = num_envs
        self.layout: ActionLayout = action_layout(scenario, scheme)
        self.scheme = self.layout.scheme
        self.device = torch.device(device)
        self.dtype = dtype
        self.obs_agent_id = obs_agent_id
        self.obs_time = obs_time
        self.obs_last_action = obs_last_action
        self.obs_advice = obs_advice
        if obs_relative_scale not in RELATIVE_SCALES:
            raise ValueError(
                f"obs_relative_scale: unknown value {obs_relative_scale!r}; "
                f"allowed: {', '.join(RELATIVE_SCALES)}"
            )
        self.obs_relative_scale = obs_relative_scale
        self.record_plans = record_plans
        self._t = 0
        self._started = False

        s = scenario
        u, m = s.num_uavs, s.num_users
        self.num_uavs, self.num_users = u, m
        self.num_user_agents = m if self.layout.user_agents else 0
        moves = self.layout.num_uav_actions
        self.uav_obs_dim = 2 + 3 * (u - 1) + 5 * m + (u if obs_agent_id else 0) + int(obs_time)
        self.uav_obs_dim += moves * (int(obs_last_action) + int(obs_advice))
        self.user_obs_dim = 2 + (u + 1) + 1 + 3 * u + (m if obs_agent_id else 0) + int(obs_time)
        self.user_obs_dim += self.layout.num_user_actions if obs_advice else 0
        self.state_dim = 2 * u + 2 * m + m * (u + 1) + m + m + int(obs_time)
        opts = {"device": self.device, "dtype": dtype}
        self._power_values = torch.as_tensor(s.power_values, **opts)
        self._uav_ids = torch.eye(u, **opts)
        self._user_ids = torch.eye(m, **opts)
        self._uav_avail = torch.ones(num_envs, u, self.layout.num_uav_actions, **opts)
        self._user_avail = torch.ones(
            num_envs, self.num_user_agents, max(self.layout.num_user_actions, 1), **opts
        )
        self._sense_sq = s.sense_range * s.sense_range
        self._rel_scale = s.area / (s.sense_range if obs_relative_scale == "sense" else s.area)
        self.local_rule = LocalGreedyRule(s, self.scheme, s.area / self._rel_scale)
        # torch.compile fuses the slot into a few kernels (one-off compile of tens of seconds).
        self._kernel = (
            torch.compile(self._slot, dynamic=False, fullgraph=True) if compile else self._slot
        )

    # ------------------------------------------------------------------ episode control
    @property
    def t(self) -> int:
        """Slots played in the current episodes (0 after reset, T when done)."""
        return self._t

    def reset(
        self,
        seed: int | None = None,
        uav_start: Any = None,
        user_xy: Any = None,
    ) -> EnvStep:
        """Start B new episodes. `seed` draws the layouts the scenario does not fix.

        uav_start [B,U,2] or [U,2] and user_xy [B,M,2] or [M,2] override the layout.
        """
        s, b = self.scenario, self.num_envs
        opts = {"device": self.device, "dtype": self.dtype}
        gen = torch.Generator(device="cpu")
        gen.manual_seed(int(seed) if seed is not None else int(torch.randint(2**62, (1,))))
        draw_uav = torch.rand(b, s.num_uavs, 2, generator=gen, dtype=torch.float64) * s.area
        draw_user = torch.rand(b, s.num_users, 2, generator=gen, dtype=torch.float64) * s.area
        fixed_uav, fixed_user = s.layout()
        if uav_start is None and s.uav_start is not None:
            uav_start = fixed_uav
        if user_xy is None and s.user_positions is not None:
            user_xy = fixed_user
        self.uav_start = self._layout_tensor(uav_start, draw_uav, s.num_uavs, "uav_start")
        self.user_xy = self._layout_tensor(user_xy, draw_user, s.num_users, "user_xy")
        self.uav_xy = self.uav_start.clone()
        self._user_xy_n = self.user_xy / s.area
        self._no_user_obs = torch.zeros(b, 0, self.user_obs_dim, **opts)
        self.cumulative = torch.zeros(b, s.num_users, **opts)  # Gamma_t^m, bit
        self.last_association = torch.zeros(b, s.num_users, dtype=torch.long, device=self.device)
        self.last_power = torch.zeros(b, s.num_users, **opts)
        self.fairness_weighted = torch.zeros(b, **opts)  # Gamma_f so far, bit
        self.total_bits = torch.zeros(b, **opts)
        self._t = 0
        self._started = True
        if self.record_plans:
            t = s.horizon
            self._rec_xy = torch.zeros(t, b, s.num_uavs, 2, **opts)
            self._rec_assoc = torch.zeros(t, b, s.num_users, dtype=torch.long, device=self.device)
            self._rec_power = torch.zeros(t, b, s.num_users, **opts)
        rel = self.user_xy.unsqueeze(1) - self.uav_xy.unsqueeze(2)
        zeros = torch.zeros(b, **opts)
        info = {"eta": zeros, "collisions": zeros.long()}
        t0 = torch.zeros((), **opts)
        out = self._observe(
            self.uav_xy,
            rel,
            (rel * rel).sum(-1),
            self.cumulative,
            self.last_association,
            self.last_power,
            None,
            t0,
            zeros,
            info,
        )
        if self.obs_advice:
            self._rule_memory = self.local_rule.initial_memory((b, s.num_uavs), **opts)
            self._advise(out, torch.full((b, s.num_uavs), -1, device=self.device))
        return out

    def _layout_tensor(
        self, given: Any, drawn: torch.Tensor, count: int, name: str
    ) -> torch.Tensor:
        if given is None:
            return drawn.to(device=self.device, dtype=self.dtype)
        tensor = torch.as_tensor(np.asarray(given, dtype=float), device=self.device)
        if tensor.shape == (count, 2):
            tensor = tensor.expand(self.num_envs, count, 2)
        if tensor.shape != (self.num_envs, count, 2):
            raise ValueError(
                f"{name}: expected shape [{self.num_envs},{count},2] or [{count},2], "
                f"got {list(tensor.shape)}"
            )
        return tensor.to(self.dtype).contiguous()

    def step(self, uav_actions: torch.Tensor, user_actions: torch.Tensor | None = None) -> EnvStep:
        """Play one slot: move (eq. (1)), then channel, scheduling, SINR and rates (eqs. (3)-(9)).

        uav_actions [B,U] in 0..A_uav-1; user_actions [B,M] in 0..A_user-1 (None under TC).
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        s = self.scenario
        if self._t >= s.horizon:
            raise RuntimeError(f"the episodes are over (T = {s.horizon}); call reset()")
        self._t += 1
        t = torch.tensor(float(self._t), device=self.device, dtype=self.dtype)
        (
            self.uav_xy,
            self.cumulative,
            self.fairness_weighted,
            self.total_bits,
            self.last_association,
            self.last_power,
            out,
        ) = self._kernel(
            self.uav_xy,
            self.cumulative,
            self.fairness_weighted,
            self.total_bits,
            t,
            uav_actions,
            user_actions,
        )
        if self.record_plans:
            self._rec_xy[self._t - 1] = self.uav_xy
            self._rec_assoc[self._t - 1] = self.last_association
            self._rec_power[self._t - 1] = self.last_power
        out.done = torch.full((self.num_envs,), self._t >= s.horizon, device=self.device)
        if self.obs_advice:
            self._advise(out, uav_actions)
        return out

    def _advise(self, out: EnvStep, last_move: torch.Tensor) -> None:
        """Append the local rule's suggestion to each agent's observation (`obs_advice`).
        Outside the compilable slot: the rule keeps each UAV's memory across slots."""
        advice, self._rule_memory = self.local_rule.uav_actions(
            out.uav_obs, last_move, self._rule_memory
        )
        moves = self.layout.num_uav_actions
        out.uav_obs = torch.cat([out.uav_obs, F.one_hot(advice, moves).to(self.dtype)], -1)
        if self.num_user_agents:
            advice = self.local_rule.user_actions(out.user_obs)
            actions = self.layout.num_user_actions
            out.user_obs = torch.cat([out.user_obs, F.one_hot(advice, actions).to(self.dtype)], -1)

    def _slot(
        self,
        uav_xy: torch.Tensor,
        cumulative: torch.Tensor,
        fairness_weighted: torch.Tensor,
        total_bits: torch.Tensor,
        t: torch.Tensor,
        uav_actions: torch.Tensor,
        user_actions: torch.Tensor | None,
    ) -> tuple:
        """One slot as a function of the episode state (no Python-side state), so that it can
        be handed to `torch.compile` whole."""
        s = self.scenario
        uav_xy = physics.move_uavs(uav_xy, uav_actions, s.step_length, s.area)
        rel = self.user_xy.unsqueeze(1) - uav_xy.unsqueeze(2)  # w_m - q_u [B,U,M,2]
        sq_dist = (rel * rel).sum(-1)
        gain = physics.path_gain(sq_dist, s.height, s.rho0)
        association, power = decode_user_actions(
            self.layout, user_actions, gain, self._power_values
        )
        rates, _ = physics.slot_rates(
            gain, association, power, s.noise_power, s.bandwidth, self.layout.spectrum
        )
        slot_bits = rates * s.slot
        cumulative = cumulative + slot_bits
        average = cumulative / t  # running average, eq. after (7)
        eta = physics.jain_index(average)
        slot_total = slot_bits.sum(-1)
        fairness_weighted = fairness_weighted + eta * slot_total
        total_bits = total_bits + slot_total
        collisions = physics.count_collisions(uav_xy, s.min_distance)
        reward = s.reward_scale * eta * slot_total + s.collision_penalty * collisions
        info = {
            "rates": rates,
            "eta": eta,
            "collisions": collisions,
            "association": association,
            "power": power,
            "uav_xy": uav_xy,
        }
        out = self._observe(
            uav_xy, rel, sq_dist, average, association, power, uav_actions, t, reward, info
        )
        return uav_xy, cumulative, fairness_weighted, total_bits, association, power, out

    # ------------------------------------------------------------------ observations
    def _observe(
        self,
        uav_xy: torch.Tensor,
        rel: torch.Tensor,
        sq_dist: torch.Tensor,
        average: torch.Tensor,
        last_association: torch.Tensor,
        last_power: torch.Tensor,
        last_move: torch.Tensor | None,
        t: torch.Tensor,
        reward: torch.Tensor,
        info: dict[str, torch.Tensor],
    ) -> EnvStep:
        """Observations (eqs. (12)-(13)) and state (eq. (14)) per SPEC.md, feature-major.

        last_move [B, U]: the UAV actions just played (None before the first slot)."""
        s = self.scenario
        b, u, m = self.num_envs, self.num_uavs, self.num_users
        inv_area = 1.0 / s.area
        q = uav_xy * inv_area
        qx, qy = q[..., 0], q[..., 1]
        avg_n = average * (1.0 / s.throughput_norm)
        pow_n = last_power * (1.0 / s.p_max)
        vis_um = (sq_dist <= self._sense_sq).to(self.dtype)  # [B,U,M]
        rel_x = rel[..., 0] * (inv_area * self._rel_scale) * vis_um
        rel_y = rel[..., 1] * (inv_area * self._rel_scale) * vis_um
        # The other UAVs of UAV u, in the cyclic order u+1, u+2, ... (mod U).
        if u > 1:
            other_x = torch.stack([qx.roll(-k, 1) for k in range(1, u)], -1) - qx.unsqueeze(-1)
            other_y = torch.stack([qy.roll(-k, 1) for k in range(1, u)], -1) - qy.unsqueeze(-1)
        else:
            other_x = other_y = q.new_zeros(b, 1, 0)
        vis_uu = (other_x * other_x + other_y * other_y <= self._sense_sq * inv_area**2).to(
            self.dtype
        )
        time_feature = (t / s.horizon).expand(b, 1) if self.obs_time else None
        uav_parts = [
            q,
            vis_uu,
            other_x * (vis_uu * self._rel_scale),
            other_y * (vis_uu * self._rel_scale),
            vis_um,
            rel_x,
            rel_y,
            avg_n.unsqueeze(1).expand(b, u, m) * vis_um,
            pow_n.unsqueeze(1).expand(b, u, m) * vis_um,
        ]
        if self.obs_agent_id:
            uav_parts.append(self._uav_ids.expand(b, u, u))
        if time_feature is not None:
            uav_parts.append(time_feature.unsqueeze(1).expand(b, u, 1))
        moves = self.layout.num_uav_actions
        if self.obs_last_action:
            if last_move is None:
                uav_parts.append(q.new_zeros(b, u, moves))
            else:
                uav_parts.append(F.one_hot(last_move, moves).to(self.dtype))
        uav_obs = torch.cat(uav_parts, -1)

        one_hot = F.one_hot(last_association, u + 1).to(self.dtype)
        if self.num_user_agents:
            user_parts = [
                self._user_xy_n,
                one_hot,
                pow_n.unsqueeze(-1),
                vis_um.transpose(1, 2),
                -rel_x.transpose(1, 2),
                -rel_y.transpose(1, 2),
            ]
            if self.obs_agent_id:
                user_parts.append(self._user_ids.expand(b, m, m))
            if time_feature is not None:
                user_parts.append(time_feature.unsqueeze(1).expand(b, m, 1))
            user_obs = torch.cat(user_parts, -1)
        else:
            user_obs = self._no_user_obs

        state_parts = [q.reshape(b, -1), self._user_xy_n.reshape(b, -1), one_hot.reshape(b, -1)]
        state_parts += [pow_n, avg_n]
        if time_feature is not None:
            state_parts.append(time_feature)
        state = torch.cat(state_parts, -1)
        done = torch.zeros(b, dtype=torch.bool, device=self.device)
        return EnvStep(
            uav_obs, user_obs, state, self._uav_avail, self._user_avail, reward, done, info
        )

    # ------------------------------------------------------------------ plans
    def plan(self, index: int) -> Plan:
        """The plan episode `index` played so far (all T slots once the episode is done)."""
        if not self.record_plans:
            raise RuntimeError("this env was built with record_plans=False")
        if self._t < self.scenario.horizon:
            raise RuntimeError(f"episode not finished: {self._t} of {self.scenario.horizon} slots")
        return Plan(
            uav_start=self.uav_start[index].double().cpu().numpy(),
            user_xy=self.user_xy[index].double().cpu().numpy(),
            uav_xy=self._rec_xy[:, index].double().cpu().numpy(),
            association=self._rec_assoc[:, index].cpu().numpy(),
            power=self._rec_power[:, index].double().cpu().numpy(),
            spectrum=self.layout.spectrum,
        )

    def episode_scenario(self, index: int) -> Scenario:
        """The scenario with episode `index`'s layout, against which its plan is checked."""
        return self.scenario.with_layout(
            self.uav_start[index].double().cpu().numpy(), self.user_xy[index].double().cpu().numpy()
        )
