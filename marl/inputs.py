"""Agent inputs: what an agent adds to its own observation before its network sees it.

The env returns exactly the model's observations (`env.ObsLayout`); as in PyMARL's
`BasicMAC._build_inputs`, the agent side appends its extras (`InputConfig`), in this order:
UAV: observation, agent id (U), t/T, last move (one-hot), its memory of the GUs (per GU: seen
once, last-seen relative x and y, slots since, average then; optionally the average's
forecast), its coverage (the share of the area it has never had in sensing range, the nearest
such spot's relative x and y), its memory of the other UAVs (met once, last-seen relative x
and y, slots since), the shares of GUs never seen and UAVs never met; GU: observation,
agent id (M), t/T, its own service (its average throughput, served in the last slot or not).
The mixer's state gets t/T appended when `time` is on. Everything here is what an agent holds
on board: its index, the clock, its last move, what it saw before and what it sent.
`AgentInputs.layouts` names every segment of each input (`env.observations.VectorLayout`),
so that networks reading entities (`marl.networks.EntityQNetwork`) take their slices from it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import torch.nn.functional as F

from env import EnvStep, ObsLayout, Scenario, UplinkEnv
from env.observations import RELATIVE_SEGMENTS, VectorLayout
from marl.config import InputConfig, TrainConfig

# The memory input's segments (`InputConfig.memory`), M values each.
MEMORY_SEGMENTS = ("memory_known", "memory_dx", "memory_dy", "memory_age", "memory_average")
# The memory's forecast (`InputConfig.forecast`), M values.
FORECAST_SEGMENT = "memory_forecast"
# The memory of the other UAVs (`InputConfig.uav_memory`), U - 1 values each (cyclic order).
UAV_MEMORY_SEGMENTS = ("uav_memory_known", "uav_memory_dx", "uav_memory_dy", "uav_memory_age")
# The coverage input's segments (`InputConfig.coverage`), one value each, and its map's cells
# per side (100 m cells on the paper's 2000 m area: one move).
COVERAGE_SEGMENTS = ("coverage_left", "coverage_dx", "coverage_dy")
COVER_CELLS = 20
# A GU's own service (`InputConfig.own_service`), one value each.
OWN_SERVICE_SEGMENTS = ("own_average", "own_served")


def cover_cells() -> np.ndarray:
    """The coverage map's cell centres [C, 2] in area units (float64), row-major: the one grid
    of the batched inputs and of an agent's own on board (`marl.onboard.OnboardInputs`)."""
    centres = (np.arange(COVER_CELLS, dtype=np.float64) + 0.5) / COVER_CELLS
    return np.stack(np.meshgrid(centres, centres, indexing="ij"), -1).reshape(-1, 2)


def effective_inputs(config: TrainConfig) -> InputConfig:
    """The inputs a config's agents take (MADDPG's shared actors always take their id)."""
    return dataclasses.replace(config.inputs, agent_id=config.agent_ids)


def union_inputs(inputs: list[InputConfig]) -> InputConfig:
    """Every input that any of `inputs` takes: each flag on where one has it on; the other
    settings (`relative_scale`) are the first's, which an ensemble's members share
    (`marl.ensemble.check_members`)."""
    flags = {
        f.name: any(getattr(i, f.name) for i in inputs)
        for f in dataclasses.fields(InputConfig)
        if isinstance(getattr(inputs[0], f.name), bool)
    }
    return dataclasses.replace(inputs[0], **flags)


def columns(within: VectorLayout, part: VectorLayout) -> torch.Tensor | None:
    """The indices into an input laid out as `within` of the values of one laid out as `part`
    (segment by segment, by name): how an agent that takes fewer inputs reads its own from
    a larger input vector. None where the two are one layout (it reads all of it)."""
    if part == within:
        return None
    indices = []
    for name, size in part.segments:
        where = within[name]
        if where.stop - where.start != size:
            raise ValueError(f"segment {name!r}: {size} values, but {where.stop - where.start}")
        indices += range(where.start, where.stop)
    return torch.tensor(indices, dtype=torch.long)


