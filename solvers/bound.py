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
   of [0, Pmax]^S and over every S bounds S_t in every slot.

The bound is tau sum_t min(bound 1, bound 2). It holds for every feasible plan of the
scenario, MARL or solver, whatever its association. The second bound enumerates the sets S of
at most q GUs and `POWER_BOXES`^|S| boxes per set, q the largest size within `MAX_BOXES`
(set, box) pairs; a larger served set is bounded through its q-subsets
(`interference_slot_bound`), and where not even pairs fit the interference-free bound alone
is used (the result says which).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from env import Scenario, physics

POWER_BOXES = 12  # intervals per GU power in [0, Pmax] (`power_edges`)
BOX_RATIO = math.sqrt(2.0)  # hi / lo of every box but the lowest
DISTANCE_INTERVALS = 96  # intervals of d_m on [d_min, area * sqrt(2)], then [.., inf)
MAX_BOXES = 1_000_000  # (set, box) pairs per slot at most for the interference bound
CHUNK = 1_000_000  # (set, box, interval) triples evaluated at once (memory, not results)


@dataclasses.dataclass(frozen=True)
class Bound:
    gbit: float
    # "interference" (both bounds, per slot the smaller), "interference, sets of q" (bound 2
    # from served sets of at most q GUs, `interference_slot_bound`), "interference-free"
    # (bound 1 alone) or "fdma" (bound 1 on the UAVs' own bands)
    kind: str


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


def power_edges() -> np.ndarray:
    """Box edges of one GU's power as shares of Pmax: 0, then a geometric ladder up to 1.
    Geometric boxes keep hi/lo = `BOX_RATIO` in every box but the lowest, so paying the
    interference at the box's bottom and the signal at its top loses little."""
    return np.concatenate([[0.0], BOX_RATIO ** -np.arange(POWER_BOXES - 1, -1, -1.0)])


