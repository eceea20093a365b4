"""The BCD/SCA solver: valid surrogates, monotone blocks, feasible plans, recovery, the bound."""

import itertools
import json
import math

import cvxpy as cp
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from env import UplinkEnv, evaluate_plan, load_plan, load_scenario, physics
from policies.reference import cluster_users, hover_at_centres_plan, hover_at_start_plan
from solvers import convex
from solvers.association import (
    ASSOCIATIONS,
    candidate_trajectories,
    matching,
    roaming_trajectories,
)
from solvers.bcd import solve_scenario, surrogate_value
from solvers.bound import upper_bound_gbit
from solvers.convex import BlockStats
from solvers.links import LinkPlan, link_rates
from solvers.power import build_power_block, power_step
from solvers.schemes import rules_of
from solvers.settings import SolverSettings
from solvers.trajectory import KM, build_trajectory_block, trajectory_step

from .conftest import ROOT, assert_scheme_rules, run_module


def start_links(scenario, association="nearest", name="cycle-5"):
    uav_start, users = scenario.layout()
    owner = cluster_users(scenario, uav_start, users)
    xy = candidate_trajectories(scenario, uav_start, users, owner)[name]
    served = matching(association, scenario, xy, users, owner)
    rng = np.random.default_rng(0)
    power = np.where(served >= 0, rng.uniform(0.2, 1.0, served.shape), 0.0)
    return LinkPlan(xy, served, power), uav_start, users


def nats(scenario, links, users):
    """True per-link rates (nats/Hz) in the blocks' link order (row-major over [T,U])."""
    rates = link_rates(scenario, links, users) / scenario.bandwidth * np.log(2.0)
    t_idx, u_idx = np.nonzero(links.served >= 0)
    return rates[t_idx, links.served[t_idx, u_idx]], (t_idx, u_idx)


@pytest.mark.parametrize("surrogate", ["pf", "maxmin", "alpha2"])
def test_blocks_are_dcp(tiny, surrogate):
    # The blocks are rebuilt each round (their links change), so they hold no cp.Parameter
    # and DPP does not apply; DCP is what makes them solvable by Clarabel at all.
    links, start, users = start_links(tiny)
    assert build_power_block(tiny, links, users, surrogate).problem.is_dcp()
    block = build_trajectory_block(tiny, links, users, start, surrogate)
    assert block.problem.is_dcp()


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_power_surrogate_is_a_lower_bound_tight_at_the_current_point(tiny, seed):
    links, _, users = start_links(tiny)
    block = build_power_block(tiny, links, users)
    block.x.value = block.x0
    true0, _ = nats(tiny, links, users)
    assert block.rates.value == pytest.approx(true0, rel=1e-9, abs=1e-12)
    x = np.random.default_rng(seed).uniform(0, 1, block.x0.shape)
    block.x.value = x
    moved = links.copy()
    flat = moved.power.reshape(-1)
    flat[block.active] = x
    true, _ = nats(tiny, moved, users)
    assert (block.rates.value <= true + 1e-9).all()


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_trajectory_surrogate_is_a_lower_bound_tight_at_the_current_point(tiny, seed):
    links, start, users = start_links(tiny)
    block = build_trajectory_block(tiny, links, users, start)
    block.q.value = links.uav_xy.reshape(-1, 2) * KM
    true0, (t_idx, u_idx) = nats(tiny, links, users)
    assert block.rates.value == pytest.approx(true0, rel=1e-7, abs=1e-9)
    rng = np.random.default_rng(seed)
    moved = links.copy()
    moved.uav_xy = np.clip(links.uav_xy + rng.normal(0, 150, links.uav_xy.shape), 0, tiny.area)
    block.q.value = moved.uav_xy.reshape(-1, 2) * KM
    true, _ = nats(tiny, moved, users)
    in_domain = np.ones(len(true), dtype=bool)
    if block.interference_floor is not None:
        outside = block.interference_receiver[block.interference_floor.value <= 0]
        in_domain[outside] = False
    assert in_domain.sum() > len(true) // 2
    assert (block.rates.value[in_domain] <= true[in_domain] + 1e-9).all()


