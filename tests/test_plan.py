"""Plans and the evaluator: violations are found and listed, malformed files are errors."""

import json

import numpy as np
import pytest

from env import Plan, PlanError, Scenario, evaluate_plan, load_plan
from env.plan import Metrics

from .conftest import run_module


def hover_plan(scenario: Scenario) -> Plan:
    start, users = scenario.layout()
    t, m = scenario.horizon, scenario.num_users
    return Plan(
        uav_start=start,
        user_xy=users,
        uav_xy=np.repeat(start[None], t, axis=0),
        association=np.ones((t, m), dtype=int),
        power=np.full((t, m), scenario.p_max),
    )


def test_a_feasible_plan_has_no_violations(tiny):
    metrics = evaluate_plan(tiny, hover_plan(tiny))
    assert isinstance(metrics, Metrics) and metrics.violations == []
    assert metrics.fairness_weighted_gbit > 0
    assert len(metrics.user_throughput_gbit) == tiny.num_users
    assert sum(metrics.user_throughput_gbit) == pytest.approx(metrics.total_gbit)


def test_each_kind_of_violation_is_listed(tiny):
    plan = hover_plan(tiny)
    xy = plan.uav_xy.copy()
    xy[3, 0] += 150.0  # a jump longer than V*tau = 100 m
    xy[4:, 0] = [-20.0, 10.0]  # then outside the area
    power = plan.power.copy()
    power[2, 1] = 0.5
    association = plan.association.copy()
    association[5, 2] = 7
    bad = Plan(plan.uav_start, plan.user_xy + 1.0, xy, association, power)
    metrics = evaluate_plan(tiny, bad)
    kinds = {v.split(":")[0] for v in metrics.violations}
    assert kinds == {"speed", "area", "power", "association", "layout"}
    assert metrics.fairness_weighted_gbit > 0  # still scored


def test_collisions_and_shape_mismatch_are_violations(tiny):
    plan = hover_plan(tiny)
    xy = plan.uav_xy.copy()
    xy[:, 1] = xy[:, 0] + [1.0, 0.0]
    start = plan.uav_start.copy()
    start[1] = start[0] + [1.0, 0.0]
    metrics = evaluate_plan(tiny, Plan(start, plan.user_xy, xy, plan.association, plan.power))
    assert metrics.collisions == tiny.horizon
    assert any(v.startswith("collision") for v in metrics.violations)
    short = evaluate_plan(tiny.replace(horizon=30), plan)
    assert any("horizon = 20, the scenario 30" in v for v in short.violations)


def test_save_load_round_trip(tmp_path, tiny):
    plan = hover_plan(tiny)
    path = tmp_path / "p.npz"
    plan.save(path)
    again = load_plan(path)
    assert np.array_equal(again.uav_xy, plan.uav_xy) and again.spectrum == "shared"
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


@pytest.mark.parametrize(
    "arrays, message",
    [
        ({"uav_xy": np.zeros((20, 3, 2))}, "uav_xy: expected shape [T,2,2]"),
        ({"power": np.zeros((20, 2))}, "power: expected shape [20,3]"),
        ({"power": np.full((20, 3), np.nan)}, "power: contains NaN"),
        ({"association": np.full((20, 3), 0.5)}, "association: expected integers"),
    ],
)
def test_malformed_plans_are_errors(tiny, arrays, message):
    fields = hover_plan(tiny).arrays() | arrays
    with pytest.raises(PlanError) as info:
        Plan(**fields)
    assert message in str(info.value)


