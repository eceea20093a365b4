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
scenario, MARL or solver, whatever its association. The second bound enumerates every set S
of at most U GUs and `POWER_BOXES`^|S| boxes per set; where that is more than
`MAX_BOXES` per slot it is skipped and the interference-free bound alone is used (the result
says which).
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
MAX_BOXES = 200_000  # (set, box) pairs per slot at most for the interference bound


@dataclasses.dataclass(frozen=True)
class Bound:
    gbit: float
    # "interference" (both bounds, per slot the smaller), "interference-free" (bound 1 alone) or
    # "fdma" (bound 1 on the UAVs' own bands)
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


def _set_bound(scenario: Scenario, d_min: np.ndarray, pair: np.ndarray, members) -> float:
    """Bound 2 for one set S of GUs (indices `members`), in bit/s: the max over the power boxes
    of the summed per-GU maxima over the distance intervals."""
    s = len(members)
    edges = power_edges()
    boxes = np.array(list(itertools.product(range(POWER_BOXES), repeat=s)))  # [nb, s]
    lo, hi = edges[boxes], edges[boxes + 1]
    fractions = np.linspace(0.0, 1.0, DISTANCE_INTERVALS + 1)
    total = np.zeros(len(boxes))
    for i, m in enumerate(members):
        span = max(math.sqrt(2) * scenario.area - d_min[m], 0.0)
        a = d_min[m] + span * fractions[:-1]  # interval starts [K]
        b = d_min[m] + span * fractions[1:]
        signal = hi[:, i, None] * _snr_gain(scenario, a)[None]  # [nb, K]
        interference = np.zeros_like(signal)
        for j, other in enumerate(members):
            if j != i:
                interference += lo[:, j, None] * _snr_gain(scenario, b + pair[m, other])[None]
        inner = (signal / (1.0 + interference)).max(-1)
        tail = hi[:, i] * _snr_gain(scenario, d_min[m] + span)  # d beyond the last interval
        total += np.log2(1.0 + np.maximum(inner, tail))
    return float(total.max()) * scenario.bandwidth


def interference_slot_bound(scenario: Scenario) -> float | None:
    """Bound 2 in bit/s at d_min = 0, which holds in every slot (a positive d_min only removes
    positions), or None when it would take more than `MAX_BOXES` (set, box) pairs. In the
    early slots, where the UAVs cannot reach every GU yet, bound 1 is the smaller anyway."""
    u, m = scenario.num_uavs, scenario.num_users
    sizes = range(1, min(u, m) + 1)
    if sum(math.comb(m, k) * POWER_BOXES**k for k in sizes) > MAX_BOXES:
        return None
    _, users = scenario.layout()
    pair = np.linalg.norm(users[:, None, :] - users[None, :, :], axis=-1)  # [M,M]
    d_min = np.zeros(m)
    return max(
        _set_bound(scenario, d_min, pair, members)
        for k in sizes
        for members in itertools.combinations(range(m), k)
    )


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
    per_slot = np.minimum(free, with_interference)
    return Bound(float(per_slot.sum()) * scenario.slot / 1e9, "interference")


def upper_bound_gbit(scenario: Scenario) -> float:
    """The certified bound in Gbit (`certified_bound`)."""
    return certified_bound(scenario).gbit