@pytest.mark.parametrize("surrogate", ["pf", "alpha2"])
def test_a_block_never_lowers_the_surrogate(tiny, surrogate):
    links, start, users = start_links(tiny)
    before = surrogate_value(tiny, links, users, surrogate)
    after_power = power_step(tiny, links, users, surrogate, BlockStats())
    mid = surrogate_value(tiny, after_power, users, surrogate)
    after_traj = trajectory_step(tiny, after_power, users, start, surrogate, BlockStats())
    end = surrogate_value(tiny, after_traj, users, surrogate)
    assert mid >= before - 1e-6 * abs(before)
    assert end >= mid - 1e-6 * abs(mid)
    assert end > before  # the blocks did something


@pytest.mark.parametrize("association", ASSOCIATIONS)
def test_solver_plan_is_feasible_beats_hovering_and_stays_below_the_bound(tiny, association):
    result = solve_scenario(tiny, SolverSettings(association=association, max_rounds=3))
    metrics = evaluate_plan(tiny, result.plan)
    assert metrics.violations == []
    assert metrics.fairness_weighted_gbit == pytest.approx(result.metrics.fairness_weighted_gbit)
    for reference in (hover_at_start_plan(tiny), hover_at_centres_plan(tiny)):
        assert (
            metrics.fairness_weighted_gbit > evaluate_plan(tiny, reference).fairness_weighted_gbit
        )
    assert metrics.fairness_weighted_gbit <= upper_bound_gbit(tiny)
    assert result.metrics.fairness_weighted_gbit >= result.initial_metrics.fairness_weighted_gbit


def test_the_sum_rate_objective_carries_more_than_gamma_f_and_stays_below_the_bound(tiny):
    """The bound bounds the total throughput first: the plan that maximizes exactly that is
    its sternest test, and carries more than the Gamma_f plan at a lower Gamma_f."""
    settings = {"restarts": 0, "workers": 1}
    fair = solve_scenario(tiny, SolverSettings(**settings)).metrics
    total = solve_scenario(tiny, SolverSettings(objective="sum_rate", **settings)).metrics
    assert total.feasible and total.total_gbit > fair.total_gbit
    assert total.fairness_weighted_gbit < fair.fairness_weighted_gbit
    assert total.total_gbit <= upper_bound_gbit(tiny)


@pytest.mark.parametrize("flag", ["--objective", "--action-space"])
def test_an_unknown_objective_or_action_space_is_named_on_one_line(flag):
    proc = run_cli("--scenario", "scenarios/tiny.yaml", flag, "x")
    assert proc.returncode == 2 and flag in proc.stderr and "invalid choice" in proc.stderr
    with pytest.raises(ValueError, match=flag):
        SolverSettings(**{flag[2:].replace("-", "_"): "x"})


def random_plan_values(scenario, scheme: str, episodes: int = 8) -> list[float]:
    """Gamma_f (Gbit) of `episodes` plans of uniformly random actions on the scenario's layout."""
    env = UplinkEnv(scenario, num_envs=episodes, scheme=scheme)
    start, users = scenario.layout()
    env.reset(seed=0, uav_start=start, user_xy=users)
    gen = torch.Generator().manual_seed(0)
    for _ in range(scenario.horizon):
        env.step(
            torch.randint(4, (episodes, scenario.num_uavs), generator=gen),
            torch.randint(
                env.layout.num_user_actions, (episodes, scenario.num_users), generator=gen
            ),
        )
    return [evaluate_plan(scenario, env.plan(b)).fairness_weighted_gbit for b in range(episodes)]


def test_every_plan_stays_below_the_bound(tiny):
    bound = upper_bound_gbit(tiny)
    values = random_plan_values(tiny, "tapc")
    values.append(evaluate_plan(tiny, hover_at_centres_plan(tiny)).fairness_weighted_gbit)
    assert max(values) <= bound


