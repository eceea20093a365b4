"""The BCD/SCA solver: valid surrogates, monotone blocks, feasible plans, recovery, the bound."""

import json

import cvxpy as cp
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from env import UplinkEnv, evaluate_plan, load_plan, load_scenario
from policies.reference import cluster_users, hover_at_centres_plan, hover_at_start_plan
from solvers import convex
from solvers.association import ASSOCIATIONS, candidate_trajectories, matching
from solvers.bcd import solve_scenario, surrogate_value
from solvers.bound import upper_bound_gbit
from solvers.convex import BlockStats
from solvers.links import LinkPlan, link_rates
from solvers.power import build_power_block, power_step
from solvers.settings import SolverSettings
from solvers.trajectory import KM, build_trajectory_block, trajectory_step

from .conftest import ROOT, run_module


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


def test_every_plan_stays_below_the_bound(tiny):
    bound = upper_bound_gbit(tiny)
    env = UplinkEnv(tiny.replace(horizon=tiny.horizon), num_envs=8)
    start, users = tiny.layout()
    env.reset(seed=0, uav_start=start, user_xy=users)
    gen = torch.Generator().manual_seed(0)
    for _ in range(tiny.horizon):
        env.step(
            torch.randint(4, (8, tiny.num_uavs), generator=gen),
            torch.randint(env.layout.num_user_actions, (8, tiny.num_users), generator=gen),
        )
    values = [evaluate_plan(tiny, env.plan(b)).fairness_weighted_gbit for b in range(8)]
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
    assert "round 1:" in proc.stderr  # progress goes to stderr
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
    objective = Objective(tiny, users, start)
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
    before, _ = refine_module.exact_value(tiny, links, start, users)
    limit = refine_module.MAX_ENUMERATED
    refine_module.MAX_ENUMERATED = limit if enumerate_all else 1  # the assignment fallback
    try:
        after_links = refine_module.schedule_block(tiny, links, start, users)
    finally:
        refine_module.MAX_ENUMERATED = limit
    after, feasible = refine_module.exact_value(tiny, after_links, start, users)
    assert feasible and after >= before


def test_refinement_beats_bcd_alone_stays_feasible_and_below_the_bound(tiny):
    alone = solve_scenario(tiny, SolverSettings(refine_rounds=0))
    refined = solve_scenario(tiny, SolverSettings(refine_rounds=3))
    assert refined.metrics.violations == []
    assert refined.metrics.fairness_weighted_gbit > alone.metrics.fairness_weighted_gbit
    assert refined.metrics.fairness_weighted_gbit <= upper_bound_gbit(tiny)
    assert any(r.block == "refine" for r in refined.rounds)
