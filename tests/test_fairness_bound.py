"""The bound with Jain's index kept (`solvers.fairness_bound`): above every plan, below the
sum-rate bound where serving every GU fairly costs sum rate."""

from __future__ import annotations

import itertools
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

from env import load_scenario, physics
from solvers.fairness_bound import (
    fairness_weighted_bound,
    hover_rates,
    jain_profile,
    min_square_lines,
    subset_bounds,
    weight_cuts,
)

ROOT = Path(__file__).resolve().parents[1]


def _pareto(vectors: np.ndarray) -> np.ndarray:
    """The rate vectors no other one dominates (a subset of the plans' slots)."""
    vectors = np.unique(np.round(vectors, 3), axis=0)
    keep = np.ones(len(vectors), bool)
    for i in np.argsort(-vectors.sum(1)):
        if keep[i]:
            keep &= ~((vectors <= vectors[i]).all(1) & (vectors < vectors[i]).any(1))
    return vectors[keep]


JAMMED = {"uav_start": [[520.0, 950.0], [4500.0, 950.0]], "area": 5000.0}
JAMMED["user_positions"] = [[500.0, 1000.0], [560.0, 1000.0], [4500.0, 1000.0]]
# Two GUs 250 m apart, the third 716 m and 949 m from them, the UAVs above GUs 0 and 2.
SPREAD = {"uav_start": [[500.0, 1000.0], [1400.0, 1300.0]], "area": 2000.0}
SPREAD["user_positions"] = [[500.0, 1000.0], [750.0, 1000.0], [1400.0, 1300.0]]


@pytest.mark.parametrize("layout", [JAMMED, SPREAD], ids=["jammed", "spread"])
def test_jain_kept_holds_above_the_exhaustive_optimum_and_below_the_sum_rate_bound(layout):
    """Two UAVs and three GUs, two of them close enough to jam each other when served
    together (60 m apart, the third 4 km away; or 250 m, the third over 700 m away), three slots.
    Every slot's rates over a grid of positions within reach of the starts, every matching and
    power level, and every sequence of them, scored by eq. (9): the best is below the bound,
    and the bound is below the sum-rate bound, since a fair team must give the near pair time
    it cannot share."""
    from solvers.bound import certified_bound

    sc = load_scenario(ROOT / "scenarios" / "tiny.yaml").replace(
        horizon=3, power_levels=3, **layout
    )
    bound = certified_bound(sc)
    assert bound.kind == "interference, Jain kept" and bound.gbit < 0.97 * bound.total_gbit
    start, users = np.array(sc.uav_start), np.array(sc.user_positions)
    options = [(0, 0.0)] + [(u, p) for u in (1, 2) for p in sc.power_values[1:]]
    slots = []
    for t in range(1, sc.horizon + 1):
        reach = sc.step_length * t
        grid = np.linspace(-reach, reach, 9)
        offsets = np.array([(x, y) for x in grid for y in grid if x * x + y * y <= reach**2])
        pairs = np.array(list(itertools.product(range(len(offsets)), repeat=2)))
        xy = np.stack([start[0] + offsets[pairs[:, 0]], start[1] + offsets[pairs[:, 1]]], 1)
        gain = physics.channel_gain(xy, np.broadcast_to(users, (len(xy), 3, 2)), sc.height, sc.rho0)
        rates = []
        for choice in itertools.product(options, repeat=3):
            association = np.broadcast_to(np.array([c[0] for c in choice]), (len(xy), 3))
            power = np.broadcast_to(np.array([c[1] for c in choice]), (len(xy), 3))
            r, _ = physics.slot_rates(gain, association, power, sc.noise_power, sc.bandwidth)
            rates.append(np.asarray(r))
        slots.append(_pareto(np.concatenate(rates) / 1e6))  # Mbit/s
    best = 0.0
    for sequence in itertools.product(*(range(len(s)) for s in slots)):
        rates = np.stack([s[k] for s, k in zip(slots, sequence, strict=True)])[None] * 1e6
        best = max(best, float(physics.fairness_weighted_throughput(rates, sc.slot)[0]) / 1e9)
    assert best <= bound.gbit


