"""A certified upper bound on Gamma_f for a scenario (shared spectrum), interference included.

Gamma_f = sum_t eta_t sum_m gamma_t^m tau with eta_t <= 1 (Jain's index), so
Gamma_f <= tau sum_t S_t with S_t any upper bound on the slot's sum rate. In slot t the served
pairs form a matching (docs/model.md item 3): a set S of at most U GUs, GU m served by UAV u(m)
at horizontal distance d_m >= d_min(t, m) = max(0, min_u |q_u^0 - w_m| - t V tau) (UAV u flies at
most V tau per slot from its start q_u^0), with powers p in [0, Pmax]^S. Two bounds on S_t:

1. *Interference-free*: interference only lowers an SINR and p <= Pmax, so each served pair
   (u, m) has gamma <= B log2(1 + Pmax g(d_min(u, m)) / N); the maximum-weight matching of
   these (Hungarian algorithm) bounds S_t.
2. *With interference*: the interference at UAV u(m) comes from the other served GUs m', and
   |q_u(m) - w_m'| <= d_m + D_mm' (triangle inequality, D the GU-GU distance), so
   g(|q_u(m) - w_m'|) >= g(d_m + D_mm') and
       gamma_m <= B log2(1 + p_m g(d_m) / (N + sum_{m' in S, m' != m} p_m' g(d_m + D_mm'))).
   Over a box of powers [lo, hi] this is at most the value with p_m = hi_m and p_m' = lo_m';
   over an interval [a, b] of d_m at most the value with g(a) above and g(b + D) below. The
   terms then separate by GU, so the bound of (S, box) is the sum over m of each term's
   maximum over the intervals covering [0, inf); the maximum over every box of a partition
   of [0, Pmax]^S and over every S bounds S_t in every slot. The partition is refined by
   branch and bound (`_Leaves`): the boxes of largest bound are cut in two, which never
   raises a bound, until the largest is within `GAP_TOLERANCE` of a plan's value (UAVs over
   their GUs) or `REFINE_ROUNDS` rounds are spent. Without it a box [0, hi] pays no
   interference at all for its GUs, and a few low-power GUs served without interference
   make the bound (216.6 Mbit/s a slot on paper seed 0 against 194.5 refined, the plans 191).

The bound is tau sum_t min(bound 1, bound 2), bound 2 with d_min(t, m) > 0 in the slots
before the UAVs can reach every GU (`reach_distances`) where sets are bounded whole. It holds
for every feasible plan of the scenario, MARL or solver, whatever its association. The second
bound starts from `POWER_BOXES`^|S| boxes per set of at most q GUs, q the largest size within
`MAX_BOXES` (set, box) pairs; a larger served set is bounded through its q-subsets
(`interference_slot_bound`), and where not even pairs fit the interference-free bound alone
is used (the result says which). Where every set is bounded whole, `solvers.fairness_bound`
bounds Gamma_f below that total by keeping Jain's index (`_jain_kept`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable

import numpy as np
from scipy.optimize import linear_sum_assignment, linprog

from env import Scenario, physics
from env.plan import Metrics
from solvers.fairness_bound import (
    MAX_USERS,
    fairness_weighted_bound,
    hover_rates,
    jain_profile,
    subset_bounds,
    weight_cuts,
)

POWER_BOXES = 12  # initial intervals per GU power in [0, Pmax] (`power_edges`)
BOX_RATIO = math.sqrt(2.0)  # hi / lo of every initial box but the lowest
POWER_FLOOR = 1e-4  # share of Pmax below which a box's width stops counting (`_split`)
NEAR_RANGE, NEAR_STEP = 300.0, 5.0  # m: the fine intervals of d_m - d_min (`distance_edges`)
FAR_INTERVALS = 20  # geometric intervals from NEAR_RANGE to area * sqrt(2), then [.., inf)
REFINE_ROUNDS = 200  # rounds of cutting the boxes of largest bound (`_refined`)
# Each set of GUs alone (`_jain_kept`) is refined until its bound falls by less than
# STALL_SHARE of itself in FAIR_PATIENCE rounds: the sets are many, and small ones stall early.
FAIR_PATIENCE, STALL_SHARE = 5, 1e-3
REACH_ROUNDS, REACH_BOXES = 10, 6  # the same, in each slot before the UAVs reach every GU
REACH_LEAVES = 100_000  # initial leaves at most for those slots' bounds
MAX_TABLE = 5_000_000  # floats of one set size's interference table (`whole_set_boxes`)
PROGRESS_SECONDS = 5.0  # at most this long between progress lines
LEAVES_PER_ROUND = 2048  # cuts a round at least (`_refined`)
CUT_SHARE = 64  # or 1 / this of the initial leaves where more: a round's upkeep grows with them
MAX_CUTS = 3_600_000  # cuts in all at most (about 40 s at u5m10 on this project's machine)
GAP_TOLERANCE = 1e-3  # stop cutting once the bound is this close to the best plan found
MAX_BOXES = 1_000_000  # (set, box) pairs per slot at most for the interference bound
MAX_LARGER_SETS = 200_000  # served sets larger than q bounded one by one at most (`_larger_sets`)
CHUNK = 1_000_000  # (set, box, interval) triples evaluated at once (memory, not results)


class _Reporter:
    """Progress lines at most every `PROGRESS_SECONDS` (and the last one always), each with
    the seconds since the bound began; silent without a `progress` callable."""

    def __init__(self, progress: Callable[[str], None] | None) -> None:
        self.progress, self.start = progress, time.perf_counter()
        self.last = self.start

    def __call__(self, message: str, force: bool = False) -> None:
        now = time.perf_counter()
        if self.progress and (force or now - self.last >= PROGRESS_SECONDS):
            self.progress(f"bound: {message} ({now - self.start:.1f} s)")
            self.last = now


@dataclasses.dataclass(frozen=True)
class Bound:
    gbit: float  # on Gamma_f
    # "interference" (both bounds, per slot the smaller), "interference, sets of q" (bound 2
    # from served sets of at most q GUs, `interference_slot_bound`), "interference-free"
    # (bound 1 alone) or "fdma" (bound 1 on the UAVs' own bands); ", Jain kept" where
    # `solvers.fairness_bound` took the bound on Gamma_f below the total's
    kind: str
    total_gbit: float  # on the total throughput


def _snr_gain(scenario: Scenario, d: np.ndarray) -> np.ndarray:
    """Pmax g(d) / N for horizontal distances d."""
    gain = physics.path_gain(np.asarray(d, dtype=float) ** 2, scenario.height, scenario.rho0)
    return scenario.p_max * gain / scenario.noise_power


def interference_free_slot_bounds(scenario: Scenario, spectrum: str = "shared") -> np.ndarray:
    """Bound 1 for every slot [T], in bit/s. Under FDMA (FDMA-TAC) each UAV owns the band
    B/U with noise N/U and no interference, so a pair's rate is (B/U) log2(1 + U SNR): the
    same matching argument, exact about interference rather than a relaxation of it."""
    uav_start, users = scenario.layout()
    dist = np.linalg.norm(uav_start[:, None, :] - users[None, :, :], axis=-1)  # [U,M]
    share = scenario.num_uavs if spectrum == "fdma" else 1
    out = np.zeros(scenario.horizon)
    for t in range(1, scenario.horizon + 1):
        d_min = np.maximum(0.0, dist - t * scenario.step_length)
        snr = share * _snr_gain(scenario, d_min)
        rate = scenario.bandwidth / share * np.log2(1.0 + snr)
        rows, cols = linear_sum_assignment(rate, maximize=True)
        out[t - 1] = rate[rows, cols].sum()
    return out


def power_edges(boxes: int = POWER_BOXES) -> np.ndarray:
    """Box edges of one GU's power as shares of Pmax: 0, then a geometric ladder up to 1 of
    `boxes` boxes. Geometric boxes keep hi/lo the same (`BOX_RATIO` for the initial 12) in
    every box but the lowest, so paying the interference at the box's bottom and the signal
    at its top loses about as much in each."""
    if boxes == 1:
        return np.array([0.0, 1.0])
    ratio = BOX_RATIO ** ((POWER_BOXES - 1) / (boxes - 1))  # the lowest box's top kept
    return np.concatenate([[0.0], ratio ** -np.arange(boxes - 1, -1, -1.0)])


def distance_edges(scenario: Scenario) -> np.ndarray:
    """Edges of the intervals of d_m - d_min (m): `NEAR_STEP` apart up to `NEAR_RANGE`, where
    the interference a UAV over its GU receives changes fastest with the bound's slack (an
    interferer's distance is taken at the interval's end), then geometric to area sqrt(2);
    beyond, the tail."""
    far = math.sqrt(2) * scenario.area
    near = np.arange(0.0, min(NEAR_RANGE, far), NEAR_STEP)
    start = near[-1] + NEAR_STEP
    rest = np.geomspace(start, far, FAR_INTERVALS) if start < far else np.array([start])
    return np.concatenate([near, rest])


def _leaf_bounds(near, far, tail, weight, set_id, lo, hi) -> np.ndarray:
    """Bound 2 of each leaf (a set `set_id` [L] and its power box [lo, hi] [L, s]), in
    bit/s/Hz: per GU the maximum over the distance intervals of log2(1 + SINR) with its own
    power at hi and the others' at lo, summed over the set's GUs with their `weight` [n, s].
    Leaves are taken a set at a time, so that the set's tables are read in place rather than
    copied per leaf."""
    out = np.zeros(len(set_id))
    order = np.argsort(set_id, kind="stable")
    starts = np.flatnonzero(np.diff(set_id[order], prepend=-1))
    step = max(1, CHUNK // (lo.shape[1] * near.shape[-1]))
    for begin, end in zip(starts, [*starts[1:], len(order)], strict=True):
        n = set_id[order[begin]]
        for k in range(begin, end, step):
            rows = order[k : min(k + step, end)]
            low, h = lo[rows], hi[rows]
            interference = np.einsum("lj,ijk->lik", low, far[n])  # [L, s, K]
            inner = (h[..., None] * near[n] / (1.0 + interference)).max(-1)  # [L, s]
            out[rows] = np.log2(1.0 + np.maximum(inner, h * tail[n])) @ weight[n]
    return out


def _hover_values(own, cross, weight, set_id, p) -> np.ndarray:
    """The sum rate (bit/s/Hz) with each GU of the set at power p [L, s] and a UAV right
    above it (d_m = 0, every interferer at its GU-GU distance): a plan's value where d_min = 0,
    so a lower bound on the best; the refinement reports how far the bound is above it."""
    interference = np.einsum("lj,lij->li", p, cross[set_id])
    return (np.log2(1.0 + p * own[set_id] / (1.0 + interference)) * weight[set_id]).sum(-1)


def _split(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each box [lo, hi] [L, s] cut in two across its widest power, widths measured as
    log((hi + FLOOR) / (lo + FLOOR)) and cut at that log's middle: (the lower child's hi, the
    upper child's lo), the children's other edges the parent's."""
    width = np.log((hi + POWER_FLOOR) / (lo + POWER_FLOOR))
    dim = width.argmax(-1)
    rows = np.arange(len(lo))
    cut = np.sqrt((lo[rows, dim] + POWER_FLOOR) * (hi[rows, dim] + POWER_FLOOR)) - POWER_FLOOR
    lower_hi, upper_lo = hi.copy(), lo.copy()
    lower_hi[rows, dim], upper_lo[rows, dim] = cut, cut
    return lower_hi, upper_lo


