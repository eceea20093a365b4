"""experiments.sweep (Figures 6-8): every task stored once, a SIGKILLed sweep resumed on both
backends to the same table as an uninterrupted one, failures recorded, bad input refused."""

import csv
import json
import signal
import subprocess
import sys
import time

import pytest

from experiments.sweep import summarize
from experiments.sweep_grid import FIGURES, build_tasks

from .conftest import ROOT, run_module

# A tiny grid: U = 1 (TC only) and U = 2 (TAPC, TC), two layouts, MARL trained 8 episodes.
GRID = [
    "--figure", "6", "--scenario", "scenarios/tiny.yaml", "--values", "1,2", "--seeds", "2",
    "--schemes", "tapc,tc", "--budget-episodes", "8", "--workers", "2",
]  # fmt: skip
TASKS = 3 * 3 * 2 + 3  # (solver, hover, rule) x 3 (point, scheme) x 2 layouts + 3 MARL
# Its point U = 2 under TC alone, for the resumes: the same tasks, so the same rows.
POINT = [
    "--figure", "6", "--scenario", "scenarios/tiny.yaml", "--values", "2", "--seeds", "2",
    "--schemes", "tc", "--budget-episodes", "8", "--workers", "2",
]  # fmt: skip
POINT_TASKS = 3 * 2 + 1


def table(out):
    """The summary without the columns that measure wall time."""
    rows = list(csv.DictReader(open(out / "summary.csv")))
    return [{k: v for k, v in r.items() if k != "training_minutes"} for r in rows]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "fig6"
    proc = run_module("experiments.sweep", *GRID, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out


def test_a_sweep_stores_one_result_per_task_and_draws_the_figure(uninterrupted):
    results = sorted((uninterrupted / "tasks").glob("*.json"))
    assert len(results) == TASKS
    rows = table(uninterrupted)
    assert {(r["value"], r["scheme"]) for r in rows} == {
        ("1.0", "tc"),
        ("2.0", "tapc"),
        ("2.0", "tc"),
    }
    assert {r["method"] for r in rows} == {"solver", "hover", "rule", "marl"}
    for r in rows:
        assert int(r["layouts"]) == 2  # every method on the same two layouts
        if r["method"] == "solver":
            assert float(r["bound_gbit_mean"]) >= float(r["fairness_weighted_gbit_mean"])
            assert float(r["gap_to_solver"]) == 0.0
    marl = json.loads(next((uninterrupted / "tasks").glob("*marl*")).read_text())
    assert marl["training"]["episodes"] == 8 and [x["seed"] for x in marl["layouts"]] == [0, 1]
    assert (uninterrupted / "fig6.png").stat().st_size > 0
    summary = json.loads((uninterrupted / "summary.json").read_text())
    assert summary["failures"] == {} and summary["budget"]["budget_episodes"] == 8


def _kill_then_resume(out, backend: str):
    command = [sys.executable, "-m", "experiments.sweep", *POINT, "--out", str(out)]
    command += ["--backend", backend]
    proc = subprocess.Popen(command, cwd=ROOT, stderr=subprocess.DEVNULL)
    tasks = out / "tasks"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and len(list(tasks.glob("*.json"))) < 3:
        assert proc.poll() is None, "the sweep ended before it could be killed"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = {p.name: (p.stat().st_mtime_ns, p.read_text()) for p in tasks.glob("*.json")}
    assert 3 <= len(before) < POINT_TASKS
    again = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert f"{POINT_TASKS} tasks, {len(before)} already done" in again.stderr
    after = {p.name: (p.stat().st_mtime_ns, p.read_text()) for p in tasks.glob("*.json")}
    assert len(after) == POINT_TASKS
    assert all(after[name] == kept for name, kept in before.items())  # none redone
    return again


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_a_killed_sweep_resumes_to_the_uninterrupted_table(tmp_path, uninterrupted, backend):
    _kill_then_resume(tmp_path / "fig6", backend)
    point = [r for r in table(uninterrupted) if (r["value"], r["scheme"]) == ("2.0", "tc")]
    assert table(tmp_path / "fig6") == point


def test_a_failing_task_is_retried_once_recorded_and_does_not_sink_the_sweep(tmp_path):
    # 3 UAVs x 10,000 slots is past the solver's 20,000 UAV-slots: the solver task fails,
    # the hover task of the same point succeeds.
    base = tmp_path / "long.yaml"
    tiny = (ROOT / "scenarios" / "tiny.yaml").read_text()
    base.write_text(tiny.replace("horizon: 20", "horizon: 10000"))
    args = ["--figure", "6", "--scenario", base, "--values", "3", "--seeds", "1"]
    args += ["--schemes", "tc", "--methods", "solver,hover", "--out", tmp_path / "out"]
    proc = run_module("experiments.sweep", *args)
    assert proc.returncode == 1
    assert "failed: num_uavs=3__tc__solver__seed0: SolverInputError" in proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert list(summary["failures"]) == ["num_uavs=3__tc__solver__seed0"]
    assert [r["method"] for r in summary["rows"]] == ["hover"]
    failed = json.loads(
        (tmp_path / "out" / "tasks" / "num_uavs=3__tc__solver__seed0.json").read_text()
    )
    assert failed["status"] == "failed" and failed["attempts"] == 2
    again = run_module("experiments.sweep", *args)  # a failure is tried again, not skipped
    assert "2 tasks, 1 already done, 1 to run" in again.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--figure", "9"], "invalid choice: '9'"),
        (["--figure", "6", "--schemes", "tapc,ofdma"], "--schemes: unknown value ofdma"),
        (["--figure", "7", "--methods", "solver,oracle"], "--methods: unknown value oracle"),
        (["--figure", "8", "--budget-minutes", "0"], "--budget-minutes: must be > 0"),
        (["--figure", "8", "--budget-episodes", "-3"], "--budget-episodes: must be >= 1"),
        (["--figure", "6", "--values", "100"], "--values 100: num_uavs: must be in [1, 64]"),
        (
            ["--figure", "6", "--backend", "ray", "--address", "127.0.0.1:9"],
            "--address 127.0.0.1:9: no Ray cluster answers there",
        ),
        (["--figure", "6", "--address", "127.0.0.1:9"], "--address: only with --backend ray"),
    ],
)
def test_bad_input_is_one_line_and_starts_no_task(tmp_path, args, message):
    proc = run_module("experiments.sweep", *args, "--out", tmp_path / "out")
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_a_folder_keeps_its_budget(uninterrupted):
    proc = run_module(
        "experiments.sweep", *GRID[:-4], "--budget-episodes", "16", "--out", uninterrupted
    )
    assert proc.returncode == 2
    assert "holds another sweep (budget" in proc.stderr and "use another --out" in proc.stderr


