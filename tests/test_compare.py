"""The comparison on tiny: every method and column, JSON, zero self-gap, figures, feasibility,
and both notebooks executed."""

import base64
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from env import evaluate_plan, load_plan
from experiments.comparison import (
    COLUMNS,
    RULE,
    RULE_FULL,
    SOLVER,
    SOLVER_AGENTS,
    run_comparison,
    write_outputs,
)
from marl.trainer import Trainer
from policies.reference import hover_at_start_plan
from solvers.settings import SolverSettings

from .conftest import ROOT, run_module, small_config


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    run = tmp_path_factory.mktemp("ckpt")
    cfg = small_config(run, episodes=8, buffer_episodes=16, eval_episodes=2)
    Trainer(cfg).run()
    shipped = run / "checkpoints"
    shipped.mkdir()
    (run / "run" / "checkpoint.pt").rename(shipped / "hc_qmix_tapc_tiny.pt")
    return shipped / "hc_qmix_tapc_tiny.pt"


def test_compare_cli_on_tiny_with_two_seeds(tiny_checkpoint, tiny, tmp_path):
    # The README's example rows: a user's distributed policy and a user's own optimizer's plans.
    mine = tmp_path / "mine"
    optimizer = [sys.executable, "examples/my_optimizer.py", "--scenario", "scenarios/tiny.yaml"]
    written = subprocess.run(
        [*optimizer, "--seeds", "0-1", "--out", str(mine)], cwd=ROOT, capture_output=True
    )
    assert written.returncode == 0, written.stderr
    out = tmp_path / "cmp"
    proc = run_module(
        "experiments.compare",
        "--scenario",
        "scenarios/tiny.yaml",
        "--seeds",
        "0-1",
        "--checkpoint",
        str(tiny_checkpoint),
        "--policy",
        "greedy=examples/greedy.py:make",
        "--plans",
        f"mine={mine}",
        "--solver-restarts",
        "0",
        "--out",
        str(out),
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    summary = report["summary"]
    methods = {SOLVER, RULE, RULE_FULL, "hc_qmix_tapc_tiny", "hover_centres", "hover_start"}
    methods |= {"greedy", "mine", SOLVER_AGENTS}
    assert set(summary) == methods
    for method in methods:
        for col in COLUMNS:
            assert set(summary[method][col]) == {"mean", "std", "min", "max"}
    assert summary[SOLVER]["gap_to_solver"]["mean"] == 0.0
    assert summary[SOLVER]["gap_to_solver"]["max"] == 0.0
    assert summary[SOLVER]["solver_wall_s"]["mean"] > 0
    assert summary[SOLVER]["solver_cpu_s"]["mean"] > 0
    assert summary[SOLVER]["solver_processes"] == 1  # no restarts: no worker pool
    # The same-action-space reference: a plan the agents could play, its own gap column.
    assert summary[SOLVER_AGENTS]["gap_to_agents"]["max"] == 0.0
    assert summary[SOLVER_AGENTS]["agents_wall_s"]["mean"] > 0
    assert summary[SOLVER_AGENTS]["plans_with_violations"] == 0
    rows = {(r["method"], r["seed"]): r for r in report["rows"]}
    for (_, seed), row in rows.items():
        agents = rows[(SOLVER_AGENTS, seed)]["fairness_weighted_gbit"]
        assert row["gap_to_agents"] == pytest.approx(1 - row["fairness_weighted_gbit"] / agents)
    for distributed in ("hc_qmix_tapc_tiny", RULE, RULE_FULL, "greedy"):
        entry = summary[distributed]
        assert 0 < entry["agent_latency_us"] <= entry["slot_latency_us"]
        assert entry["solver_cpu_over_slot_decision"] > 0
    assert "agent_latency_us" not in summary["mine"]  # a centralized plan has no decisions
    own = [r for r in report["rows"] if r["method"] == "mine"]
    for row in own:
        plan = load_plan(mine / f"plan_seed{row['seed']}.npz")
        expected = evaluate_plan(tiny.replace(seed=row["seed"]), plan).fairness_weighted_gbit
        assert row["fairness_weighted_gbit"] == expected
    assert (
        summary[RULE]["plans_with_violations"] == summary[RULE_FULL]["plans_with_violations"] == 0
    )
    training = summary["hc_qmix_tapc_tiny"]["training"]
    assert (training["algo"], training["scheme"], training["episodes"]) == ("hc_qmix", "tapc", 8)
    assert training["members"] == 1
    assert training["minutes"] > 0
    assert len(report["rows"]) == 2 * len(methods)
    for name in (
        "per_seed.csv",
        "summary.csv",
        "comparison.json",
        "trajectories.png",
        "association_power.png",
        "gaps.png",
        "timing.png",
    ):
        assert (out / name).stat().st_size > 0
    assert "seed 0: BCD/SCA" in proc.stderr  # progress shown


def test_every_plan_of_the_comparison_is_feasible(tiny_checkpoint, tiny, tmp_path):
    quick = SolverSettings(restarts=0, refine_rounds=2)  # plumbing, not the solver's quality
    comparison = run_comparison(tiny, [0, 1], {"marl": tiny_checkpoint}, quick)
    for method, per_seed in comparison.metrics.items():
        for seed, metrics in per_seed.items():
            if method == "marl":
                # An untrained policy may bring UAVs together; nothing else may be broken.
                assert all(v.startswith("collision") for v in metrics.violations), (
                    metrics.violations
                )
            else:
                assert metrics.violations == [], (method, seed, metrics.violations)
    files = write_outputs(comparison, tmp_path / "out")
    assert all(Path(p).is_file() for p in files.values())


@pytest.mark.parametrize("name", ["gap_and_latency", "paper_figures"])
def test_notebooks_execute(name, tiny_checkpoint, tmp_path, monkeypatch):
    monkeypatch.setenv("UPLINK_SCENARIO", str(ROOT / "scenarios" / "tiny.yaml"))
    monkeypatch.setenv("UPLINK_SEEDS", "0-1")
    monkeypatch.setenv("UPLINK_CHECKPOINT", str(tiny_checkpoint))
    monkeypatch.setenv("UPLINK_OUT", str(tmp_path / "nb"))
    nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
    for cell in nb.cells:  # run from scratch, not on top of the stored outputs
        if cell.cell_type == "code":
            cell.outputs = []
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}
    ).execute()
    assert all(c.get("outputs") for c in nb.cells if c.cell_type == "code")
    assert os.listdir(tmp_path / "nb")