def _slot_rates_on_a_grid(sc, offsets: int = 5, levels: int = 4) -> np.ndarray:
    """Every slot's rates (bit/s) [N, M] of two UAVs anywhere on a grid around the GUs, every
    association (or none) and every power level of each GU: what any plan's slot can be, on
    the grid."""
    users = np.array(sc.user_positions)
    lo, hi = users.min(0) - 150.0, users.max(0) + 150.0
    points = np.stack(
        np.meshgrid(np.linspace(lo[0], hi[0], offsets), np.linspace(lo[1], hi[1], offsets)), -1
    ).reshape(-1, 2)
    points = np.concatenate([points, users])  # and right above each GU
    pairs = np.array(list(itertools.product(range(len(points)), repeat=2)))
    xy = points[pairs]  # [N, 2, 2]
    gain = physics.channel_gain(
        xy, np.broadcast_to(users, (len(xy), *users.shape)), sc.height, sc.rho0
    )
    options = [(0, 0.0)] + [(u, p) for u in (1, 2) for p in np.linspace(0, sc.p_max, levels)[1:]]
    out = []
    for choice in itertools.product(options, repeat=len(users)):
        association = np.broadcast_to(np.array([c[0] for c in choice]), (len(xy), len(users)))
        power = np.broadcast_to(np.array([c[1] for c in choice]), (len(xy), len(users)))
        r, _ = physics.slot_rates(gain, association, power, sc.noise_power, sc.bandwidth)
        out.append(np.asarray(r))
    return np.concatenate(out)


def test_the_weighted_slot_bound_holds_above_every_weighted_slot_of_a_grid():
    """(W): for weights lambda >= 0, sum_m lambda_m r_m over every slot of a grid of UAV
    positions, associations and powers stays below the weighted slot bound, which is within
    4% of the grid's best (the grid is coarse); weights of ones give the sum-rate bound, bit
    for bit. Two GUs 250 m apart jam each other, the third is over 700 m away."""
    from solvers.bound import FAIR_PATIENCE, interference_slot_bound

    sc = load_scenario(ROOT / "scenarios" / "tiny.yaml").replace(
        area=SPREAD["area"], user_positions=SPREAD["user_positions"]
    )
    rates = _slot_rates_on_a_grid(sc)
    plain, _ = interference_slot_bound(sc, patience=FAIR_PATIENCE)
    ones, _ = interference_slot_bound(sc, patience=FAIR_PATIENCE, weights=np.ones(3))
    assert ones == plain
    for weights in ([1.0, 0.2, 0.6], [0.1, 1.0, 0.1], [0.5, 0.5, 1.0], [1.0, 0.0, 0.0]):
        weights = np.array(weights)
        bound, _ = interference_slot_bound(sc, patience=FAIR_PATIENCE, weights=weights)
        best = float((rates @ weights).max())
        assert best <= bound <= 1.04 * best


def test_weighted_rows_are_drawn_from_the_hovering_rates_and_lower_the_bound(monkeypatch):
    """`hover_rates` serves at most U GUs a slot; `weight_cuts` gives a row at each of its
    sum rates, weights >= 0 with largest 1, not all alike. On the exhaustive instance above
    the rows lower the bound on Gamma_f, which that test shows still holds above the best
    plan, and leave the total's bound as it was."""
    import solvers.bound as bound

    sc = load_scenario(ROOT / "scenarios" / "paper.yaml")
    _, users = sc.layout()
    pair = np.linalg.norm(users[:, None] - users[None], axis=-1)
    points = hover_rates(float(bound._snr_gain(sc, 0.0)), bound._snr_gain(sc, pair), sc.num_uavs)
    assert points.shape[1] == sc.num_users and (points > 0).sum(1).max() == sc.num_uavs
    cuts = weight_cuts(points)
    assert len(cuts) == 8
    for weights in cuts:
        assert weights.min() >= 0.0 and weights.max() == 1.0
    assert len({tuple(np.round(w, 3)) for w in cuts}) > 1  # different planes at each sum rate
    tiny = load_scenario(ROOT / "scenarios" / "tiny.yaml").replace(
        horizon=3, power_levels=3, **JAMMED
    )
    with_rows = bound.certified_bound(tiny)
    monkeypatch.setattr(bound, "weight_cuts", lambda points: [])
    without = bound.certified_bound(tiny)
    assert with_rows.gbit < 0.99 * without.gbit and with_rows.total_gbit == without.total_gbit


