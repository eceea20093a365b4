"""experiments.curves draws Figure 3(b) from real (tiny) training runs."""

import csv
import json

from .conftest import run_module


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