def _executor():
    spec = importlib.util.spec_from_file_location("execute", ROOT / "notebooks" / "execute.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", ["gap_and_latency", "paper_figures"])
def test_notebooks_are_stored_with_their_outputs_and_figures(name):
    nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.get("outputs") for c in code), "a code cell has no output"
    images = [o for c in code for o in c.outputs if "image/png" in o.get("data", {})]
    assert images, "no figure is stored"


def test_the_freshness_check_sees_a_changed_output_but_not_a_changed_duration():
    import copy

    executor = _executor()
    stored = nbformat.read(ROOT / "notebooks" / "gap_and_latency.ipynb", as_version=4)
    assert executor.first_difference(stored, copy.deepcopy(stored)) is None

    def code(notebook):
        return [c for c in notebook.cells if c.cell_type == "code"]

    timed = copy.deepcopy(stored)
    stream = code(timed)[1].outputs[0]  # "seed 0: BCD/SCA 250.3 Gbit in 17.32 s (bound ...)"
    assert executor.DURATION.search(stream.text)
    stream.text = executor.DURATION.sub("999.99 s", stream.text)
    assert executor.first_difference(stored, timed) is None
    stale = copy.deepcopy(stored)
    code(stale)[1].outputs[0].text = stream.text.replace("BCD/SCA 2", "BCD/SCA 1", 1)
    assert executor.first_difference(stored, stale).startswith("code cell 2: stored 'seed 0")
    smaller = copy.deepcopy(stored)
    figure = next(o for o in code(smaller)[2].outputs if "image/png" in o.get("data", {}))
    figure.data["image/png"] = base64.b64encode(_png(8, 8)).decode()
    assert executor.first_difference(stored, smaller).startswith("code cell 3")