def test_an_injected_solver_failure_is_recovered_and_reported(tiny, monkeypatch):
    real_solve = cp.Problem.solve
    calls = {"n": 0}

    def flaky(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 1:
            raise cp.error.SolverError("injected")
        return real_solve(self, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, "solve", flaky)
    result = solve_scenario(tiny, SolverSettings(max_rounds=1))
    stats = result.stats()
    assert stats["recoveries"] == 1 and stats["failures"] == 0
    assert stats["blocks"]["power"]["statuses"]["solver_error"] == 1
    assert result.metrics.violations == []


def test_a_block_that_fails_twice_keeps_the_previous_iterate(tiny, monkeypatch):
    links, _, users = start_links(tiny)

    tried = []

    def broken(self, *args, **kwargs):
        tried.append(kwargs)
        raise cp.error.SolverError("injected")

    monkeypatch.setattr(cp.Problem, "solve", broken)
    stats = BlockStats()
    out = power_step(tiny, links, users, "pf", stats)
    assert np.array_equal(out.power, links.power)
    assert stats.failures == 1 and stats.statuses == {"solver_error": 2}
    # The retry is made with the safer settings, not the same call twice.
    first, retry = ({k: v for k, v in t.items() if k != "solver"} for t in tried)
    assert first == convex.DEFAULT_SETTINGS and retry == convex.SAFE_SETTINGS


def run_cli(*args):
    return run_module("solvers.bcd_sca", *args)


def test_cli_writes_the_plan_and_prints_json(tmp_path):
    out = tmp_path / "plan.npz"
    proc = run_cli("--scenario", "scenarios/tiny.yaml", "--out", str(out), "--json", "--bound")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["metrics"]["violations"] == []
    assert 0 <= report["certified_gap"] < 1
    assert report["solver"]["rounds"] >= 1 and "compile_s" in report["solver"]
    assert "round 1 (bcd):" in proc.stderr and "(refine, start 0)" in proc.stderr  # on stderr
    assert f"bound: {report['upper_bound_gbit']:.1f} Gbit (interference)" in proc.stderr
    total = report["total_upper_bound_gbit"]
    assert report["metrics"]["total_gbit"] <= total and report["upper_bound_gbit"] <= total
    check = run_module(
        "env.evaluate", "--scenario", "scenarios/tiny.yaml", "--plan", str(out), "--json"
    )
    scored = json.loads(check.stdout)["fairness_weighted_gbit"]
    assert scored == pytest.approx(report["metrics"]["fairness_weighted_gbit"])


@pytest.mark.parametrize(
    "args, message",
    [
        (["--max-rounds", "-1"], "--max-rounds: must be >= 0"),
        (["--association", "closest"], "invalid choice: 'closest'"),
        (["--scenario", "nope.yaml"], "cannot read scenario 'nope.yaml'"),
        (["--tol", "abc"], "invalid float value: 'abc'"),
    ],
)
def test_bad_cli_input_gives_one_line_and_status_2(args, message):
    proc = run_cli(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]


def test_the_cli_plans_the_layout_of_seed(tmp_path):
    reports = {}
    for seed in (3, 4):
        out = tmp_path / f"plan{seed}.npz"
        proc = run_cli("--scenario", "scenarios/tiny.yaml", "--seed", seed, "--out", out)
        assert proc.returncode == 0, proc.stderr
        reports[seed] = load_plan(out)
    start, users = load_scenario(ROOT / "scenarios" / "tiny.yaml").replace(seed=3).layout()
    assert np.array_equal(reports[3].user_xy, users) and np.array_equal(reports[3].uav_start, start)
    assert not np.array_equal(reports[3].user_xy, reports[4].user_xy)


def test_a_layout_without_a_feasible_start_or_too_large_is_one_line_and_no_file(tmp_path):
    # Two UAVs that start 6 m apart beside one GU: every candidate start (fly to the GU and
    # hover) brings them closer than min_distance = 5 m.
    crowded = tmp_path / "crowded.yaml"
    crowded.write_text(
        "num_uavs: 2\nnum_users: 1\narea: 100\nhorizon: 5\nuav_start: [[50, 50], [56, 50]]\n"
        "user_positions: [[53, 50]]\n"
    )
    large = tmp_path / "large.yaml"
    large.write_text("num_uavs: 64\nhorizon: 10000\n")
    for scenario, message in (
        (crowded, "no feasible initial trajectory"),
        (large, "the solver plans at most 20,000 UAV-slots"),
    ):
        out = tmp_path / "plan.npz"
        proc = run_cli("--scenario", scenario, "--out", out)
        assert proc.returncode == 2 and message in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()


def test_the_differentiable_objective_is_the_evaluators(tiny):
    from solvers.refine import Objective

    links, start, users = start_links(tiny)
    objective = Objective(tiny, users, start, "shared")
    rates = objective.rates(
        torch.as_tensor(links.uav_xy), torch.as_tensor(links.served), torch.as_tensor(links.power)
    )
    assert np.allclose(rates.numpy(), link_rates(tiny, links, users), rtol=1e-9)
    value = float(objective.value(rates)) / 1e9
    plan = links.to_plan(tiny, start, users)
    assert value == pytest.approx(evaluate_plan(tiny, plan).fairness_weighted_gbit, rel=1e-9)


def test_every_partial_matching_is_enumerated_once():
    from solvers.refine import partial_matchings

    rows = partial_matchings(2, 3)
    assert len(rows) == 1 + 2 * 3 + 1 * 6  # none, one link, two links
    assert len({tuple(r) for r in rows}) == len(rows)
    for row in rows:
        served = [m for m in row if m >= 0]
        assert len(served) == len(set(served)) and all(m < 3 for m in served)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1), st.booleans())
