"""The local rule: each agent's action from its own observations alone, written once in numpy.

It reads nothing but one agent's observation vector (the segments of `env.ObsLayout`) and, for
a UAV, what it remembers of its own past observations (`UavMemory`) and its last move, all of
which an agent has on board.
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

The rule is vectorized over any batch shape [...] (a batch of episodes and agents, or one
agent on board with shape []); torch callers hand it
`tensor.numpy()` views (`marl.execution.RuleActor`, `marl.inputs`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from env.observations import ObsLayout
from env.physics import DIRECTIONS
from env.scenario import Scenario
from env.schemes import Scheme

# Weight of (distance / sense range)^2 against the normalized average throughput: a near GU is
# worth more than a far one of the same service. The constants below were chosen on layouts
# 3000-3299 (docs/results.md, "The local rule's constants").
DISTANCE_WEIGHT = 0.2
# Exploration: while unseen GUs - unmet UAVs >= EXPLORE_MARGIN, during the first EXPLORE_SLOTS
# slots, a UAV searches the spots it has not sensed instead of serving what it sees: a GU
# nobody has found scores nothing, and Jain's index punishes that more than a late start.
EXPLORE_MARGIN = 2
EXPLORE_SLOTS = 25
# How far clear of another UAV's reachable spots a move must land, in units of l_min.
COLLISION_MARGIN = 2.0
# The map of sensed spots: cells per side (100 m cells on the paper's 2000 m area, one move).
COVER_CELLS = 20


def greedy_axis_move(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """The direction index (0 +x, 1 +y, 2 -x, 3 -y) along the larger of |dx|, |dy|."""
    along_x = np.where(dx >= 0, 0, 2)
    along_y = np.where(dy >= 0, 1, 3)
    return np.where(np.abs(dx) >= np.abs(dy), along_x, along_y)


def _pick(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """values[..., index[...], :]: the row of the last-but-one axis that `index` names."""
    chosen = np.take_along_axis(values, index[..., None, None], axis=-2)
    return chosen[..., 0, :]


@dataclasses.dataclass
class UavMemory:
    """What each UAV remembers of its own observations; batch shape [...] (one row per UAV).
    Positions are in units of the area."""

    slots: np.ndarray  # [...] observations seen so far
    known: np.ndarray  # [..., M] bool: GU seen at least once
    position: np.ndarray  # [..., M, 2] where it was seen
    average: np.ndarray  # [..., M] its normalized average throughput at the last sight
    seen_at: np.ndarray  # [..., M] the `slots` count at the last sight
    claimed: np.ndarray  # [..., M] bool: at the last sight a visible UAV was closer to it
    met: np.ndarray  # [..., U-1] bool: other UAV (cyclic slot of the observation) seen once
    covered: np.ndarray  # [..., C] bool: map cell within sensing range of a past position


class LocalRule:
    """The rule for one scenario and scheme, on observation arrays of any batch shape."""

    def __init__(self, scenario: Scenario, scheme: Scheme | str) -> None:
        s = scenario
        self.scheme = Scheme.parse(scheme)
        self.layout = ObsLayout.of(s)
        self.u, self.m, self.levels = s.num_uavs, s.num_users, s.power_levels
        self.dtype = np.float32  # the env's observations
        self.step = s.step_length / s.area  # one move in the units of the own-xy feature
        self.sense = s.sense_range / s.area
        self.too_close = COLLISION_MARGIN * s.min_distance / s.area
        centres = (np.arange(COVER_CELLS, dtype=np.float64) + 0.5) / COVER_CELLS
        cells = np.stack(np.meshgrid(centres, centres, indexing="ij"), -1).reshape(-1, 2)
        self.cells = cells.astype(self.dtype)  # [C, 2]
        self.moves = (np.array(DIRECTIONS) * self.step).astype(self.dtype)  # [5, 2]
        # The segments the rule reads, resolved once; relative xy as [N, 2] index arrays.
        uav, user = self.layout.uav, self.layout.user
        self._uav = {name: uav[name] for name in uav.names}
        self._user = {name: user[name] for name in user.names}
        self._uav_xy = self._pairs(uav["uav_dx"], uav["uav_dy"])
        self._gu_xy = self._pairs(uav["gu_dx"], uav["gu_dy"])

    @staticmethod
    def _pairs(xs: slice, ys: slice) -> np.ndarray:
        return np.stack([np.arange(xs.start, xs.stop), np.arange(ys.start, ys.stop)], -1)

    def uav_fields(self, obs: np.ndarray):
        """What the rule reads of UAV observations [..., D]: own xy, the other UAVs'
        visibility and relative xy [..., U-1, 2], the GUs' visibility, relative xy [..., M, 2]
        (area units) and normalized averages."""
        lay = self._uav
        return (
            obs[..., lay["own_xy"]],
            obs[..., lay["uav_visible"]] > 0,
            obs[..., self._uav_xy],
            obs[..., lay["gu_visible"]] > 0,
            obs[..., self._gu_xy],
            obs[..., lay["gu_average"]],
        )

    def initial_memory(self, shape: tuple[int, ...] = ()) -> UavMemory:
        """An empty memory for UAVs of batch shape `shape` (e.g. (B, U), or () for one)."""
        n, m, c, f = self.u - 1, self.m, len(self.cells), self.dtype
        return UavMemory(
            slots=np.zeros(shape, f),
            known=np.zeros((*shape, m), bool),
            position=np.zeros((*shape, m, 2), f),
            average=np.zeros((*shape, m), f),
            seen_at=np.zeros((*shape, m), f),
            claimed=np.zeros((*shape, m), bool),
            met=np.zeros((*shape, n), bool),
            covered=np.zeros((*shape, c), bool),
        )

    def uav_actions(
        self, obs: np.ndarray, last_move: np.ndarray, memory: UavMemory
    ) -> tuple[np.ndarray, UavMemory]:
        """obs [..., D], last moves [...] (-1 = none) and the memory of the slots before ->
        (directions [...], the memory with this observation taken in)."""
        m, n = self.m, self.u - 1
        own, uav_vis, uav_rel, gu_vis, gu_rel, gu_avg = self.uav_fields(obs)
        # A GU is left to another UAV when a UAV in sight is strictly closer to it.
        own_sq = (gu_rel**2).sum(-1)  # [..., M]
        other_sq = ((gu_rel[..., None, :, :] - uav_rel[..., :, None, :]) ** 2).sum(-1)
        claimed = (uav_vis[..., None] & (other_sq < own_sq[..., None, :])).any(-2)

        cell_sq = ((self.cells - own[..., None, :]) ** 2).sum(-1)  # [..., C]
        slots = memory.slots + self.dtype(1)
        mem = UavMemory(
            slots=slots,
            known=memory.known | gu_vis,
            position=np.where(gu_vis[..., None], own[..., None, :] + gu_rel, memory.position),
            average=np.where(gu_vis, gu_avg, memory.average),
            seen_at=np.where(gu_vis, slots[..., None], memory.seen_at),
            claimed=np.where(gu_vis, claimed, memory.claimed),
            met=memory.met | uav_vis,
            covered=memory.covered | (cell_sq <= self.dtype(self.sense**2)),
        )

        # Lowest average first, nearer GUs preferred among similar averages; a remembered GU
        # at the average it would have, unserved since (the average falls as 1/t).
        remembered = mem.known & ~gu_vis & ~mem.claimed
        predicted = mem.average * mem.seen_at / mem.slots[..., None]
        offset = mem.position - own[..., None, :]
        score = np.where(gu_vis, gu_avg, predicted)
        weight = self.dtype(DISTANCE_WEIGHT)
        score = score + weight * (offset**2).sum(-1) / self.dtype(self.sense**2)
        candidate = (gu_vis & ~claimed) | remembered
        target = np.where(candidate, score, np.inf).argmin(-1)
        offset = _pick(offset, target)
        chase = greedy_axis_move(offset[..., 0], offset[..., 1])

        unsensed = ~mem.covered
        spot = self.cells[np.where(unsensed, cell_sq, np.inf).argmin(-1)] - own
        explore = greedy_axis_move(spot[..., 0], spot[..., 1])
        search = explore
        if not unsensed.any(-1).all():  # a UAV that has sensed every spot
            search = np.where(unsensed.any(-1), explore, self.straight_search(own, last_move))
        unseen = m - mem.known.sum(-1)
        unmet = n - mem.met.sum(-1)
        exploring = (unseen - unmet >= EXPLORE_MARGIN) & (mem.slots <= EXPLORE_SLOTS)
        exploring &= unsensed.any(-1)
        action = np.where(exploring, explore, np.where(candidate.any(-1), chase, search))
        return self.avoid_collisions(own, uav_rel, uav_vis, action), mem

    def avoid_collisions(
        self, own: np.ndarray, uav_rel: np.ndarray, uav_vis: np.ndarray, action: np.ndarray
    ) -> np.ndarray:
        """Turn `action` anticlockwise, a quarter at a time, to the first move that lands clear
        (by `COLLISION_MARGIN` x l_min) of every spot a visible UAV can reach in the slot (a
        move or staying put); with none clear, keep it. Moves from unaligned starts rarely
        land that close, but two UAVs serving neighbouring GUs did (on layout 5041)."""
        if not uav_vis.any():
            return np.asarray(action)
        mine = np.clip(own[..., None, :] + self.moves[:4], 0.0, 1.0)  # [..., 4, 2]
        others = (own[..., None, :] + uav_rel)[..., None, :]  # [..., U-1, 1, 2]
        reach = np.clip(others + self.moves, 0.0, 1.0)  # [..., U-1, 5, 2]
        gap_sq = ((mine[..., :, None, None, :] - reach[..., None, :, :, :]) ** 2).sum(-1)
        close = gap_sq < self.dtype(self.too_close**2)
        unsafe = close & uav_vis[..., None, :, None]  # [..., 4, U-1, 5]
        unsafe = unsafe.reshape(*unsafe.shape[:-2], -1).any(-1)  # [..., 4]
        order = (np.asarray(action)[..., None] + np.arange(4)) % 4
        clear = ~np.take_along_axis(unsafe, order, axis=-1)
        first = clear.argmax(-1)  # 0 (keep) when none is clear
        return np.take_along_axis(order, first[..., None], axis=-1)[..., 0]

    def straight_search(self, own: np.ndarray, last_move: np.ndarray) -> np.ndarray:
        """Repeat the last move (the first towards the area's centre), turning clockwise at
        the area's edge."""
        towards_centre = greedy_axis_move(0.5 - own[..., 0], 0.5 - own[..., 1])
        heading = np.where(last_move < 0, towards_centre, last_move)
        ahead = own + self.moves[heading]
        leaving = ((ahead < 0) | (ahead > 1)).any(-1)
        return np.where(leaving, (heading + 3) % 4, heading)

    def user_actions(self, obs: np.ndarray) -> np.ndarray:
        """obs [..., D] -> GU actions [...] in the scheme's action layout."""
        b, lay = self.levels, self._user
        last = obs[..., lay["last_association"]].argmax(-1)  # 0 = none, else UAV index + 1
        vis = obs[..., lay["uav_visible"]] > 0
        sq = obs[..., lay["uav_dx"]] ** 2 + obs[..., lay["uav_dy"]] ** 2
        nearest = np.where(vis, sq, np.inf).argmin(-1) + 1
        kept = np.where(last > 0, last, 1)
        association = np.where(vis.any(-1), nearest, kept)
        if self.scheme is Scheme.TAPC:
            return association * b + (b - 1)
        if self.scheme is Scheme.TPC:
            return np.full_like(association, b - 1)
        if self.scheme is Scheme.FDMA_TAC:
            return association
        raise ValueError("the local rule has no GU action under TC (GUs are not agents there)")


class _RuleUav:
    """One UAV playing the rule on board: its memory and its last move are its own."""

    def __init__(self, rule: LocalRule) -> None:
        self.rule = rule
        self.reset()

    def reset(self) -> None:
        self.last_move = np.array(-1)
        self.memory = self.rule.initial_memory()

    def act(self, obs: np.ndarray, avail: np.ndarray, own: None) -> int:
        move, self.memory = self.rule.uav_actions(obs, self.last_move, self.memory)
        self.last_move = move
        return int(move)


class _RuleUser:
    """One GU playing the rule: it needs nothing but its observation."""

    def __init__(self, rule: LocalRule) -> None:
        self.rule = rule

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray, avail: np.ndarray, own: np.ndarray | None) -> int:
        return int(self.rule.user_actions(obs))


class LocalRulePolicy:
    """The rule through the distributed-policy interface (`policies.interface`): each agent
    on its own observation (and a UAV on its own memory); `sense_range` None observes with the
    scenario's."""

    def __init__(
        self, scenario: Scenario, scheme: Scheme | str = Scheme.TAPC, sense_range=None
    ) -> None:
        self.scheme = Scheme.parse(scheme).value
        self.sense_range = sense_range
        sensing = scenario if sense_range is None else scenario.replace(sense_range=sense_range)
        self.rule = LocalRule(sensing, self.scheme)

    def agent(self, kind: str, index: int):
        return _RuleUav(self.rule) if kind == "uav" else _RuleUser(self.rule)


def make(scenario: Scenario) -> LocalRulePolicy:
    """The factory `--policy policies.local_rule:make` (or `--policy rule`) names."""
    return LocalRulePolicy(scenario)
