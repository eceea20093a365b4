"""The batched environment: B episodes of the paper's system stepped at once, on CPU or GPU.

Each step moves the UAVs first, then computes the slot's physics at the new positions
(docs/model.md "Mobility"), using the pure functions of `env.physics`. Observations follow
docs/model.md "Observations and state"; every finished episode can be turned into a `Plan`
that `env.evaluate_plan` scores to the same numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from env import physics
from env.layouts import Split, sample_layouts
from env.observations import ObsLayout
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


class UplinkEnv:
    """B independent episodes of one scenario under one scheme.

    Each episode's layout (UAV starts and GU positions) comes from `env.layouts`: layout seed
    `seed + b` of stream `split` for episode b (or the seeds given), the scenario's explicit
    positions where it gives them; pass `uav_start`/`user_xy` to `reset` to fix layouts.
    Observations are exactly docs/model.md's (`obs_layout` names their segments); whatever an agent
    adds to them (its id, its last move, its memory) is built on the agent's side
    (`marl.inputs`). `compile=True` runs each slot through `torch.compile` (same numbers,
    faster at large B).
    """

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int = 1,
        scheme: Scheme | str = Scheme.TAPC,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        record_plans: bool = True,
        compile: bool = False,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs: must be >= 1, got {num_envs}")
        self.scenario = scenario
        self.num_envs = num_envs
        self.layout: ActionLayout = action_layout(scenario, scheme)
        self.scheme = self.layout.scheme
        self.obs_layout = ObsLayout.of(scenario)
        self.device = torch.device(device)
        self.dtype = dtype
        self.record_plans = record_plans
        self._t = 0
        self._started = False

        s = scenario
        u, m = s.num_uavs, s.num_users
        self.num_uavs, self.num_users = u, m
        self.num_user_agents = m if self.layout.user_agents else 0
        self.uav_obs_dim = self.obs_layout.uav.dim
        self.user_obs_dim = self.obs_layout.user.dim
        self.state_dim = self.obs_layout.state.dim
        opts = {"device": self.device, "dtype": dtype}
        self._power_values = torch.as_tensor(s.power_values, **opts)
        self._uav_avail = torch.ones(num_envs, u, self.layout.num_uav_actions, **opts)
        self._user_avail = torch.ones(
            num_envs, self.num_user_agents, max(self.layout.num_user_actions, 1), **opts
        )
        self._sense_sq = s.sense_range * s.sense_range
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
        seed: int | Sequence[int] | None = None,
        split: Split | str = Split.EVAL,
        uav_start: Any = None,
        user_xy: Any = None,
    ) -> EnvStep:
        """Start B new episodes on the layouts of seeds `seed`, `seed + 1`, ... (or the B seeds
        given) of stream `split` (`env.layouts`); None draws a random first seed.

        uav_start [B,U,2] or [U,2] and user_xy [B,M,2] or [M,2] override the layout.
        """
        s, b = self.scenario, self.num_envs
        opts = {"device": self.device, "dtype": self.dtype}
        drawn_uav = drawn_user = None
        if uav_start is None or user_xy is None:
            drawn_uav, drawn_user = sample_layouts(s, self._seeds(seed), split)
        self.uav_start = self._layout_tensor(uav_start, drawn_uav, s.num_uavs, "uav_start")
        self.user_xy = self._layout_tensor(user_xy, drawn_user, s.num_users, "user_xy")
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
        # Nobody has been served before the first slot: zero rates, as a step reports them.
        info = {
            "rates": torch.zeros_like(self.cumulative),
            "eta": zeros,
            "collisions": zeros.long(),
        }
        return self._observe(
            self.uav_xy,
            rel,
            (rel * rel).sum(-1),
            self.cumulative,
            self.last_association,
            self.last_power,
            zeros,
            info,
        )

    def _seeds(self, seed: int | Sequence[int] | None) -> list[int]:
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % 2**62)
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + b for b in range(self.num_envs)]
        seeds = [int(x) for x in seed]
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: expected {self.num_envs} layout seeds, got {len(seeds)}")
        return seeds

    def _layout_tensor(self, given: Any, drawn: Any, count: int, name: str) -> torch.Tensor:
        if given is None:
            return torch.as_tensor(drawn, device=self.device, dtype=self.dtype)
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
        return out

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
        average = physics.running_average(cumulative, t)
        eta = physics.jain_index(average)
        weighted = physics.fairness_weighted_slot(eta, rates, s.slot)
        fairness_weighted = fairness_weighted + weighted
        total_bits = total_bits + slot_bits.sum(-1)
        collisions = physics.count_collisions(uav_xy, s.min_distance)
        reward = s.reward_scale * weighted + s.collision_penalty * collisions
        info = {
            "rates": rates,
            "eta": eta,
            "collisions": collisions,
            "association": association,
            "power": power,
            "uav_xy": uav_xy,
        }
        out = self._observe(uav_xy, rel, sq_dist, average, association, power, reward, info)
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
        reward: torch.Tensor,
        info: dict[str, torch.Tensor],
    ) -> EnvStep:
        """Observations (eqs. (12)-(13)) and state (eq. (14)) per docs/model.md, in the segment
        order of `self.obs_layout`."""
        s = self.scenario
        b, u, m = self.num_envs, self.num_uavs, self.num_users
        inv_area = 1.0 / s.area
        q = uav_xy * inv_area
        qx, qy = q[..., 0], q[..., 1]
        avg_n = average * (1.0 / s.throughput_norm)
        pow_n = last_power * (1.0 / s.p_max)
        vis_um = (sq_dist <= self._sense_sq).to(self.dtype)  # [B,U,M]
        rel_x = rel[..., 0] * inv_area * vis_um
        rel_y = rel[..., 1] * inv_area * vis_um
        # The other UAVs of UAV u, in the cyclic order u+1, u+2, ... (mod U).
        if u > 1:
            other_x = torch.stack([qx.roll(-k, 1) for k in range(1, u)], -1) - qx.unsqueeze(-1)
            other_y = torch.stack([qy.roll(-k, 1) for k in range(1, u)], -1) - qy.unsqueeze(-1)
        else:
            other_x = other_y = q.new_zeros(b, 1, 0)
        vis_uu = (other_x * other_x + other_y * other_y <= self._sense_sq * inv_area**2).to(
            self.dtype
        )
        uav_parts = {
            "own_xy": q,
            "uav_visible": vis_uu,
            "uav_dx": other_x * vis_uu,
            "uav_dy": other_y * vis_uu,
            "gu_visible": vis_um,
            "gu_dx": rel_x,
            "gu_dy": rel_y,
            "gu_average": avg_n.unsqueeze(1).expand(b, u, m) * vis_um,
            "gu_power": pow_n.unsqueeze(1).expand(b, u, m) * vis_um,
        }
        uav_obs = torch.cat([uav_parts[name] for name in self.obs_layout.uav.names], -1)

        one_hot = F.one_hot(last_association, u + 1).to(self.dtype)
        if self.num_user_agents:
            user_parts = {
                "own_xy": self._user_xy_n,
                "last_association": one_hot,
                "last_power": pow_n.unsqueeze(-1),
                "uav_visible": vis_um.transpose(1, 2),
                "uav_dx": -rel_x.transpose(1, 2),
                "uav_dy": -rel_y.transpose(1, 2),
            }
            user_obs = torch.cat([user_parts[name] for name in self.obs_layout.user.names], -1)
        else:
            user_obs = self._no_user_obs

        state_parts = {
            "uav_xy": q.reshape(b, -1),
            "user_xy": self._user_xy_n.reshape(b, -1),
            "last_association": one_hot.reshape(b, -1),
            "last_power": pow_n,
            "average": avg_n,
        }
        state = torch.cat([state_parts[name] for name in self.obs_layout.state.names], -1)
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