def test_the_scheduling_block_never_lowers_gamma_f(seed, enumerate_all):
    from solvers import refine as refine_module

    tiny = load_scenario(ROOT / "scenarios" / "tiny.yaml")
    links, start, users = start_links(tiny)
    rng = np.random.default_rng(seed)
    links.power = np.where(links.served >= 0, rng.uniform(0.05, 1.0, links.power.shape), 0.0)
    links.served = np.where(rng.uniform(size=links.served.shape) < 0.3, -1, links.served)
    rules = rules_of("tapc")
    before, _ = refine_module.exact_value(tiny, links, start, users, rules)
    limit = refine_module.MAX_ENUMERATED
    refine_module.MAX_ENUMERATED = limit if enumerate_all else 1  # the assignment fallback
    try:
        after_links = refine_module.schedule_block(tiny, links, start, users, rules)
    finally:
        refine_module.MAX_ENUMERATED = limit
    after, feasible = refine_module.exact_value(tiny, after_links, start, users, rules)
    assert feasible and after >= before


def test_refinement_beats_bcd_alone_stays_feasible_and_below_the_bound(tiny):
    alone = solve_scenario(tiny, SolverSettings(refine_rounds=0))
    refined = solve_scenario(tiny, SolverSettings(refine_rounds=3))
    assert refined.metrics.violations == []
    assert refined.metrics.fairness_weighted_gbit > alone.metrics.fairness_weighted_gbit
    assert refined.metrics.fairness_weighted_gbit <= upper_bound_gbit(tiny)
    assert any(r.block == "refine" for r in refined.rounds)


def test_the_bound_is_above_the_best_plan_of_a_fine_grid_with_interference():
    """Two UAVs, two GUs 150 m apart, one slot: every position on a grid within reach, every
    power level and every matching, scored by the env's physics; the bound holds above the
    best and keeps interference (it is below the interference-free bound)."""
    from solvers.bound import certified_bound, interference_free_slot_bounds

    sc = load_scenario(ROOT / "scenarios" / "tiny.yaml").replace(
        horizon=1,
        num_users=2,
        uav_start=[[200.0, 300.0], [400.0, 300.0]],
        user_positions=[[225.0, 300.0], [375.0, 300.0]],
        power_levels=6,
    )
    grid = np.linspace(-100.0, 100.0, 9)
    offsets = np.array([(x, y) for x in grid for y in grid if x * x + y * y <= 100.0**2])
    start = np.array(sc.uav_start)
    pairs = np.array([(a, b) for a in range(len(offsets)) for b in range(len(offsets))])
    xy = np.stack([start[0] + offsets[pairs[:, 0]], start[1] + offsets[pairs[:, 1]]], 1)
    users = np.broadcast_to(np.array(sc.user_positions), (len(xy), 2, 2))
    gain = physics.channel_gain(xy, users, sc.height, sc.rho0)  # [N,U,M]
    best = 0.0
    levels = sc.power_values
    for association in ([1, 2], [2, 1], [1, 0], [0, 1], [2, 0], [0, 2]):
        for p1 in levels:
            for p2 in levels:
                a = np.broadcast_to(np.array(association), (len(xy), 2))
                power = np.broadcast_to(np.array([p1, p2]) * (np.array(association) > 0), a.shape)
                rates, _ = physics.slot_rates(gain, a, power, sc.noise_power, sc.bandwidth)
                value = physics.fairness_weighted_throughput(rates[:, None, :], sc.slot)
                best = max(best, float(value.max()) / 1e9)
    bound = certified_bound(sc)
    assert bound.kind == "interference"
    free = float(interference_free_slot_bounds(sc).sum()) * sc.slot / 1e9
    assert best <= bound.gbit < free


