"""experiments.curves draws Figure 3(b) from real (tiny) training runs."""

import csv
import json
import signal
import subprocess
import sys
import time

from marl.run_dir import RunLock

from .conftest import ROOT, run_module


def test_curves_for_every_scheme_on_tiny(tmp_path):
    proc = run_module(
        "experiments.curves",
        "--figure",
        "3b",
        "--budget-episodes",
        "8",
        "--seeds",
        "1",
        "--jobs",
        "2",
        "--scenario",
        "scenarios/tiny.yaml",
        "--eval-every-episodes",
        "4",
        "--out",
        str(tmp_path),
    )
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "figure3b"
    assert (out / "curves.png").stat().st_size > 0
    rows = list(csv.DictReader(open(out / "curves.csv")))
    assert {r["method"] for r in rows} == {
        "hc_qmix_tapc",
        "hc_qmix_tpc",
        "hc_qmix_tc",
        "hc_qmix_fdma_tac",
    }
    summary = json.loads((out / "summary.json").read_text())["methods"]
    assert all(s["episodes_mean"] == 8 for s in summary.values())


def test_curves_rejects_an_unknown_figure():
    proc = run_module("experiments.curves", "--figure", "9")
    assert proc.returncode == 2 and "invalid choice: '9'" in proc.stderr


def test_curves_names_bad_input_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("num_uavs: 0\n")
    for args, message in (
        (["--budget-minutes", "0"], "--budget-minutes: must be > 0"),
        (["--scenario", str(bad)], "num_uavs: must be in [1, 64]"),
    ):
        proc = run_module("experiments.curves", "--figure", "3b", "--out", tmp_path, *args)
        assert proc.returncode == 2 and message in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "figure3b" / "runs").exists()  # no training was started


def test_curves_reports_progress_and_sigterm_ends_its_trainings(tmp_path):
    command = [sys.executable, "-m", "experiments.curves", "--figure", "3b", "--seeds", "1"]
    command += ["--jobs", "2", "--budget-minutes", "5", "--scenario", "scenarios/tiny.yaml"]
    command += ["--out", str(tmp_path)]
    proc = subprocess.Popen(command, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    runs = tmp_path / "figure3b" / "runs"
    locks = [runs / "hc_qmix_tapc_seed0" / ".lock", runs / "hc_qmix_tpc_seed0" / ".lock"]
    deadline = time.monotonic() + 120
    while not all(lock.exists() and lock.stat().st_size for lock in locks):
        assert time.monotonic() < deadline, "the trainings did not start"
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "started hc_qmix_tpc seed 0" in stderr
    for lock in locks:  # a lock that can be taken has no living holder
        RunLock(lock.parent).release()


def test_curves_prints_the_total_and_an_estimate(tmp_path):
    proc = run_module(
        "experiments.curves", "--figure", "3a", "--budget-episodes", "4", "--seeds", "1",
        "--jobs", "2", "--scenario", "scenarios/tiny.yaml", "--eval-every-episodes", "4",
        "--out", tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "done 5/5:" in proc.stderr and "min left" in proc.stderr