def _random_region(rng, users: int = 4):
    """Subset bounds h(G) of a random region: each GU's rate alone, less a random loss for
    each pair served together, GUs 0 and 1 jamming each other (served together, no more than
    the better one alone), so that a fair team gives up sum rate."""
    alone = rng.uniform(50.0, 100.0, users)
    loss = rng.uniform(0.0, 30.0, (users, users))
    loss[0, 1] = min(alone[0], alone[1])

    def bound_of(group):
        pairs = sum(loss[a, b] for a, b in itertools.combinations(group, 2))
        return max(float(sum(alone[m] for m in group) - pairs), max(alone[m] for m in group))

    return subset_bounds(users, bound_of)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_line_lies_below_the_least_square_and_touches_it_where_it_was_drawn(seed):
    rng = np.random.default_rng(seed)
    rows, values = _random_region(rng)
    m = rows.shape[1]
    top = float(values[-1])
    a, sigma = cp.Variable(m, nonneg=True), cp.Parameter()
    problem = cp.Problem(cp.Minimize(cp.sum_squares(a)), [rows @ a <= values, cp.sum(a) >= sigma])

    def least(s):
        sigma.value = s
        problem.solve(solver=cp.CLARABEL)
        return problem.value

    for drawn in np.linspace(0.7 * top, top, 5):
        kappa, c = min_square_lines(rows, values, [drawn])[0]
        assert kappa * drawn - c == pytest.approx(least(drawn), rel=1e-5)
        for s in np.linspace(0.5 * top, top, 7):
            assert kappa * s - c <= least(s) * (1 + 1e-6)


def test_the_dynamic_program_bounds_every_sequence_of_sum_rates():
    """Random slot bounds b_t and a random region's lines: sum_t psi(Z_t / t) S_t, psi the
    bound on Jain's index the lines give at the exact running sum rate, stays below the
    program's maximum for every sampled sequence 0 <= S_t <= b_t (uniform, at the slot bounds,
    idle first); and with no fairness cost the maximum is the sum of the slot bounds."""
    rng = np.random.default_rng(3)
    rows, values = _random_region(rng)
    m = rows.shape[1]
    lines = jain_profile(rows, values, float(values[-1]))
    per_slot = np.minimum(values[-1], rng.uniform(0.8, 1.0, 30) * values[-1])
    dp = fairness_weighted_bound(per_slot, lines, m)

    def objective(sums):
        z = np.cumsum(sums)
        sigma = z / np.arange(1, len(z) + 1)
        square = np.maximum((lines[:, :1] * sigma - lines[:, 1:]).max(0), sigma**2 / m)
        psi = np.minimum(1.0, sigma**2 / (m * np.maximum(square, 1e-300)))
        return float((psi * sums).sum())

    sequences = [per_slot, *(rng.uniform(0, 1, (300, 30)) * per_slot)]
    sequences += [np.where(np.arange(30) < k, 0.0, per_slot) for k in range(30)]
    sequences += [per_slot * f for f in np.linspace(0.5, 1.0, 26)]
    found = max(objective(s) for s in sequences)
    assert found <= dp < per_slot.sum()
    assert dp <= found * 1.005  # tight to its cells (psi left out, it is 1.2% higher here)
    no_cost = np.array([[0.0, 0.0]])  # m >= -0: only Cauchy-Schwarz, psi = 1
    assert fairness_weighted_bound(per_slot, no_cost, m) == pytest.approx(per_slot.sum(), rel=1e-3)