def test_cutting_the_power_boxes_lowers_the_bound_to_within_its_tolerance_of_a_plan(tiny):
    """The refinement cuts the power boxes of largest bound until the bound is within
    GAP_TOLERANCE of a plan (UAVs over their GUs): on tiny it gets there, below the bound of
    the initial boxes and above the best such plan of a fine power grid, scored by the env's
    physics, which it then equals to that tolerance."""
    import solvers.bound as bound

    initial, _ = bound.interference_slot_bound(tiny, rounds=0)
    refined, q = bound.interference_slot_bound(tiny)
    assert q == 2
    _, users = tiny.layout()
    levels = np.linspace(0.0, 1.0, 201) * tiny.p_max
    best = 0.0
    for served in itertools.combinations(range(tiny.num_users), 2):
        gain = physics.channel_gain(users[list(served)][None], users[None], tiny.height, tiny.rho0)
        association = np.zeros((len(levels), tiny.num_users), dtype=int)
        association[:, served[0]], association[:, served[1]] = 1, 2
        for p in levels:
            power = np.zeros((len(levels), tiny.num_users))
            power[:, served[0]], power[:, served[1]] = p, levels
            gains = np.broadcast_to(gain, (len(levels), *gain.shape[1:]))
            rates, _ = physics.slot_rates(
                gains, association, power, tiny.noise_power, tiny.bandwidth
            )
            best = max(best, float(np.asarray(rates).sum(-1).max()))
    assert best <= refined <= best * (1.0 + 2 * bound.GAP_TOLERANCE)
    assert refined < 0.97 * initial  # the initial boxes alone are 5% above


def test_larger_rounds_of_cuts_and_the_cut_budget_only_stop_the_bound_falling(tiny, monkeypatch):
    # Cuts a round from the share of the initial leaves (here every leaf, then a third), and
    # the budget of cuts in all: fewer cuts leave a bound above the one of more, never below.
    import solvers.bound as bound

    default, _ = bound.interference_slot_bound(tiny)
    monkeypatch.setattr(bound, "LEAVES_PER_ROUND", 1)
    monkeypatch.setattr(bound, "CUT_SHARE", 3)
    wide, _ = bound.interference_slot_bound(tiny)
    monkeypatch.setattr(bound, "MAX_CUTS", 1)  # one round of a third of the leaves
    one_round, _ = bound.interference_slot_bound(tiny)
    initial, _ = bound.interference_slot_bound(tiny, rounds=0)
    assert default <= wide * (1 + 2 * bound.GAP_TOLERANCE) and wide < one_round
    assert one_round < initial  # one round of cuts already lowers it


def test_sets_bounded_through_their_subsets_stay_above_the_whole_set_bound(monkeypatch):
    """Where the sets of U GUs are too many to bound whole, bound 2 bounds them through their
    q-subsets: a relaxation of the whole-set bound (so never below it, which itself holds
    above every plan) that still keeps interference (below the interference-free bound).
    Where they fit in fewer initial boxes, they are bounded whole from those instead."""
    import solvers.bound as bound

    sc = load_scenario(ROOT / "scenarios" / "tiny.yaml").replace(
        num_uavs=3, num_users=5, area=800.0, seed=4
    )
    whole_kinds = ("interference", "interference, Jain kept")  # every served set whole
    whole = bound.certified_bound(sc)
    assert whole.kind in whole_kinds and bound.subset_size(sc) == 3
    free = float(bound.interference_free_slot_bounds(sc).sum()) * sc.slot / 1e9
    other, larger_sets = sc.replace(seed=0), bound.MAX_LARGER_SETS
    exact, _ = bound.interference_slot_bound(other)  # every set whole
    pairs_budget = math.comb(5, 1) * 12 + math.comb(5, 2) * 12**2
    monkeypatch.setattr(bound, "MAX_BOXES", pairs_budget)
    assert bound.whole_set_boxes(sc) == [12, 12, 5]  # C(5, 3) 5^3 <= the budget < C(5, 3) 6^3
    fewer = bound.certified_bound(sc)
    assert fewer.kind in whole_kinds and whole.total_gbit <= fewer.total_gbit
    monkeypatch.setattr(bound, "MAX_TABLE", 0)  # no set size bounded whole
    for budget, q in ((pairs_budget, 2), (pairs_budget - 1, 1)):
        monkeypatch.setattr(bound, "MAX_BOXES", budget)
        assert bound.subset_size(sc) == q
        relaxed = bound.certified_bound(sc)
        if q == 2:
            assert relaxed.kind == "interference, sets of 2"
            assert whole.total_gbit <= fewer.total_gbit < relaxed.total_gbit < free
            # Each set of 3 by its own linear program, below the averages over all GUs (on a
            # layout where sets of 3 carry more than pairs) and still above the whole sets'.
            by_set, _ = bound.interference_slot_bound(other, rounds=40)
            monkeypatch.setattr(bound, "MAX_LARGER_SETS", 0)
            averaged, _ = bound.interference_slot_bound(other, rounds=40)
            monkeypatch.setattr(bound, "MAX_LARGER_SETS", larger_sets)
            assert exact <= by_set < averaged
        else:  # not even pairs: the interference-free bound alone
            assert relaxed.kind == "interference-free" and relaxed.gbit == pytest.approx(free)