class AgentInputs:
    """Builds every agent's input for one batched env, slot after slot (stateful like the env:
    `reset` with the env, `observe` each env output, `played` each slot's UAV moves)."""

    def __init__(self, env: UplinkEnv, inputs: InputConfig) -> None:
        self.inputs = inputs
        self.scenario: Scenario = env.scenario
        self.layout: ObsLayout = env.obs_layout
        self.moves = env.layout.num_uav_actions
        s, u, m = env.scenario, env.num_uavs, env.num_users
        ids, time = [("agent_id", u)] if inputs.agent_id else [], [("time", 1)] * inputs.time
        uav_extras = ids + time + [("last_move", self.moves)] * inputs.last_action
        uav_extras += [(name, m) for name in MEMORY_SEGMENTS] if inputs.memory else []
        uav_extras += [(FORECAST_SEGMENT, m)] if inputs.forecast else []
        uav_extras += [(name, 1) for name in COVERAGE_SEGMENTS] if inputs.coverage else []
        uav_extras += [(name, u - 1) for name in UAV_MEMORY_SEGMENTS] if inputs.uav_memory else []
        user_extras = ([("agent_id", m)] if inputs.agent_id else []) + time
        user_extras += [(name, 1) for name in OWN_SERVICE_SEGMENTS] if inputs.own_service else []
        self.layouts = {
            "uav": VectorLayout(self.layout.uav.segments + tuple(uav_extras)),
            "user": VectorLayout(self.layout.user.segments + tuple(user_extras)),
        }
        self.uav_dim = self.layouts["uav"].dim
        self.user_dim = self.layouts["user"].dim
        self.state_dim = env.state_dim + int(inputs.time)
        self.relative = s.area / s.sense_range if inputs.relative_scale == "sense" else None
        self.cells = torch.from_numpy(cover_cells())  # [C, 2], area units
        self.reset(env.num_envs)

    def reset(self, batch: int) -> None:
        """A new episode for `batch` envs: clock 0, no last move, nothing seen."""
        self.t = 0
        self.last_move = np.full((batch, self.scenario.num_uavs), -1)
        self.seen = None  # the GU memory input, from the first observation on
        self.met = None  # the UAV memory input, from the first observation on
        self.covered = None  # the coverage input's map, from the first observation on

    def played(self, uav_actions: torch.Tensor) -> None:
        """The moves the UAVs just made (their next input's last move)."""
        self.last_move = uav_actions.cpu().numpy()

    def observe(self, out: EnvStep) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """(inputs [B, N, D] per agent type, the mixer's state [B, S]) for the env output of
        slot `t` (0 = after reset); advances the clock and the memory."""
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
        if inputs.memory:
            uav.append(self._remember(out.uav_obs))
        if inputs.coverage:
            uav.append(self._cover(out.uav_obs))
        if inputs.uav_memory:
            uav.append(self._remember_uavs(out.uav_obs))
        if inputs.own_service and n_user:
            user.append(self._own_service(out))
        obs = {"uav": torch.cat(uav, -1)}
        if n_user:
            obs["user"] = torch.cat(user, -1)
        state = torch.cat([out.state, time], -1) if inputs.time else out.state
        self.t += 1
        return obs, state

    def _remember(self, uav_obs: torch.Tensor) -> torch.Tensor:
        """The memory input of slot t: each UAV's last sight of each GU, taken in now. Per GU:
        seen at least once, where it was seen relative to where the UAV is now (scaled as the
        observation's relative positions), slots since then / T, its average at that sight."""
        lay = self.layout.uav
        average = uav_obs[..., lay["gu_average"]]  # [B, U, M]
        self.seen, parts = self._last_sight(self.seen, uav_obs, "gu", {"average": average})
        then = self.seen["average"] * parts[0]  # zero for a GU never seen
        parts.append(then)
        if self.inputs.forecast:
            # Unserved since the sight, its cumulative throughput stays, so its average falls
            # as 1/t (`env.physics.running_average`); 0 before the first slot.
            parts.append(then * self.seen["at"] / max(self.t, 1))
        return torch.cat(parts, -1)

    def _own_service(self, out: EnvStep) -> torch.Tensor:
        """Each GU's own service after slot t [B, M, 2]: its average throughput (the state's,
        normalized as in the UAVs' observations) and 1 if it was served in slot t (0 after
        reset)."""
        average = out.state[..., self.layout.state["average"]]
        served = (out.info["rates"] > 0).to(average.dtype)
        return torch.stack([average, served], -1)

    def _remember_uavs(self, uav_obs: torch.Tensor) -> torch.Tensor:
        """The UAV memory input of slot t: each UAV's last sight of each other UAV, taken in
        now. Per other UAV: met at least once, where it was seen relative to where the UAV is
        now (scaled as the observation's relative positions), slots since then / T."""
        self.met, parts = self._last_sight(self.met, uav_obs, "uav")
        return torch.cat(parts, -1)

    def _last_sight(
        self,
        memory: dict[str, torch.Tensor] | None,
        uav_obs: torch.Tensor,
        entity: str,
        values: dict[str, torch.Tensor] | None = None,
    ) -> tuple[dict[str, torch.Tensor], list[torch.Tensor]]:
        """The memory of each UAV's last sight of each `entity` ("gu" or "uav", the segment
        prefix) with this observation taken in, and its parts [B, U, n] each: seen once, the
        relative x and y of where it was seen (from where the UAV is now), slots since / T.
        `values` are kept as they were at the last sight too."""
        lay, values = self.layout.uav, values or {}
        visible = uav_obs[..., lay[f"{entity}_visible"]] > 0  # [B, U, n]
        own = uav_obs[..., lay["own_xy"]].unsqueeze(-2)  # [B, U, 1, 2] (area units)
        rel = torch.stack(
            [uav_obs[..., lay[f"{entity}_dx"]], uav_obs[..., lay[f"{entity}_dy"]]], -1
        )
        now = torch.full_like(rel[..., 0], self.t)
        if memory is None:
            memory = {"known": visible, "xy": own + rel, "at": torch.zeros_like(now)}
            memory.update({k: torch.zeros_like(v) for k, v in values.items()})
        memory = {
            "known": memory["known"] | visible,
            "xy": torch.where(visible.unsqueeze(-1), own + rel, memory["xy"]),
            "at": torch.where(visible, now, memory["at"]),
            **{k: torch.where(visible, v, memory[k]) for k, v in values.items()},
        }
        known = memory["known"].to(rel.dtype)
        offset = (memory["xy"] - own) * known.unsqueeze(-1) * (self.relative or 1.0)
        age = (self.t - memory["at"]) * known / self.scenario.horizon
        return memory, [known, offset[..., 0], offset[..., 1], age]

    def _cover(self, uav_obs: torch.Tensor) -> torch.Tensor:
        """The coverage input of slot t: each UAV's map of the cells it has had within sensing
        range, taken in now; the share of cells never sensed and the offset to the nearest
        one (scaled as the observation's relative positions; zeros once all are sensed)."""
        s = self.scenario
        own = uav_obs[..., self.layout.uav["own_xy"]]  # [B, U, 2]
        cells = self.cells.to(own)
        offset = cells - own.unsqueeze(-2)  # [B, U, C, 2]
        sq = offset.square().sum(-1)
        near = sq <= (s.sense_range / s.area) ** 2
        self.covered = near if self.covered is None else self.covered | near
        left = ~self.covered
        nearest = sq.masked_fill(self.covered, torch.inf).argmin(-1, keepdim=True)
        to = offset.gather(-2, nearest.unsqueeze(-1).expand(*nearest.shape, 2)).squeeze(-2)
        to = to * left.any(-1, keepdim=True) * (self.relative or 1.0)
        return torch.cat([left.to(own.dtype).mean(-1, keepdim=True), to], -1)

    def bare(self, x: torch.Tensor, kind: str) -> torch.Tensor:
        """An agent's observation as the env gave it, from its input x [..., D] (the leading
        segments, relative positions scaled back): the inverse of `_rescaled`."""
        lay = getattr(self.layout, kind)
        x = x[..., : lay.dim].clone()
        if self.relative is not None:
            for name in RELATIVE_SEGMENTS[kind]:
                x[..., lay[name]] /= self.relative
        return x

    def _rescaled(self, obs: torch.Tensor, kind: str) -> torch.Tensor:
        if self.relative is None:
            return obs
        obs = obs.clone()
        lay = getattr(self.layout, kind)
        for name in RELATIVE_SEGMENTS[kind]:
            obs[..., lay[name]] *= self.relative
        return obs
