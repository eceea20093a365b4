"""The figures say what they show: readable names, legends for every marker, true values (no
offsets), log time axes."""

import numpy as np
import pytest

from experiments import figures
from policies.reference import hover_at_centres_plan


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plot functions draw, kept open for inspection."""
    kept = []
    monkeypatch.setattr(figures.plt, "close", kept.append)
    return kept


def test_association_and_power_are_drawn_as_they_are(tiny, drawn, tmp_path):
    plan = hover_at_centres_plan(tiny)
    figures.plot_association_power({"a plan": plan}, tiny.p_max, tmp_path / "ap.png")
    (fig,) = drawn
    association, power = (ax.images[0].get_array() for ax in fig.axes if ax.images)
    assert np.array_equal(association, plan.association.T)
    assert np.allclose(power, plan.power.T / tiny.p_max) and power.max() <= 1.0


def test_trajectories_explain_their_markers(tiny, drawn, tmp_path):
    plan = hover_at_centres_plan(tiny)
    figures.plot_trajectories({"one": plan, "two": plan}, tiny.area, tmp_path / "t.png")
    (fig,) = drawn
    labels = [text.get_text() for text in fig.legends[0].get_texts()]
    assert {"UAV start", "UAV end", "GU (number)", "UAV 1", "UAV 2"} <= set(labels)
    assert len(fig.legends) == 1 and not any(ax.get_legend() for ax in fig.axes)


def test_gaps_and_timing_use_readable_names_and_a_log_time_axis(drawn, tmp_path):
    gap = {"mean": 0.2, "std": 0.01, "min": 0.1, "max": 0.3}
    methods = ["bcd_sca", "local_rule", "hc_qmix_tapc_paper_fc", "hc_qmix_fdma_tac_paper"]
    keys = ("gap_to_solver", "gap_to_agents", "gap_to_bound")
    summary = {m: dict.fromkeys(keys, gap) for m in methods}
    figures.plot_gaps(summary, tmp_path / "g.png", "seeds 0-9")
    latency = {"agent_us": 14.0, "team_slot_us": 130.0}
    figures.plot_timing(0.9, {m: latency for m in methods[2:]}, tmp_path / "t.png")
    gaps, timing = (fig.axes[0] for fig in drawn)
    assert "seeds 0-9" in gaps.get_title()
    names = [t.get_text() for t in gaps.get_yticklabels()]
    assert "HC-QMIX TAPC, paper method" in names and "HC-QMIX FDMA-TAC" in names
    assert not any("_" in name for name in names)
    assert timing.get_xscale() == "log" and timing.get_title()
    ticks = [t.get_text() for t in timing.get_xticklabels()]
    assert "1 ms" in ticks and not any("e-" in t for t in ticks)