def test_each_larger_served_set_is_bounded_by_its_own_linear_program():
    """`_larger_sets`: the largest LP(S) over the served sets of 3 and 4 of 6 GUs, from made-up
    bounds of every single GU and pair (cvxpy's LP for every set, exhaustively), from a
    certificate at least the LP's optimum (to Clarabel's tolerance) and within 1e-6 of it."""
    import itertools

    import cvxpy as cp

    import solvers.bound as bound

    rng = np.random.default_rng(3)
    m = 6
    single = rng.uniform(1.0, 2.0, m)
    pairs = np.array(list(itertools.combinations(range(m), 2)))
    # A pair jams itself: it carries between its better single and both together.
    both = single[pairs].sum(-1)
    jam = single[pairs].max(-1) + rng.uniform(0.0, 1.0, len(pairs)) * (both - single[pairs].max(-1))

    bounds = [(np.arange(m)[:, None], single), (pairs, jam)]
    found = bound._larger_sets(bounds, m, 4, 0.0, bound._Reporter(None), 1.0)
    value = {(i,): v for i, v in enumerate(single)} | {
        tuple(p): v for p, v in zip(pairs.tolist(), jam, strict=True)
    }
    exact = 0.0
    for k in (3, 4):
        for served in itertools.combinations(range(m), k):
            y = cp.Variable(k, nonneg=True)
            rows = [c for size in (1, 2) for c in itertools.combinations(range(k), size)]
            limits = [cp.sum(y[list(c)]) <= value[tuple(served[i] for i in c)] for c in rows]
            exact = max(exact, cp.Problem(cp.Maximize(cp.sum(y)), limits).solve(cp.CLARABEL))
    assert exact * (1 - 1e-7) <= found <= exact * (1 + 1e-6)


@pytest.mark.parametrize("num_uavs, num_users", [(1, 3), (2, 3), (4, 5), (5, 3)])
def test_roaming_starts_fly_within_the_limits_and_hover_the_others_over_a_gu(
    tiny, num_uavs, num_users
):
    sc = tiny.replace(num_uavs=num_uavs, num_users=num_users)
    start, users = sc.layout()
    starts = roaming_trajectories(sc, start, users)
    assert len(starts) == num_uavs
    for roamer, xy in enumerate(starts):
        steps = np.diff(np.concatenate([start[None], xy]), axis=0)
        assert xy.shape == (sc.horizon, num_uavs, 2)
        assert np.linalg.norm(steps, axis=-1).max() <= sc.step_length
        assert (xy >= 0).all() and (xy <= sc.area).all()
        # Every other UAV ends over a distinct GU (or where it started, if GUs ran out).
        ends = [xy[-1, u] for u in range(num_uavs) if u != roamer]
        over = [np.linalg.norm(users - end, axis=-1).min() < 1e-6 for end in ends]
        assert sum(over) == min(num_uavs - 1, num_users)


