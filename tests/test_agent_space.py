"""Plans in the agents' own action space (solvers.agent_space, --action-space agents)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from env import UplinkEnv, evaluate_plan
from env.physics import DIRECTIONS
from solvers.agent_space import AgentSpaceRefiner, action_space_violations, best_path
from solvers.bcd import solve_scenario
from solvers.schemes import rules_of
from solvers.settings import SolverSettings
from tests.conftest import run_module

FAST = {"restarts": 0, "refine_rounds": 2, "workers": 1}


@pytest.fixture(scope="module")
def agents_result(tiny):
    return solve_scenario(tiny, SolverSettings(action_space="agents", **FAST))


def actions_of(scenario, plan):
    """The UAV and GU actions [T,U], [T,M] (TAPC) that play `plan`, or an error if none do."""
    steps = np.diff(np.concatenate([plan.uav_start[None], plan.uav_xy]), axis=0)
    table = np.array(DIRECTIONS[:4]) * scenario.step_length
    uav = np.abs(steps[..., None, :] - table).max(-1).argmin(-1)
    assert np.allclose(table[uav], steps, atol=1e-6)
    levels = np.asarray(scenario.power_values)
    level = np.abs(plan.power[..., None] - levels).argmin(-1)
    return uav, plan.association * scenario.power_levels + level


def test_the_agents_plan_is_played_by_the_env_to_the_same_gamma_f(tiny, agents_result):
    plan, metrics = agents_result.plan, agents_result.metrics
    assert metrics.feasible and action_space_violations(tiny, plan) == []
    uav, user = actions_of(tiny, plan)
    env = UplinkEnv(tiny, 1, "tapc", dtype=torch.float64)
    env.reset(uav_start=plan.uav_start, user_xy=plan.user_xy)
    for t in range(tiny.horizon):
        env.step(torch.as_tensor(uav[t : t + 1]), torch.as_tensor(user[t : t + 1]))
    assert float(env.fairness_weighted[0]) / 1e9 == pytest.approx(
        metrics.fairness_weighted_gbit, rel=1e-9
    )
    np.testing.assert_allclose(env.plan(0).uav_xy, plan.uav_xy, atol=1e-9)


def test_the_relaxed_plan_is_kept_beside_it_and_is_outside_the_agents_space(tiny, agents_result):
    relaxed = agents_result.relaxed_plan
    assert relaxed is not None and agents_result.relaxed_metrics.feasible
    found = action_space_violations(tiny, relaxed)
    assert found and "not one of the agents' moves" in found[0]
    stats = agents_result.stats()
    assert (
        stats["relaxed_fairness_weighted_gbit"]
        == agents_result.relaxed_metrics.fairness_weighted_gbit
    )
    assert any(r["block"] == "agents" for r in stats["history"])


def test_refining_in_the_agents_space_never_loses_on_the_projection(tiny):
    relaxed = solve_scenario(tiny, SolverSettings(**FAST))
    uav_start, users = tiny.layout()
    refiner = AgentSpaceRefiner(tiny, uav_start, users, rules_of("tapc"))
    projected = refiner.project(relaxed.links)
    refined = refiner.refine(projected)
    assert refiner.value(projected) > 0
    assert refiner.value(refined) >= refiner.value(projected)


@pytest.mark.parametrize("hover", [False, True])
def test_best_path_is_the_best_of_every_move_sequence(hover):
    rng = np.random.default_rng(3)
    score = rng.normal(size=(4, 3, 3))
    score[1, 0, 0] = -np.inf  # a forbidden cell
    origin = (1, 1)
    path = best_path(score, origin, hover)
    options = DIRECTIONS[: 5 if hover else 4]
    best = -np.inf
    for seq in itertools.product(range(len(options)), repeat=4):
        cell, total = origin, 0.0
        for t, k in enumerate(seq):
            cell = (cell[0] + int(options[k][0]), cell[1] + int(options[k][1]))
            if not (0 <= cell[0] < 3 and 0 <= cell[1] < 3):
                total = -np.inf
                break
            total += score[t][cell]
        best = max(best, total)
    assert sum(score[t][tuple(c)] for t, c in enumerate(path)) == pytest.approx(best)


@pytest.mark.parametrize("scheme", ["tapc", "fdma_tac"])
def test_a_uavs_position_changes_only_its_own_links_rate(tiny, scheme):
    """The separability the path block rests on: with the matching and powers fixed, the rate
    of UAV u's link at each lattice cell, everything else as planned, is what the evaluator
    gives for the plan with UAV u moved there, and no other GU's rate changes (shared band
    and FDMA)."""
    uav_start, users = tiny.layout()
    rules = rules_of(scheme)
    refiner = AgentSpaceRefiner(tiny, uav_start, users, rules)
    links = solve_scenario(tiny, SolverSettings(scheme=scheme, **FAST)).links
    u = int(np.argmax((links.served >= 0).sum(0)))
    points = refiner.lattices[u].points[::7]
    own = refiner._link_rates(links, u, points)
    base = evaluate_plan(tiny, rules.plan(tiny, links, uav_start, users)).rates
    for i in (0, len(points) // 2, len(points) - 1):
        moved = links.copy()
        moved.uav_xy[:, u] = points[i]
        rates = evaluate_plan(tiny, rules.plan(tiny, moved, uav_start, users)).rates
        m = links.served[:, u]
        served = m >= 0
        np.testing.assert_allclose(rates[served, m[served]], own[served, i], rtol=1e-9)
        others = np.ones_like(rates, dtype=bool)
        others[np.nonzero(served)[0], m[served]] = False
        np.testing.assert_allclose(rates[others], base[others], rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("scheme", ["tpc", "tc", "fdma_tac"])
def test_every_scheme_plans_in_the_agents_space(tiny, scheme):
    """Under a fixed association (TPC, TC) the matching follows the paths; under fixed powers
    (TC, FDMA-TAC) every link stays at Pmax, the top level."""
    result = solve_scenario(tiny, SolverSettings(scheme=scheme, action_space="agents", **FAST))
    assert result.metrics.feasible and action_space_violations(tiny, result.plan) == []
    assert result.metrics.fairness_weighted_gbit > 0


def test_action_space_violations_name_the_step_and_the_power(tiny, agents_result):
    plan = agents_result.plan
    bad_xy = plan.uav_xy.copy()
    bad_xy[3:, 0] += np.array([30.0, 0.0])  # one step of 30 m more
    bad_power = plan.power.copy()
    bad_power[5, 1] = 0.37 * tiny.p_max
    bad = type(plan)(plan.uav_start, plan.user_xy, bad_xy, plan.association, bad_power)
    found = action_space_violations(tiny, bad)
    assert any(f.startswith("slot 4: UAV 0 moves") for f in found)
    assert any(f.startswith("slot 6: GU 1 transmits") and "levels" in f for f in found)


def test_the_command_line_plans_in_the_agents_space(tmp_path):
    out = tmp_path / "plan.npz"
    proc = run_module(
        "solvers.bcd_sca",
        "--scenario",
        "scenarios/tiny.yaml",
        "--action-space",
        "agents",
        "--restarts",
        "0",
        "--refine-rounds",
        "1",
        "--out",
        out,
    )
    assert proc.returncode == 0, proc.stderr
    assert "in the agents' action space, from the relaxed plan's" in proc.stdout
    assert "(agents): Gamma_f" in proc.stderr