def test_the_figures_grids_and_the_one_uav_rule():
    tasks = build_tasks(FIGURES["6"], (1, 2), ("tapc", "tc"), ("solver", "marl"), 3, 1)
    assert [t.method for t in tasks[:3]] == ["marl"] * 3  # the longest first
    assert {t.scheme for t in tasks if t.value == 1} == {"tc"}
    assert len(tasks) == 3 + 3 * 3
    assert FIGURES["8"].point(0.3) == {"num_uavs": 4, "num_users": 5, "p_max": 0.3}
    assert FIGURES["7"].point(6) == {"num_uavs": 2, "num_users": 6}


def test_the_gap_pairs_each_method_with_the_solver_on_the_same_layouts():
    def result(method, layouts, **extra):
        rows = [
            {"seed": s, "fairness_weighted_gbit": g, "total_gbit": g, "final_jain": 1.0,
             "violations": 0}
            for s, g in layouts
        ]  # fmt: skip
        return {"value": 2, "scheme": "tc", "method": method, "status": "ok", "layouts": rows,
                **extra}  # fmt: skip

    results = {
        "s0": result("solver", [(0, 100.0)], bound_gbit=200.0, bound_kind="interference"),
        "s1": result("solver", [(1, 300.0)], bound_gbit=400.0, bound_kind="interference"),
        # MARL scored on layouts 0-2; layout 2 has no solver plan, so it is left out of the gap.
        "m": result(
            "marl", [(0, 50.0), (1, 150.0), (2, 999.0)], training={"minutes": 1.0, "episodes": 8}
        ),  # fmt: skip
        "f": {"value": 2, "scheme": "tc", "method": "rule", "status": "failed"},
    }
    rows = {r["method"]: r for r in summarize(results)}
    assert set(rows) == {"solver", "marl"}
    assert rows["marl"]["gap_to_solver"] == pytest.approx(0.5)
    assert rows["solver"]["bound_gbit_mean"] == 300.0 and rows["marl"]["layouts"] == 3
    assert rows["solver"]["certified_gap"] == pytest.approx(1 - 200.0 / 300.0)