def test_unreadable_files_are_errors(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(PlanError, match="not a readable .npz plan"):
        load_plan(junk)
    partial = tmp_path / "partial.npz"
    np.savez(partial, uav_xy=np.zeros((1, 1, 2)))
    with pytest.raises(PlanError, match="missing arrays"):
        load_plan(partial)
    with pytest.raises(PlanError, match="does not exist"):
        load_plan(tmp_path / "nope.npz")


def run_cli(*args):
    return run_module("env.evaluate", *args)


def test_cli_prints_json_and_reports_bad_files(tmp_path, tiny):
    path = tmp_path / "p.npz"
    hover_plan(tiny).save(path)
    proc = run_cli("--scenario", "scenarios/tiny.yaml", "--plan", str(path), "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["violations"] == [] and data["fairness_weighted_gbit"] > 0
    expected = evaluate_plan(tiny, hover_plan(tiny)).fairness_weighted_gbit
    assert data["fairness_weighted_gbit"] == pytest.approx(expected)
    bad = run_cli("--scenario", "scenarios/tiny.yaml", "--plan", str(tmp_path / "none.npz"))
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "does not exist" in bad.stderr


@pytest.mark.parametrize(
    "arrays, message",
    [
        ({"association": np.ones((20, 3), dtype=bool)}, "association: expected integers"),
        ({"power": np.full((20, 3), 0.1 + 0.1j)}, "power: expected real powers"),
        ({"power": np.array(["x"] * 60).reshape(20, 3)}, "got a <U1 array of shape [20, 3]"),
    ],
)
def test_booleans_complex_numbers_and_text_are_refused_without_dumping_them(tiny, arrays, message):
    fields = hover_plan(tiny).arrays() | arrays
    with pytest.raises(PlanError) as info:
        Plan(**fields)
    assert message in str(info.value) and len(str(info.value)) < 200


def test_a_file_that_claims_a_huge_array_is_refused_before_reading_it(tmp_path, tiny):
    import zipfile

    path = tmp_path / "crafted.npz"
    arrays = hover_plan(tiny).arrays()
    del arrays["uav_xy"]
    np.savez(path, **arrays)
    header = {"descr": "<f8", "fortran_order": False, "shape": (200_000, 100_000, 2)}
    with zipfile.ZipFile(path, "a") as archive, archive.open("uav_xy.npy", "w") as member:
        np.lib.format.write_array_header_1_0(member, header)
        member.write(b"\0" * 64)  # 1 KB on disk, 298 GiB if read
    with pytest.raises(PlanError, match="claims shape \\[200000, 100000, 2\\]"):
        load_plan(path, tiny)
    with pytest.raises(PlanError, match="more than the largest allowed plan"):
        load_plan(path)


def test_cli_exit_status_says_whether_the_plan_is_feasible(tmp_path, tiny):
    plan = hover_plan(tiny)
    bad = Plan(**(plan.arrays() | {"power": np.full(plan.power.shape, 10.0)}))
    bad.save(tmp_path / "bad.npz")
    proc = run_cli("--scenario", "scenarios/tiny.yaml", "--plan", str(tmp_path / "bad.npz"))
    assert proc.returncode == 1 and "power: outside [0, Pmax" in proc.stdout
    # Without --scenario a plan would be scored against some other scenario: refused.
    plan.save(tmp_path / "p.npz")
    proc = run_cli("--plan", str(tmp_path / "p.npz"))
    assert proc.returncode == 2 and "--scenario" in proc.stderr
    # Another scenario's plan, smaller or larger, is refused before its data is read.
    proc = run_cli("--scenario", "scenarios/paper.yaml", "--plan", str(tmp_path / "p.npz"))
    assert proc.returncode == 2 and proc.stdout == ""
    assert "uav_start claims shape [2, 2], but a plan of this scenario has [4, 2]" in proc.stderr
    hover_plan(tiny.replace(horizon=30)).save(tmp_path / "long.npz")
    proc = run_cli("--scenario", "scenarios/tiny.yaml", "--plan", str(tmp_path / "long.npz"))
    assert proc.returncode == 2 and "uav_xy claims shape [30, 2, 2]" in proc.stderr


def test_the_cli_scores_a_folder_of_plans_each_against_its_seeds_layout(tmp_path, tiny):
    folder = tmp_path / "plans"
    for seed in (0, 1):
        hover_plan(tiny.replace(seed=seed)).save(folder / f"plan_seed{seed}.npz")
    proc = run_cli("--scenario", "scenarios/tiny.yaml", "--plans", folder, "--json")
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [r["seed"] for r in rows] == [0, 1] and all(r["violations"] == [] for r in rows)
    for row in rows:
        expected = evaluate_plan(
            tiny.replace(seed=row["seed"]), hover_plan(tiny.replace(seed=row["seed"]))
        )
        assert row["fairness_weighted_gbit"] == expected.fairness_weighted_gbit
    text = run_cli("--scenario", "scenarios/tiny.yaml", "--plans", folder, "--seeds", "1")
    assert text.returncode == 0 and text.stdout.startswith("seed 1: Gamma_f")
    # A plan checked against another seed's layout breaks the layout constraint.
    other = run_cli(
        "--scenario", "scenarios/tiny.yaml", "--plan", folder / "plan_seed0.npz", "--seed", 1
    )
    assert other.returncode == 1 and "layout: uav_start differs" in other.stdout
    for extra, message in (
        (("--plans", folder, "--seeds", "0-2"), "no plan_seed<K>.npz for seeds [2]"),
        (("--plans", tmp_path / "none"), "--plans: no folder"),
        (("--plan", folder / "plan_seed0.npz", "--seeds", "0"), "--seeds: goes with --plans"),
        (("--plans", folder, "--seed", "0"), "--seed: goes with --plan P"),
    ):
        proc = run_cli("--scenario", "scenarios/tiny.yaml", *extra)
        assert proc.returncode == 2 and message in proc.stderr, (extra, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1