class _Leaves:
    """The power boxes of every set of one size: each set's `POWER_BOXES`^s boxes first, then
    the boxes of largest bound cut in two, round after round (`refine`). Cutting a box never
    raises a bound (its children's powers lie inside it), so every set's bound, the maximum over
    its leaves, only falls, and stays a bound: the leaves always partition [0, 1]^s. A leaf
    whose bound is below a plan's value (`prune`) is set aside with its bound kept in
    `discarded`, so that it is never cut again but still counts in every maximum."""

    def __init__(
        self,
        scenario: Scenario,
        d_min: np.ndarray,
        pair: np.ndarray,
        sets,
        boxes: int,
        weights: np.ndarray | None = None,
    ) -> None:
        n, s = sets.shape
        self.sets = sets
        self.weight = np.ones(sets.shape) if weights is None else weights[sets]  # [n, s]
        edges = d_min[sets, None] + distance_edges(scenario)  # [n, s, K + 1]
        self.near = _snr_gain(scenario, edges[..., :-1])  # own signal at each interval's start
        self.tail = _snr_gain(scenario, edges[..., -1])  # beyond the last interval
        # far[:, i, j]: GU j's interference at i's UAV at each interval's end; none from i.
        between = pair[sets[:, :, None], sets[:, None, :]]  # [n, s, s]
        self.far = _snr_gain(scenario, edges[:, :, None, 1:] + between[..., None])
        self.far[:, np.arange(s), np.arange(s)] = 0.0
        self.own = _snr_gain(scenario, d_min[sets])
        self.cross = _snr_gain(scenario, between)
        self.cross[:, np.arange(s), np.arange(s)] = 0.0
        self.hover = bool((d_min == 0).all())
        ladder = power_edges(boxes)
        cells = np.array(list(itertools.product(range(boxes), repeat=s)))  # [boxes^s, s]
        self.set_id = np.repeat(np.arange(n), len(cells))
        self.lo = np.tile(ladder[cells], (n, 1))
        self.hi = np.tile(ladder[cells + 1], (n, 1))
        self.discarded, self.pruned_at = np.zeros(n), 0.0
        every = np.arange(len(self.set_id))
        self.value, self.best_plan = self._bounds(every), self._plans(every)

    def _bounds(self, rows: np.ndarray) -> np.ndarray:
        return _leaf_bounds(
            self.near,
            self.far,
            self.tail,
            self.weight,
            self.set_id[rows],
            self.lo[rows],
            self.hi[rows],
        )

    def _plans(self, rows: np.ndarray) -> float:
        if not self.hover or len(rows) == 0:
            return 0.0
        p = self.hi[rows]
        return float(_hover_values(self.own, self.cross, self.weight, self.set_id[rows], p).max())

    def top(self) -> float:
        return float(max(self.value.max(initial=0.0), self.discarded.max()))

    def refine(self, count: int) -> None:
        """Cut the `count` leaves of largest bound in two: the lower child takes its parent's
        row, the upper child is appended."""
        count = min(count, len(self.value))
        rows = np.argpartition(self.value, -count)[-count:]
        lower_hi, upper_lo = _split(self.lo[rows], self.hi[rows])
        old = len(self.set_id)
        self.set_id = np.concatenate([self.set_id, self.set_id[rows]])
        self.lo = np.concatenate([self.lo, upper_lo])
        self.hi = np.concatenate([self.hi, self.hi[rows]])
        self.hi[rows] = lower_hi
        changed = np.concatenate([rows, np.arange(old, len(self.set_id))])
        self.value = np.concatenate([self.value, np.zeros(count)])
        self.value[changed] = self._bounds(changed)
        self.best_plan = max(self.best_plan, self._plans(changed))

    def prune(self, plan: float) -> None:
        """Set aside the leaves whose bound is below `plan`, a plan's value: the best lies
        in a leaf of bound at least that, so they cannot hold the maximum. Only when the plan
        has risen since the last time (leaves left below it are never cut again anyway)."""
        if plan <= self.pruned_at:
            return
        self.pruned_at = plan
        out = self.value < plan
        if out.any():
            np.maximum.at(self.discarded, self.set_id[out], self.value[out])
            keep = ~out
            self.set_id, self.lo, self.hi = self.set_id[keep], self.lo[keep], self.hi[keep]
            self.value = self.value[keep]

    def set_values(self) -> np.ndarray:
        """Each set's bound: the maximum over its leaves [n], in bit/s/Hz."""
        out = self.discarded.copy()
        np.maximum.at(out, self.set_id, self.value)
        return out