def test_the_fdma_bound_is_reached_where_hovering_over_each_gu_is_optimal(tiny):
    """FDMA-TAC has no interference, so its bound (each UAV's own band B/U, the matching of
    the best rates within reach) is exact in one slot where two UAVs can reach a GU each:
    the best plan of a grid that contains those positions meets it. Random FDMA-TAC plans
    and the solver's stay below it on the tiny scenario."""
    from solvers.bound import certified_bound

    sc = tiny.replace(
        horizon=1,
        num_users=2,
        uav_start=[[200.0, 300.0], [400.0, 300.0]],
        user_positions=[[225.0, 300.0], [375.0, 300.0]],
    )
    grid = np.linspace(-100.0, 100.0, 9)  # steps of 25 m: each UAV can stand over its GU
    xy = np.array([[[200.0 + a, 300.0], [400.0 + b, 300.0]] for a in grid for b in grid])
    users = np.broadcast_to(np.array(sc.user_positions), (len(xy), 2, 2))
    gain = physics.channel_gain(xy, users, sc.height, sc.rho0)
    best = 0.0
    for association in ([1, 2], [2, 1], [1, 0], [0, 1], [2, 0], [0, 2]):
        a = np.broadcast_to(np.array(association), (len(xy), 2))
        power = np.where(a > 0, sc.p_max, 0.0)
        rates, _ = physics.slot_rates(gain, a, power, sc.noise_power, sc.bandwidth, "fdma")
        value = physics.fairness_weighted_throughput(rates[:, None, :], sc.slot)
        best = max(best, float(value.max()) / 1e9)
    bound = certified_bound(sc, "fdma")
    assert bound.kind == "fdma" and best == pytest.approx(bound.gbit, rel=1e-12)  # exact

    bound = certified_bound(tiny, "fdma").gbit
    values = random_plan_values(tiny, "fdma_tac")
    solved = solve_scenario(tiny, SolverSettings(scheme="fdma_tac", refine_rounds=2))
    assert max([*values, solved.metrics.fairness_weighted_gbit]) <= bound


@pytest.mark.parametrize("scheme", ["tapc", "tpc", "tc", "fdma_tac"])
def test_each_scheme_is_planned_under_its_restrictions(tiny, scheme):
    result = solve_scenario(tiny, SolverSettings(scheme=scheme, refine_rounds=2))
    plan, metrics = result.plan, result.metrics
    assert metrics.violations == [] and metrics.fairness_weighted_gbit > 0
    assert_scheme_rules(plan, tiny, scheme)
    if scheme == "tapc":  # the free scheme plans at least as well as the restricted ones
        for other in ("tpc", "tc"):
            restricted = solve_scenario(tiny, SolverSettings(scheme=other, refine_rounds=2))
            assert metrics.fairness_weighted_gbit >= restricted.metrics.fairness_weighted_gbit


def test_a_scheme_that_fixes_the_association_refuses_another_heuristic():
    proc = run_cli("--scheme", "tc", "--association", "pf")
    assert proc.returncode == 2 and "only nearest applies" in proc.stderr


def test_a_time_limit_returns_the_best_plan_so_far_or_one_line_when_too_short(
    tmp_path, tiny, monkeypatch
):
    full = solve_scenario(tiny, SolverSettings())
    clock = iter(range(10**6))  # a clock that advances one second at every reading
    monkeypatch.setattr("solvers.bcd.time.perf_counter", lambda: float(next(clock)))
    quick = solve_scenario(tiny, SolverSettings(time_limit=4.0))
    monkeypatch.undo()
    assert quick.metrics.violations == [] and 1 <= len(quick.rounds) < len(full.rounds)
    out = tmp_path / "plan.npz"
    proc = run_cli("--scenario", "scenarios/paper.yaml", "--time-limit", "0.001", "--out", out)
    assert (
        proc.returncode == 2 and "--time-limit 0.001 s: over before the first round" in proc.stderr
    )
    assert not out.exists()


def test_restarts_in_a_process_pool_never_do_worse_than_one_start(tiny):
    one = solve_scenario(tiny, SolverSettings(refine_rounds=2, restarts=0, workers=1))
    several = solve_scenario(tiny, SolverSettings(refine_rounds=2, restarts=3, workers=2))
    assert several.metrics.violations == []
    assert several.metrics.fairness_weighted_gbit >= one.metrics.fairness_weighted_gbit
    proc = run_cli("--restarts", "-1")
    assert proc.returncode == 2 and "--restarts must be >= 0" in proc.stderr


