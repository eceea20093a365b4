"""The comparison on tiny: every method and column, JSON, zero self-gap, figures, feasibility,
and both notebooks executed."""

import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from experiments.compare import (
    COLUMNS,
    RULE,
    RULE_FULL,
    SOLVER,
    run_comparison,
    write_outputs,
)
from marl.train import Trainer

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


def test_compare_cli_on_tiny_with_two_seeds(tiny_checkpoint, tmp_path):
    out = tmp_path / "cmp"
    proc = run_module(
        "experiments.compare",
        "--scenario",
        "scenarios/tiny.yaml",
        "--seeds",
        "0-1",
        "--checkpoint",
        str(tiny_checkpoint),
        "--out",
        str(out),
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    summary = report["summary"]
    methods = {SOLVER, RULE, RULE_FULL, "hc_qmix_tapc_tiny", "hover_centres", "hover_start"}
    assert set(summary) == methods
    for method in methods:
        for col in COLUMNS:
            assert set(summary[method][col]) == {"mean", "std", "min", "max"}
    assert summary[SOLVER]["gap_to_solver"]["mean"] == 0.0
    assert summary[SOLVER]["gap_to_solver"]["max"] == 0.0
    assert summary[SOLVER]["solver_wall_s"]["mean"] > 0
    assert summary["hc_qmix_tapc_tiny"]["slot_latency_us"] > 0
    assert (
        summary[RULE]["plans_with_violations"] == summary[RULE_FULL]["plans_with_violations"] == 0
    )
    assert summary["hc_qmix_tapc_tiny"]["solver_time_over_slot_decision"] > 0
    training = summary["hc_qmix_tapc_tiny"]["training"]
    assert (training["algo"], training["scheme"], training["episodes"]) == ("hc_qmix", "tapc", 8)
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
    comparison = run_comparison(tiny, [0, 1], {"marl": tiny_checkpoint})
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
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")  # stripped in git
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}
    ).execute()
    assert any(c.get("outputs") for c in nb.cells if c.cell_type == "code")
    assert os.listdir(tmp_path / "nb")