def _refined(
    groups: list[_Leaves], rounds: int, report: _Reporter, unit: float, patience: int | None
) -> None:
    """Spend up to `rounds` rounds of cuts, each on the group (set size) whose largest bound
    is largest, pruning by the best plan found (`_hover_values`) and stopping once the
    largest bound is within `GAP_TOLERANCE` of it or `MAX_CUTS` are spent. A round cuts
    `LEAVES_PER_ROUND` leaves, or 1 / `CUT_SHARE` of the initial ones where that is more: a
    round's sorting and bookkeeping grow with the leaves, so many leaves need many cuts a
    round to refine as far. With `patience`, also stop once the largest bound fell by less
    than `STALL_SHARE` of itself over that many rounds. `unit` turns bit/s/Hz into the
    reported Mbit/s."""
    cuts = max(LEAVES_PER_ROUND, sum(len(g.value) for g in groups) // CUT_SHARE)
    rounds = min(rounds, max(1, MAX_CUTS // cuts))
    tops = [max(g.top() for g in groups)]
    for done in range(rounds):
        plan = max(g.best_plan for g in groups)
        for g in groups:
            g.prune(plan)
        group = max(groups, key=_Leaves.top)
        if len(group.value) == 0 or group.top() <= plan * (1.0 + GAP_TOLERANCE):
            return
        group.refine(cuts)
        tops.append(max(g.top() for g in groups))
        report(f"round {done + 1}: a slot at most {tops[-1] * unit:.1f} Mbit/s")
        if patience and len(tops) > patience and tops[-1] > tops[-1 - patience] * (1 - STALL_SHARE):
            return


def _all_set_leaves(
    scenario: Scenario,
    pair: np.ndarray,
    d_min: np.ndarray,
    size: int,
    boxes: int,
    weights: np.ndarray | None = None,
) -> _Leaves:
    """The leaves (`_Leaves`) of every set of `size` GUs, from `boxes` boxes per power."""
    sets = np.array(list(itertools.combinations(range(scenario.num_users), size)), np.int64)
    return _Leaves(scenario, d_min, pair, sets, boxes, weights)


def subset_size(scenario: Scenario) -> int:
    """q: the largest served-set size whose sets (with all smaller ones) are enumerated whole
    within `MAX_BOXES` (set, box) pairs; 0 when not even single GUs fit."""
    u, m = scenario.num_uavs, scenario.num_users
    q, pairs = 0, 0
    for k in range(1, min(u, m) + 1):
        pairs += math.comb(m, k) * POWER_BOXES**k
        if pairs > MAX_BOXES:
            break
        q = k
    return q


def reach_distances(scenario: Scenario, t: int) -> np.ndarray:
    """d_min(t, m) [M]: how far slot t's nearest UAV must still be from GU m, each UAV having
    flown at most t V tau from its start."""
    uav_start, users = scenario.layout()
    dist = np.linalg.norm(uav_start[:, None, :] - users[None, :, :], axis=-1)  # [U, M]
    return np.maximum(0.0, dist.min(0) - t * scenario.step_length)


def whole_set_boxes(scenario: Scenario, boxes: int = POWER_BOXES) -> list[int] | None:
    """Initial boxes per power for the sets of each size k = 1..min(U, M) when every served
    set is bounded whole: the most, up to `boxes`, with C(M, k) b^k within `MAX_BOXES` leaves
    (the refinement cuts further where it matters); None when a size's sets alone exceed
    `MAX_BOXES` or their interference tables `MAX_TABLE` floats."""
    u, m = scenario.num_uavs, scenario.num_users
    intervals = len(distance_edges(scenario)) - 1
    out = []
    for k in range(1, min(u, m) + 1):
        n = math.comb(m, k)
        if n > MAX_BOXES or n * k * k * intervals > MAX_TABLE:
            return None
        b = boxes
        while b > 1 and n * b**k > MAX_BOXES:
            b -= 1
        out.append(b)
    return out


def interference_slot_bound(
    scenario: Scenario,
    rounds: int | None = None,
    d_min: np.ndarray | None = None,
    boxes: int = POWER_BOXES,
    report: _Reporter | None = None,
    patience: int | None = None,
    weights: np.ndarray | None = None,
) -> tuple[float, int] | None:
    """(bound 2 in bit/s, q) with every GU's serving UAV at least d_min [M] away (default 0,
    which holds in every slot: a positive d_min only removes positions; `certified_bound`
    uses `reach_distances` in the slots before the UAVs can reach every GU). q = min(U, M)
    where every served set is bounded whole (`whole_set_boxes`), else q = `subset_size`, or
    None when q < 2. `patience`: stop refining once the bound stalls (`_refined`). `weights`
    [M] >= 0 (where every set is bounded whole): the bound on sum_m weights_m gamma_m instead
    of the sum rate, each GU's term weighted (`solvers.fairness_bound`, (W)).

    Sets of at most q GUs are bounded whole (`_Leaves`). A larger served set S, |S| = k,
    is bounded by its q-subsets: removing interferers only raises a rate, so for every
    q-subset Q of S the rates in S satisfy sum_{m in Q} r_m <= P(Q), Q's own set bound. Each
    m of S lies in c = C(k-1, q-1) of them, so c sum_{m in S} r_m <= sum_{Q in S} P(Q)
    = (1/q) sum_{m in S} sum_{Q in S, Q contains m} P(Q) <= (1/q) sum_{m in S} top_c(m),
    with top_c(m) the sum of the c largest P(Q) over all q-subsets Q containing m; and that
    is at most (1/q) times the sum of the k largest top_c(m); where the larger sets are few
    enough, each is bounded by a linear program over its own subsets instead (`_larger_sets`,
    never above that). With q = min(U, M) every set is bounded whole, the bound of the module
    docstring."""
    u, m = scenario.num_uavs, scenario.num_users
    largest, per_size = min(u, m), whole_set_boxes(scenario, boxes)
    q = largest if per_size is not None else subset_size(scenario)
    if q < 2:
        return None
    if weights is not None and q < largest:
        raise ValueError("weighted slot bounds need every served set bounded whole")
    per_size = per_size or [boxes] * q
    _, users = scenario.layout()
    pair = np.linalg.norm(users[:, None, :] - users[None, :, :], axis=-1)  # [M,M]
    d_min = np.zeros(m) if d_min is None else d_min
    report = report or _Reporter(None)
    groups = []
    for k, b in enumerate(per_size[:q], 1):
        groups.append(_all_set_leaves(scenario, pair, d_min, k, b, weights))
        report(f"sets of {k} GUs from {b} boxes a power: {len(groups[-1].value):,} leaves")
    rounds = REFINE_ROUNDS if rounds is None else rounds
    _refined(groups, rounds, report, scenario.bandwidth / 1e6, patience)
    best = max(g.top() for g in groups)
    if q == largest:
        return best * scenario.bandwidth, q
    bounds = [(g.sets, g.set_values()) for g in groups]  # (sets, P) of 1 .. q GUs
    if sum(math.comb(m, k) for k in range(q + 1, largest + 1)) <= MAX_LARGER_SETS:
        unit = scenario.bandwidth / 1e6
        return _larger_sets(bounds, m, largest, best, report, unit) * scenario.bandwidth, q
    subsets, values = bounds[-1]  # the q-subsets
    ranked = [np.sort(values[(subsets == g).any(-1)])[::-1] for g in range(m)]
    for k in range(q + 1, largest + 1):
        c = math.comb(k - 1, q - 1)
        top = np.sort([r[:c].sum() for r in ranked])[::-1]
        best = max(best, float(top[:k].sum()) / q / c)
    return best * scenario.bandwidth, q


def _larger_sets(
    bounds: list[tuple[np.ndarray, np.ndarray]],
    m: int,
    largest: int,
    floor: float,
    report: _Reporter,
    unit: float,
) -> float:
    """The largest sum of rates over the served sets S of q < |S| <= `largest` GUs, and
    `floor` (that of the smaller sets), in bit/s/Hz, from the bounds P(Q) of the sets Q of at
    most q GUs (`bounds[k - 1]`: the sets of k GUs [n, k] and their P [n]).

    In a slot serving S, removing interferers only raises a rate, so the rates r on S satisfy
    sum_{m in Q} r_m <= P(Q) for every Q in S of at most q GUs: the linear program
    LP(S) = max {1^T y : y >= 0, sum_{m in Q} y_m <= P(Q)} bounds the slot's sum rate. By
    duality LP(S) <= sum_Q lambda_Q P(Q) for any lambda >= 0 covering every m of S
    (sum_{Q contains m} lambda_Q >= 1): the certificate evaluated here from HiGHS's
    multipliers, scaled until they cover exactly, so its tolerance never enters. lambda =
    1 / C(|S| - 1, q - 1) on the q-subsets covers S; its value, sum_{Q in S} P(Q) / C(..),
    bounds LP(S) from above, so the sets are taken by that value, largest first, and the rest
    skipped once it falls below the largest certificate found. Each set's value is at most
    its subset average, and that at most `interference_slot_bound`'s top_c bound for its size
    (sum_{Q in S} P(Q) <= (1/q) sum_{m in S} top_c(m)), so this is never above that bound.
    `unit` turns bit/s/Hz into the reported Mbit/s."""
    q = len(bounds)
    value = {}
    for sets, values in bounds:
        value.update(zip(map(tuple, sets.tolist()), values.tolist(), strict=True))
    dense = np.zeros((m,) * q)
    dense[tuple(bounds[-1][0].T)] = bounds[-1][1]
    averages, served_sets, sizes = [], [], []
    for k in range(q + 1, largest + 1):
        served = np.array(list(itertools.combinations(range(m), k)))
        within = served[:, np.array(list(itertools.combinations(range(k), q)))]  # [n, C(k, q), q]
        averages.append(dense[tuple(np.moveaxis(within, -1, 0))].sum(-1) / math.comb(k - 1, q - 1))
        served_sets.extend(map(tuple, served.tolist()))
        sizes.extend([k] * len(served))
    averages = np.concatenate(averages)
    # The LP's rows are the same positions within every set of one size: made once per size.
    positions = {
        k: [c for size in range(1, q + 1) for c in itertools.combinations(range(k), size)]
        for k in range(q + 1, largest + 1)
    }
    covers = {
        k: np.array([[j in c for j in range(k)] for c in rows], float)  # [rows, k]
        for k, rows in positions.items()
    }
    best, solved = floor, 0
    for i in np.argsort(-averages):
        if averages[i] <= best:
            break
        served, cover = served_sets[i], covers[sizes[i]]
        limits = np.array([value[tuple(served[j] for j in c)] for c in positions[sizes[i]]])
        found = linprog(-np.ones(len(served)), A_ub=cover, b_ub=limits, method="highs")
        if found.status != 0:  # no certificate: the average's, which needs none
            best = max(best, float(averages[i]))
            continue
        lam = np.maximum(-found.ineqlin.marginals, 0.0)
        covered = float((cover.T @ lam).min())
        certified = float(lam @ limits) / covered if covered > 0 else math.inf
        best = max(best, min(certified, float(averages[i])))
        solved += 1
        report(f"sets above {q} GUs one by one: {solved} bounded, at most {best * unit:.1f} Mbit/s")
    return best


def _early_slots_bounded(scenario: Scenario) -> bool:
    """Whether the slots before the UAVs can reach every GU get bound 2 of their own: every
    set bounded whole from at most `REACH_LEAVES` leaves of `REACH_BOXES` boxes a power."""
    per_size = whole_set_boxes(scenario, REACH_BOXES)
    m = scenario.num_users
    return (
        per_size is not None
        and sum(math.comb(m, k) * b**k for k, b in enumerate(per_size, 1)) <= REACH_LEAVES
    )


def certified_bound(
    scenario: Scenario,
    spectrum: str = "shared",
    progress: Callable[[str], None] | None = None,
    certifies: Metrics | None = None,
) -> Bound:
    """tau sum_t min(bound 1, bound 2) in Gbit on the total throughput, and on Gamma_f that or
    `solvers.fairness_bound`'s where lower, with which bounds were used; under FDMA
    (`spectrum="fdma"`) bound 1 on the UAVs' own bands, which has no interference to bound.
    `progress` gets a line at most every `PROGRESS_SECONDS` and one when done. `certifies`, a
    plan's metrics, are checked to lie below the bounds (Gamma_f and the total): a bound under
    a plan the toolkit found is wrong, and raises rather than being reported."""
    bound = _certified_bound(scenario, spectrum, _Reporter(progress))
    if certifies is not None:
        for name, value, plan in (
            ("Gamma_f", bound.gbit, certifies.fairness_weighted_gbit),
            ("total", bound.total_gbit, certifies.total_gbit),
        ):
            if value < plan * (1.0 - 1e-9):
                raise RuntimeError(
                    f"the certified bound ({bound.kind}) on the {name} is {value:.3f} Gbit, "
                    f"below the plan it certifies ({plan:.3f} Gbit): the bound is wrong"
                )
    return bound


def _certified_bound(scenario: Scenario, spectrum: str, report: _Reporter) -> Bound:
    if spectrum == "fdma":
        free = interference_free_slot_bounds(scenario, spectrum)
        total = float(free.sum()) * scenario.slot / 1e9
        return Bound(total, "fdma", total)
    free = interference_free_slot_bounds(scenario)
    with_interference = interference_slot_bound(scenario, report=report)
    if with_interference is None:
        total = float(free.sum()) * scenario.slot / 1e9
        return Bound(total, "interference-free", total)
    value, q = with_interference
    per_slot = np.minimum(free, value)
    whole = q == min(scenario.num_uavs, scenario.num_users)
    # Until the UAVs can reach every GU, bound 2 with each GU's nearest UAV still d_min(t)
    # away (refined less: these slots are few), where whole sets are few enough to be cheap.
    for t in range(1, scenario.horizon + 1 if _early_slots_bounded(scenario) else 1):
        d_min = reach_distances(scenario, t)
        if not d_min.any():
            break
        early, _ = interference_slot_bound(scenario, REACH_ROUNDS, d_min, REACH_BOXES)
        per_slot[t - 1] = min(per_slot[t - 1], early)
        report(f"slot {t}, before every GU is in reach: at most {early / 1e6:.1f} Mbit/s")
    kind = "interference" if whole else f"interference, sets of {q}"
    total = float(per_slot.sum()) * scenario.slot / 1e9
    bound = Bound(total, kind, total)
    if whole and scenario.num_users <= MAX_USERS:
        fair = _jain_kept(scenario, per_slot, value, report)
        if fair < total:
            bound = Bound(fair, kind + ", Jain kept", total)
    report(f"{bound.gbit:.1f} Gbit ({bound.kind})", force=True)
    return bound


def _jain_kept(scenario: Scenario, per_slot: np.ndarray, value: float, report: _Reporter) -> float:
    """`solvers.fairness_bound` in Gbit: Gamma_f with Jain's index kept, from the slot bound of
    every set of GUs alone (`value`, bit/s, that of all of them) and the slots' sum-rate bounds
    `per_slot` [T]."""
    users, everyone = scenario.layout()[1], tuple(range(scenario.num_users))
    counted = itertools.count(1)
    alone_rate = scenario.bandwidth * math.log2(1.0 + float(_snr_gain(scenario, 0.0)))

    def bound_of(group: tuple[int, ...]) -> float:
        sets = f"{next(counted)} of {2**scenario.num_users - 1}"
        report(f"sets of GUs bounded alone for Jain's index: {sets}")
        if group == everyone:
            return value / 1e6
        alone = scenario.replace(num_users=len(group), user_positions=users[list(group)].tolist())
        found = interference_slot_bound(alone, patience=FAIR_PATIENCE)
        # One GU (or one UAV): a UAV right above it, no interference.
        return (found[0] if found else alone_rate) / 1e6

    rows, values = subset_bounds(scenario.num_users, bound_of)
    # Weighted rows (W): the same slot bound, each GU's term weighted.
    pair = np.linalg.norm(users[:, None, :] - users[None, :, :], axis=-1)
    own, cross = float(_snr_gain(scenario, 0.0)), _snr_gain(scenario, pair)
    cuts = weight_cuts(hover_rates(own, cross, scenario.num_uavs))
    for k, weights in enumerate(cuts, 1):
        report(f"weighted rows for Jain's index: {k} of {len(cuts)}")
        found, _ = interference_slot_bound(scenario, patience=FAIR_PATIENCE, weights=weights)
        rows, values = np.vstack([rows, weights]), np.append(values, found / 1e6)
    lines = jain_profile(rows, values, value / 1e6)
    return fairness_weighted_bound(per_slot / 1e6, lines, scenario.num_users) * scenario.slot / 1e3


def upper_bound_gbit(
    scenario: Scenario,
    progress: Callable[[str], None] | None = None,
    certifies: Metrics | None = None,
) -> float:
    """The certified bound on Gamma_f in Gbit (`certified_bound`, `certifies` checked)."""
    return certified_bound(scenario, progress=progress, certifies=certifies).gbit