def _set_bounds(scenario: Scenario, d_min: np.ndarray, pair: np.ndarray, sets: np.ndarray):
    """Bound 2 for each set S of GUs (rows of `sets` [n, s], GU indices), in bit/s [n]: the
    max over the power boxes of the summed per-GU maxima over the distance intervals. The
    boxes are taken in chunks of about `CHUNK` (set, box, interval) triples (memory only)."""
    n, s = sets.shape
    edges = power_edges()
    boxes = np.array(list(itertools.product(range(POWER_BOXES), repeat=s)))  # [nb, s]
    fractions = np.linspace(0.0, 1.0, DISTANCE_INTERVALS + 1)
    span = np.maximum(math.sqrt(2) * scenario.area - d_min[sets], 0.0)  # [n, s]
    a = d_min[sets, None] + span[..., None] * fractions[:-1]  # interval starts [n, s, K]
    b = d_min[sets, None] + span[..., None] * fractions[1:]
    near = _snr_gain(scenario, a)  # the own signal's gain at each interval's start
    tail = _snr_gain(scenario, d_min[sets] + span)  # d beyond the last interval [n, s]
    # far[:, i, j] = the gain of GU j's interference at i's UAV, at each interval's end
    far = _snr_gain(scenario, b[:, :, None, :] + pair[sets[:, :, None], sets[:, None, :], None])
    best = np.zeros(n)
    step = max(1, CHUNK // (n * DISTANCE_INTERVALS))
    for lo_idx in range(0, len(boxes), step):
        chunk = boxes[lo_idx : lo_idx + step]
        lo, hi = edges[chunk], edges[chunk + 1]  # [nb, s]
        total = np.zeros((n, len(chunk)))
        for i in range(s):
            signal = hi[None, :, i, None] * near[:, None, i]  # [n, nb, K]
            interference = np.zeros_like(signal)
            for j in range(s):
                if j != i:
                    interference += lo[None, :, j, None] * far[:, None, i, j]
            inner = (signal / (1.0 + interference)).max(-1)  # [n, nb]
            total += np.log2(1.0 + np.maximum(inner, hi[None, :, i] * tail[:, i, None]))
        best = np.maximum(best, total.max(-1))
    return best * scenario.bandwidth


def _all_set_bounds(scenario: Scenario, pair: np.ndarray, size: int):
    """(every set of `size` GUs [n, size], its bound 2 at d_min = 0 [n]), the sets in groups
    small enough that a group's intervals fit `CHUNK`."""
    m = scenario.num_users
    sets = np.array(list(itertools.combinations(range(m), size)), dtype=np.int64)
    step = max(1, CHUNK // (DISTANCE_INTERVALS * POWER_BOXES))
    d_min = np.zeros(m)
    values = [
        _set_bounds(scenario, d_min, pair, sets[i : i + step]) for i in range(0, len(sets), step)
    ]
    return sets, np.concatenate(values)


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


def interference_slot_bound(scenario: Scenario) -> tuple[float, int] | None:
    """(bound 2 in bit/s at d_min = 0, q), or None when q < 2 (`subset_size`): d_min = 0 holds
    in every slot (a positive d_min only removes positions), and in the early slots, where the
    UAVs cannot reach every GU yet, bound 1 is the smaller anyway.

    Sets of at most q GUs are bounded whole (`_set_bound`). A larger served set S, |S| = k,
    is bounded by its q-subsets: removing interferers only raises a rate, so for every
    q-subset Q of S the rates in S satisfy sum_{m in Q} r_m <= P(Q), Q's own set bound. Each
    m of S lies in c = C(k-1, q-1) of them, so c sum_{m in S} r_m <= sum_{Q in S} P(Q)
    = (1/q) sum_{m in S} sum_{Q in S, Q contains m} P(Q) <= (1/q) sum_{m in S} top_c(m),
    with top_c(m) the sum of the c largest P(Q) over all q-subsets Q containing m; and that
    is at most (1/q) times the sum of the k largest top_c(m). With q = min(U, M) every set is
    bounded whole, the bound of the module docstring."""
    u, m = scenario.num_uavs, scenario.num_users
    q, largest = subset_size(scenario), min(u, m)
    if q < 2:
        return None
    _, users = scenario.layout()
    pair = np.linalg.norm(users[:, None, :] - users[None, :, :], axis=-1)  # [M,M]
    best = 0.0
    for k in range(1, q + 1):
        subsets, values = _all_set_bounds(scenario, pair, k)
        best = max(best, float(values.max()))
    # `subsets` and `values` now hold the q-subsets.
    ranked = [np.sort(values[(subsets == g).any(-1)])[::-1] for g in range(m)]
    for k in range(q + 1, largest + 1):
        c = math.comb(k - 1, q - 1)
        top = np.sort([r[:c].sum() for r in ranked])[::-1]
        best = max(best, float(top[:k].sum()) / q / c)
    return best, q


def certified_bound(scenario: Scenario, spectrum: str = "shared") -> Bound:
    """tau sum_t min(bound 1, bound 2) in Gbit, and which bounds were used; under FDMA
    (`spectrum="fdma"`) bound 1 on the UAVs' own bands, which has no interference to bound."""
    if spectrum == "fdma":
        free = interference_free_slot_bounds(scenario, spectrum)
        return Bound(float(free.sum()) * scenario.slot / 1e9, "fdma")
    free = interference_free_slot_bounds(scenario)
    with_interference = interference_slot_bound(scenario)
    if with_interference is None:
        return Bound(float(free.sum()) * scenario.slot / 1e9, "interference-free")
    value, q = with_interference
    per_slot = np.minimum(free, value)
    whole = q == min(scenario.num_uavs, scenario.num_users)
    kind = "interference" if whole else f"interference, sets of {q}"
    return Bound(float(per_slot.sum()) * scenario.slot / 1e9, kind)


def upper_bound_gbit(scenario: Scenario) -> float:
    """The certified bound in Gbit (`certified_bound`)."""
    return certified_bound(scenario).gbit
