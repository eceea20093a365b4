"""Training runs (`marl.trainer`, `python -m marl.train`): weight averaging, the learning
rate schedule, the best snapshot, and bad learning options."""

import csv

import numpy as np
import pytest
import torch

from marl.checkpoint import load_checkpoint
from marl.execution import load_policy
from marl.trainer import Trainer

from .conftest import (
    run_module,
    small_config,
)


def test_a_run_that_averages_validates_and_ships_the_mean_once_it_begins(tmp_path):
    # tiny.yaml: 4 envs x 20 slots per collection; averaging begins at the third collection.
    cfg = small_config(tmp_path, average_from_slots=240, episodes=24)
    Trainer(cfg).run()
    run = tmp_path / "run"
    data = load_checkpoint(run / "checkpoint.pt")
    online, average = data["agents"], data["average_agents"]
    # Collections 3-6 ran one update each after the buffer filled: all four are averaged.
    assert data["averaged"] == 4
    assert any(not torch.equal(online[k], average[k]) for k in online)
    shipped = load_policy(run / "checkpoint.pt").team.agents.state_dict()
    assert all(torch.equal(shipped[k], average[k]) for k in average)
    rows = [r for r in csv.DictReader(open(run / "metrics.csv")) if r["eval_gamma_f_gbit"]]
    assert [float(r["eval_gamma_f_gbit"]) for r in rows] == pytest.approx(
        [e[1] for e in data["evaluations"]], abs=1e-4
    )


def test_the_learning_rate_falls_linearly_to_lr_end_over_the_anneal(tmp_path):
    # tiny.yaml: 4 envs x 20 slots = 80 slots per collection; the anneal ends at 300.
    cfg = small_config(tmp_path, lr=1e-3, lr_anneal_slots=300, lr_end=2e-4, episodes=8)
    trainer = Trainer(cfg)
    assert [trainer.learning_rate(s) for s in (0, 150, 300, 900)] == pytest.approx(
        [1e-3, 6e-4, 2e-4, 2e-4]
    )
    trainer.run()
    # Two collections: the last updates ran at the rate of the 160 slots collected by then.
    lr = load_checkpoint(tmp_path / "run" / "checkpoint.pt")["optimizer"]["param_groups"][0]["lr"]
    assert lr == pytest.approx(trainer.learning_rate(160)) and lr < 1e-3


def test_entity_training_keeps_the_best_snapshot_and_it_loads(tmp_path):
    cfg = small_config(
        tmp_path,
        agent="entity",
        uav_head="toward",
        memory=True,
        coverage=True,
        last_action=True,
        chunk_slots=8,
        burn_in_slots=4,
        episodes=24,
    )
    Trainer(cfg).run()
    run = tmp_path / "run"
    best = load_checkpoint(run / "best.pt")
    final = load_checkpoint(run / "checkpoint.pt")
    scores = [e[1] for e in final["evaluations"]]
    assert len(scores) >= 2
    # best.pt holds the snapshot of the best validation score, taken when it was scored.
    assert best["evaluations"][-1][1] == max(scores)
    policy = load_policy(run / "best.pt")
    assert policy.config.learner.agent == "entity" and policy.config.inputs.memory
    assert policy.config.learner.uav_head == "toward"
    assert np.isfinite(best["evaluations"][-1][1])


@pytest.mark.parametrize(
    "args, message",
    [
        (("--chunk-slots", 18, "--burn-in-slots", 5), "--chunk-slots + --burn-in-slots: 18 + 5"),
        (("--burn-in-slots", 5), "--burn-in-slots: needs --chunk-slots > 0"),
        (("--agent", "attention"), "--agent: unknown value 'attention'; allowed: fc, entity"),
        (("--average-from-slots", -1), "--average-from-slots: must be >= 0, got -1"),
        (("--lr-anneal-slots", 10, "--lr-end", 1), "--lr-end: must be in (0, --lr = 0.0005]"),
        (
            ("--gu-head", "per_uav"),
            "--gu-head, --uav-head and --token-relations: need --agent entity",
        ),
        (("--uav-head", "toward"), "--gu-head, --uav-head and --token-relations: need"),
        (("--agent", "entity", "--uav-head", "pointer"), "--uav-head: unknown value 'pointer'"),
        (("--input-forecast",), "--input-forecast: needs --input-memory"),
        (
            ("--agent", "entity", "--gu-head", "per_uav", "--scheme", "tpc"),
            "--gu-head per_uav: the GU actions of --scheme tpc name no UAV",
        ),
        (("--agent", "entity", "--gu-head", "pointer"), "--gu-head: unknown value 'pointer'"),
    ],
)
def test_bad_learning_options_are_one_line_and_leave_no_run(tmp_path, args, message):
    run = tmp_path / "run"
    result = run_module(
        "marl.train", "--scenario", "scenarios/tiny.yaml", "--episodes", 4, "--run-dir", run, *args
    )
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not run.exists()