def test_pruned_starts_leave_the_survivors_refined_as_if_never_paused(tiny):
    # With as many survivors as starts, pruning after two rounds only pauses each start:
    # the same plan as refining every start to the end in one go.
    every = SolverSettings(refine_rounds=4, restarts=2, workers=1, prune_rounds=0)
    paused = SolverSettings(refine_rounds=4, restarts=2, workers=1, prune_rounds=2, survivors=3)
    pruned = SolverSettings(refine_rounds=4, restarts=2, workers=2, prune_rounds=1, survivors=1)
    a, b = solve_scenario(tiny, every), solve_scenario(tiny, paused)
    assert np.array_equal(a.plan.uav_xy, b.plan.uav_xy) and np.array_equal(
        a.plan.power, b.plan.power
    )
    assert a.metrics.fairness_weighted_gbit == b.metrics.fairness_weighted_gbit
    # Pruned, each start shows its rounds: three starts' first round, one start's later ones.
    rounds = [
        (r.start, r.round) for r in solve_scenario(tiny, pruned).rounds if r.block == "refine"
    ]
    assert {s for s, _ in rounds} == {0, 1, 2}
    assert len({s for s, k in rounds if k > rounds[0][1]}) == 1
    # Survivors go on one round at a time, each reported when it ends: with two survivors
    # the later rounds come in round order, both survivors' round k before either's k + 1.
    two = SolverSettings(refine_rounds=4, restarts=2, workers=2, prune_rounds=1, survivors=2)
    logs = [r for r in solve_scenario(tiny, two).rounds if r.block == "refine"]
    later = [r.round for r in logs[3:]]
    assert later == sorted(later) and len({r.start for r in logs[3:]}) == 2
    proc = run_cli("--survivors", "0")
    assert proc.returncode == 2 and "--survivors >= 1" in proc.stderr


def test_a_long_bound_reports_its_progress_and_its_value(tiny, monkeypatch):
    # A clock 3 s further on at each reading: the bound's lines come at least every other
    # report (PROGRESS_SECONDS = 5), and the last one names the value.
    import solvers.bound as bound

    clock = iter(range(0, 10_000, 3))
    monkeypatch.setattr(bound.time, "perf_counter", lambda: float(next(clock)))
    lines = []
    value = bound.certified_bound(tiny, progress=lines.append)
    assert lines[-1].startswith(f"bound: {value.gbit:.1f} Gbit (interference)")
    assert len(lines) >= 2 and all(line.startswith("bound: ") for line in lines)
    assert bound.certified_bound(tiny) == value  # the same without progress


@pytest.mark.parametrize("name", ["Gamma_f", "total"])
def test_a_bound_below_the_plan_it_certifies_fails_loudly(tiny, name):
    from types import SimpleNamespace

    from solvers.bound import certified_bound

    bound = certified_bound(tiny)
    plan = SimpleNamespace(fairness_weighted_gbit=bound.gbit, total_gbit=bound.total_gbit)
    assert certified_bound(tiny, certifies=plan) == bound  # equal is no contradiction
    key = "fairness_weighted_gbit" if name == "Gamma_f" else "total_gbit"
    setattr(plan, key, getattr(plan, key) * 1.001)
    with pytest.raises(RuntimeError, match=rf"on the {name} .* below the plan it certifies"):
        certified_bound(tiny, certifies=plan)


@pytest.mark.parametrize("area", [150.0, 600.0, 2000.0])
def test_the_bounds_partitions_cover_every_distance_and_power(area):
    from solvers.bound import distance_edges, power_edges

    edges = distance_edges(load_scenario(ROOT / "scenarios" / "tiny.yaml").replace(area=area))
    assert edges[0] == 0.0 and (np.diff(edges) > 0).all() and edges[-1] >= area * math.sqrt(2)
    for boxes in (1, 2, 5, 12):
        ladder = power_edges(boxes)
        assert len(ladder) == boxes + 1 and ladder[0] == 0.0 and ladder[-1] == 1.0
        assert (np.diff(ladder) > 0).all()


def test_refinement_adam_is_torchs_adam_bit_for_bit():
    # The gradient block's own Adam: the iterates (and so the plans) of torch.optim.Adam.
    from solvers.refine import Adam

    gen = torch.Generator().manual_seed(0)
    ours = [torch.randn(6, 2, 2, dtype=torch.float64, generator=gen), torch.rand(6, 2).double()]
    theirs = [p.clone().requires_grad_(True) for p in ours]
    adam = Adam(ours, [0.5, 0.02])
    reference = torch.optim.Adam(
        [{"params": [theirs[0]], "lr": 0.5}, {"params": [theirs[1]], "lr": 0.02}], foreach=True
    )
    for _ in range(60):
        grads = [torch.randn(p.shape, dtype=torch.float64, generator=gen) for p in ours]
        adam.step(tuple(grads))
        for p, g in zip(theirs, grads, strict=True):
            p.grad = g.clone()
        reference.step()
    assert all(torch.equal(a, b.detach()) for a, b in zip(ours, theirs, strict=True))