def _png(width: int, height: int) -> bytes:
    """The first bytes of a PNG of that size: signature and IHDR chunk, all `shown` reads."""
    import struct

    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I4sII", 13, b"IHDR", width, height) + bytes(5)


def test_the_notebook_executor_answers_help_and_names_an_unknown_notebook():
    script = str(ROOT / "notebooks" / "execute.py")
    proc = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "--check" in proc.stdout
    proc = subprocess.run([sys.executable, script, "nope"], capture_output=True, text=True)
    assert proc.returncode == 2 and "unknown notebook 'nope'" in proc.stderr


def test_a_policy_of_another_scenario_says_what_to_do_and_no_marl_runs_without_one(tmp_path):
    args = ["--scenario", "scenarios/tiny.yaml", "--seeds", "0", "--out", str(tmp_path)]
    args += ["--solver-restarts", "0"]
    proc = run_module("experiments.compare", *args)  # the shipped policy is for the paper's
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "num_uavs" in proc.stderr and "--checkpoint" in proc.stderr
    assert "--no-marl" in proc.stderr
    proc = run_module("experiments.compare", *args, "--no-marl", "--json")
    assert proc.returncode == 0, proc.stderr
    assert set(json.loads(proc.stdout)["summary"]) == {
        SOLVER, SOLVER_AGENTS, RULE, RULE_FULL, "hover_centres", "hover_start"
    }  # fmt: skip


def test_bad_policies_and_plans_are_one_line_before_anything_is_solved(tiny, tmp_path):
    def write_plans(scenario, seeds, folder):
        for seed in seeds:
            sc = scenario.replace(seed=seed)
            hover_at_start_plan(sc).save(folder / f"plan_seed{seed}.npz")

    plans = tmp_path / "plans"
    write_plans(tiny, [0], plans)
    paper = tmp_path / "paper"
    write_plans(tiny.replace(num_uavs=3), [0, 1], paper)
    bad = tmp_path / "bad.py"
    bad.write_text("def make(scenario):\n    return object()\n")
    out = tmp_path / "out"
    args = ["--scenario", "scenarios/tiny.yaml", "--seeds", "0-1", "--no-marl", "--out", out]
    for extra, message in (
        (("--plans", f"mine={plans}"), "no plan_seed<K>.npz for seeds [1]"),
        (("--plans", f"mine={paper}"), "uav_start claims shape [3, 2]"),
        (("--plans", f"bcd_sca={paper}"), "the row name 'bcd_sca' is taken"),
        (("--plans", str(plans)), "expected NAME=DIR"),
        (("--policy", f"{bad}:make"), "policy bad: object lacks scheme and agent"),
        (
            ("--policy", "greedy=examples/greedy.py:make", "--policy", "greedy=rule"),
            "already given",
        ),
    ):
        proc = run_module("experiments.compare", *args, *extra)
        assert proc.returncode == 2, (extra, proc.stderr)
        assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
        assert not out.exists()


def test_any_plan_file_is_drawn(tmp_path):
    plan = tmp_path / "plan.npz"
    assert (
        run_module(
            "solvers.bcd_sca", "--scenario", "scenarios/tiny.yaml", "--restarts", 0, "--out", plan
        ).returncode
        == 0
    )
    proc = run_module(
        "experiments.plot", "--scenario", "scenarios/tiny.yaml", "--plan", plan, "--out", tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("trajectories.png", "association_power.png"):
        assert (tmp_path / name).stat().st_size > 10_000
