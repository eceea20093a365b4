"""The local greedy rule: each agent's action from its own observations alone.

It reads nothing but one agent's observation vector (SPEC.md "Observations and state", the
leading features, so opt-in extras appended behind do not disturb it), and a UAV also what it
remembers of its own past observations (`UavMemory`) and its last move, all of which an agent
has on board.
- UAV: among the GUs that no UAV in sight is closer to, head for the one with the lowest
  average throughput plus a distance term (the Jain index of eq. (8) rewards lifting the
  worst GU; the distance term keeps it from crossing the map for a small gain). GUs out of
  sight count too, where the UAV remembers them: at their last-seen position, with the
  average they would have now had nobody served them since. Early in the episode a UAV
  explores instead, while the GUs it has never seen outnumber the UAVs it has never met by
  `EXPLORE_MARGIN`: each UAV it has not met may be serving one of them, any more are likely
  unserved. Exploring, and searching when it has no GU to serve, means heading for the
  nearest spot it has not yet sensed (without one: the last move, turning clockwise at the
  area's edge). Moves go along the axis of the larger offset.
- GU: request the nearest visible UAV at full power; with no UAV in sight, keep the last
  association (UAV 1 at the start).
`marl.teacher` plays it as a policy and a demonstrator; `UplinkEnv(obs_advice=True)` appends
its suggestion to each agent's observation.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from env.physics import DIRECTIONS
from env.scenario import Scenario
from env.schemes import Scheme

# Weight of (distance / sense range)^2 against the normalized average throughput. On the paper
# scenario (`python -m marl.evaluate --local-rule --episodes 100 --seed 1000`), with the
# stateless first version of this rule, 0.2 gave 172.5 Gbit, 0 gave 167.1 and 0.6 gave 166.8;
# with memory, on layouts 3000-3299 (below), 0.1 gave 188.9 against 0.2's 187.2.
DISTANCE_WEIGHT = 0.2
# Exploration: while unseen GUs - unmet UAVs >= EXPLORE_MARGIN, during the first EXPLORE_SLOTS
# slots. Chosen on layouts 3000-3299 (`--local-rule --episodes 300 --seed 3000`): margin 2 and
# 25 slots gave 187.2 Gbit (27 episodes with a GU unserved); 15 slots 189.4 but 43 unserved;
# 35 slots 185.4; 50 slots 183.8; no exploration 182.8 (79 unserved); margin 1 182.8,
# margin 3 182.9. The stateless rule (no memory, straight-line search) gave 172.7.
EXPLORE_MARGIN = 2
EXPLORE_SLOTS = 25
# How far clear of another UAV's reachable spots a move must land, in units of l_min.
COLLISION_MARGIN = 2.0
# The map of sensed spots: cells per side (100 m cells on the paper's 2000 m area, one move).
COVER_CELLS = 20


def greedy_axis_move(dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
    """The direction index (0 +x, 1 +y, 2 -x, 3 -y) along the larger of |dx|, |dy|."""
    along_x = torch.where(dx >= 0, 0, 2)
    along_y = torch.where(dy >= 0, 1, 3)
    return torch.where(dx.abs() >= dy.abs(), along_x, along_y)


@dataclasses.dataclass
class UavMemory:
    """What each UAV remembers of its own observations; batch shape [...] (one row per UAV).
    Positions are in units of the area."""

    slots: torch.Tensor  # [...] observations seen so far
    known: torch.Tensor  # [..., M] bool: GU seen at least once
    position: torch.Tensor  # [..., M, 2] where it was seen
    average: torch.Tensor  # [..., M] its normalized average throughput at the last sight
    seen_at: torch.Tensor  # [..., M] the `slots` count at the last sight
    claimed: torch.Tensor  # [..., M] bool: at the last sight a visible UAV was closer to it
    met: torch.Tensor  # [..., U-1] bool: other UAV (cyclic slot of the observation) seen once
    covered: torch.Tensor  # [..., C] bool: map cell within sensing range of a past position


class LocalGreedyRule:
    """The rule for one scenario and scheme, on observation tensors of any batch shape."""

    def __init__(self, scenario: Scenario, scheme: Scheme, relative_scale: float) -> None:
        """relative_scale: metres per unit of the relative-position features."""
        s = scenario
        self.scheme = scheme
        self.u, self.m, self.levels = s.num_uavs, s.num_users, s.power_levels
        self.step = s.step_length / s.area  # one move in the units of the own-xy feature
        self.to_area = relative_scale / s.area  # relative features -> area units
        self.sense = s.sense_range / s.area
        self.too_close = COLLISION_MARGIN * s.min_distance / s.area
        centres = (torch.arange(COVER_CELLS, dtype=torch.float64) + 0.5) / COVER_CELLS
        self.cells = torch.cartesian_prod(centres, centres)  # [C, 2]
        # Where the relative xy of the other UAVs and of the GUs sit in a UAV's observation
        # (feature-major: all x, then all y), as [N, 2] indices that torch and numpy share.
        n, m = self.u - 1, self.m
        self._gu = 2 + 3 * n
        self._uav_xy = np.stack([2 + n + np.arange(n), 2 + 2 * n + np.arange(n)], -1)
        self._gu_xy = np.stack([self._gu + m + np.arange(m), self._gu + 2 * m + np.arange(m)], -1)

    def uav_fields(self, obs):
        """What the rule reads of UAV observations [..., D] (torch or numpy): own xy, the other
        UAVs' visibility and relative xy [..., U-1, 2], the GUs' visibility, relative xy
        [..., M, 2] (area units) and normalized averages."""
        n, m, g = self.u - 1, self.m, self._gu
        return (
            obs[..., 0:2],
            obs[..., 2 : 2 + n] > 0,
            obs[..., self._uav_xy] * self.to_area,
            obs[..., g : g + m] > 0,
            obs[..., self._gu_xy] * self.to_area,
            obs[..., g + 3 * m : g + 4 * m],
        )

    def user_fields(self, obs):
        """What the rule reads of GU observations [..., D] (torch or numpy): the last
        association (0 = none, else UAV index + 1), the UAVs' visibility and squared
        relative distances (feature units)."""
        u = self.u
        o = 2 + (u + 1) + 1
        squared = obs[..., o + u : o + 2 * u] ** 2 + obs[..., o + 2 * u : o + 3 * u] ** 2
        return obs[..., 2 : 3 + u].argmax(-1), obs[..., o : o + u] > 0, squared

    def initial_memory(
        self, shape: tuple[int, ...], device: torch.device | str = "cpu", dtype=torch.float32
    ) -> UavMemory:
        """An empty memory for UAVs of batch shape `shape` (e.g. [B, U])."""
        n, m, c = self.u - 1, self.m, len(self.cells)
        opts = {"device": device, "dtype": dtype}
        flags = {"device": device, "dtype": torch.bool}
        return UavMemory(
            slots=torch.zeros(shape, **opts),
            known=torch.zeros(*shape, m, **flags),
            position=torch.zeros(*shape, m, 2, **opts),
            average=torch.zeros(*shape, m, **opts),
            seen_at=torch.zeros(*shape, m, **opts),
            claimed=torch.zeros(*shape, m, **flags),
            met=torch.zeros(*shape, n, **flags),
            covered=torch.zeros(*shape, c, **flags),
        )

    def uav_actions(
        self, obs: torch.Tensor, last_move: torch.Tensor, memory: UavMemory
    ) -> tuple[torch.Tensor, UavMemory]:
        """obs [..., D], last moves [...] (-1 = none) and the memory of the slots before ->
        (directions [...], the memory with this observation taken in)."""
        m, n = self.m, self.u - 1
        own, uav_vis, uav_rel, gu_vis, gu_rel, gu_avg = self.uav_fields(obs)
        # A GU is left to another UAV when a UAV in sight is strictly closer to it.
        own_sq = (gu_rel**2).sum(-1)  # [..., M]
        other_sq = ((gu_rel.unsqueeze(-3) - uav_rel.unsqueeze(-2)) ** 2).sum(-1)  # [...,U-1,M]
        claimed = (uav_vis.unsqueeze(-1) & (other_sq < own_sq.unsqueeze(-2))).any(-2)

        cells = self.cells.to(obs.device, obs.dtype)
        cell_sq = ((cells - own.unsqueeze(-2)) ** 2).sum(-1)  # [..., C]
        slots = memory.slots + 1
        mem = UavMemory(
            slots=slots,
            known=memory.known | gu_vis,
            position=torch.where(gu_vis.unsqueeze(-1), own.unsqueeze(-2) + gu_rel, memory.position),
            average=torch.where(gu_vis, gu_avg, memory.average),
            seen_at=torch.where(gu_vis, slots.unsqueeze(-1), memory.seen_at),
            claimed=torch.where(gu_vis, claimed, memory.claimed),
            met=memory.met | uav_vis,
            covered=memory.covered | (cell_sq <= self.sense**2),
        )

        # Lowest average first, nearer GUs preferred among similar averages; a remembered GU
        # at the average it would have, unserved since (the average falls as 1/t).
        remembered = mem.known & ~gu_vis & ~mem.claimed
        predicted = mem.average * mem.seen_at / mem.slots.unsqueeze(-1)
        offset = mem.position - own.unsqueeze(-2)
        score = torch.where(gu_vis, gu_avg, predicted)
        score = score + DISTANCE_WEIGHT * (offset**2).sum(-1) / self.sense**2
        candidate = (gu_vis & ~claimed) | remembered
        target = score.masked_fill(~candidate, torch.inf).argmin(-1, keepdim=True)
        offset = torch.gather(offset, -2, target.unsqueeze(-1).expand(*target.shape, 2))
        chase = greedy_axis_move(offset[..., 0, 0], offset[..., 0, 1])

        unsensed = ~mem.covered
        spot = cells[cell_sq.masked_fill(~unsensed, torch.inf).argmin(-1)] - own
        explore = greedy_axis_move(spot[..., 0], spot[..., 1])
        search = torch.where(unsensed.any(-1), explore, self.straight_search(own, last_move))
        unseen = m - mem.known.sum(-1)
        unmet = n - mem.met.sum(-1)
        exploring = (unseen - unmet >= EXPLORE_MARGIN) & (mem.slots <= EXPLORE_SLOTS)
        exploring &= unsensed.any(-1)
        action = torch.where(exploring, explore, torch.where(candidate.any(-1), chase, search))
        return self.avoid_collisions(own, uav_rel, uav_vis, action), mem

    def avoid_collisions(
        self,
        own: torch.Tensor,
        uav_rel: torch.Tensor,
        uav_vis: torch.Tensor,
        action: torch.Tensor,
    ) -> torch.Tensor:
        """Turn `action` anticlockwise, a quarter at a time, to the first move that lands clear
        (by `COLLISION_MARGIN` x l_min) of every spot a visible UAV can reach in the slot (a
        move or staying put); with none clear, keep it. Moves from unaligned starts rarely
        land that close, but two UAVs serving neighbouring GUs did (on layout 5041)."""
        steps = self.moves(own)  # the four moves and staying put
        mine = (own.unsqueeze(-2) + steps[:4]).clamp(0.0, 1.0)  # [..., 4, 2]
        others = (own.unsqueeze(-2) + uav_rel).unsqueeze(-2)  # [..., U-1, 1, 2]
        reach = (others + steps).clamp(0.0, 1.0)  # [..., U-1, 5, 2]
        gap_sq = ((mine[..., :, None, None, :] - reach.unsqueeze(-4)) ** 2).sum(-1)
        unsafe = (gap_sq < self.too_close**2) & uav_vis[..., None, :, None]  # [..., 4, U-1, 5]
        unsafe = unsafe.flatten(-2).any(-1)  # [..., 4]
        turns = torch.arange(4, device=own.device)
        order = (action.unsqueeze(-1) + turns) % 4
        clear = ~torch.gather(unsafe, -1, order)
        first = clear.to(torch.uint8).argmax(-1, keepdim=True)  # 0 (keep) when none is clear
        return torch.gather(order, -1, first).squeeze(-1)

    def moves(self, like: torch.Tensor) -> torch.Tensor:
        """`physics.DIRECTIONS` (0 +x, 1 +y, 2 -x, 3 -y, 4 staying put) in area units, [5, 2]."""
        return torch.tensor(DIRECTIONS, dtype=like.dtype, device=like.device) * self.step

    def straight_search(self, own: torch.Tensor, last_move: torch.Tensor) -> torch.Tensor:
        """Repeat the last move (the first towards the area's centre), turning clockwise at
        the area's edge."""
        towards_centre = greedy_axis_move(0.5 - own[..., 0], 0.5 - own[..., 1])
        last_move = last_move.to(own.device)
        heading = torch.where(last_move < 0, towards_centre, last_move)
        ahead = own + self.moves(own)[heading]
        leaving = ((ahead < 0) | (ahead > 1)).any(-1)
        return torch.where(leaving, (heading + 3) % 4, heading)

    def user_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """obs [..., D] -> GU actions [...] in the scheme's action layout."""
        b = self.levels
        last, vis, sq = self.user_fields(obs)
        nearest = sq.masked_fill(~vis, torch.inf).argmin(-1) + 1
        kept = torch.where(last > 0, last, torch.ones_like(last))
        association = torch.where(vis.any(-1), nearest, kept)
        if self.scheme is Scheme.TAPC:
            return association * b + (b - 1)
        if self.scheme is Scheme.TPC:
            return torch.full_like(association, b - 1)
        return association  # FDMA-TAC
