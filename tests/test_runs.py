"""Training runs lose nothing: run directories, resumes, locks, checkpoints that verify."""

import csv
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch

from marl import trainer as train_module
from marl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from marl.execution import load_policy
from marl.run_dir import RunDirError
from marl.trainer import Trainer

from .conftest import ROOT, run_module, small_config


def train_cli(run_dir, *extra):
    args = ["--scenario", "scenarios/tiny.yaml", "--num-envs", 4, "--hidden", 16]
    args += ["--batch-episodes", 4, "--eval-episodes", 2, "--run-dir", run_dir]
    return run_module("marl.train", *args, *extra)


def start_background_run(run_dir):
    """A long training run in its own process (the tests end it)."""
    command = [sys.executable, "-m", "marl.train", "--scenario", "scenarios/tiny.yaml"]
    command += ["--num-envs", "4", "--hidden", "16", "--batch-episodes", "4"]
    command += ["--eval-episodes", "2", "--minutes", "10", "--checkpoint-minutes", "60"]
    command += ["--run-dir", str(run_dir)]
    return subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def wait_for(path, seconds=120):
    deadline = time.monotonic() + seconds
    while not path.exists() or path.stat().st_size == 0:
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.2)


def logged_episodes(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return [int(row["episodes"]) for row in csv.DictReader(f)]


def test_an_existing_run_is_refused_without_resume_or_overwrite(tmp_path):
    run = tmp_path / "run"
    assert train_cli(run, "--episodes", 8).returncode == 0
    before = load_checkpoint(run / "checkpoint.pt")["counters"]["episodes"]
    proc = train_cli(run, "--episodes", 4)
    assert proc.returncode == 2
    assert "already holds a run" in proc.stderr and "--resume" in proc.stderr
    assert "--overwrite" in proc.stderr
    assert load_checkpoint(run / "checkpoint.pt")["counters"]["episodes"] == before
    assert train_cli(run, "--episodes", 4, "--overwrite").returncode == 0
    assert load_checkpoint(run / "checkpoint.pt")["counters"]["episodes"] == 4
    assert logged_episodes(run) == [4]


def test_a_killed_run_keeps_its_early_checkpoint_and_resumes_without_duplicate_rows(tmp_path):
    run = tmp_path / "run"
    proc = start_background_run(run)
    try:
        wait_for(run / "checkpoint.pt")  # written after the first collection, not 60 min later
        time.sleep(3)  # more log rows than the checkpoint holds
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
    saved = load_checkpoint(run / "checkpoint.pt")["counters"]["episodes"]
    assert saved >= 4
    resumed = run_module("marl.train", "--resume", run, "--episodes", saved + 8)
    assert resumed.returncode == 0, resumed.stderr
    assert f"at episode {saved:,}" in resumed.stderr and "replay buffer" in resumed.stderr
    episodes = logged_episodes(run)
    assert len(episodes) == len(set(episodes)) and episodes == sorted(episodes)
    assert episodes[-1] == saved + 8


def test_a_resume_alone_restores_every_setting_of_the_run_and_its_recipe(tmp_path):
    recipe = tmp_path / "recipe.yaml"
    recipe.write_text(
        "run:\n  scenario: scenarios/tiny.yaml\n  num_envs: 4\n  eval_episodes: 2\n"
        "learner:\n  hidden: 16\n  batch_episodes: 4\n  td_lambda: 0.5\ninputs:\n  time: true\n"
    )
    run = tmp_path / "run"
    args = ("--config", recipe, "--episodes", 8, "--lr", 0.001, "--run-dir", run)
    assert run_module("marl.train", *args).returncode == 0
    before = load_checkpoint(run / "checkpoint.pt")
    proc = run_module("marl.train", "--resume", run, "--episodes", 12)
    assert proc.returncode == 0, proc.stderr
    after = load_checkpoint(run / "checkpoint.pt")
    assert after["counters"]["episodes"] == 12
    config = after["config"]
    assert config == {**before["config"], "run": {**before["config"]["run"], "episodes": 12}}
    assert config["learner"]["td_lambda"] == 0.5 and config["learner"]["lr"] == 0.001
    assert after["recipe"]["file"] == str(recipe)
    assert after["recipe"]["resumes"] == [["--resume", str(run), "--episodes", "12"]]
    # The run's budget is spent: a resume without a larger one says so.
    proc = run_module("marl.train", "--resume", run)
    assert proc.returncode == 2 and "has spent its budget (12 of --episodes 12)" in proc.stderr


def test_a_resume_refuses_other_settings_and_a_changed_scenario_by_name(tmp_path):
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text((ROOT / "scenarios" / "tiny.yaml").read_text())
    run = tmp_path / "run"
    assert train_cli(run, "--episodes", 8, "--scenario", scenario).returncode == 0
    proc = run_module("marl.train", "--resume", run, "--episodes", 16, "--hidden", 32)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "--hidden cannot change in a resumed run" in proc.stderr
    for extra in (("--config", scenario), ("--overwrite",)):
        proc = run_module("marl.train", "--resume", run, *extra)
        assert proc.returncode == 2 and "--resume: give it alone" in proc.stderr
    proc = run_module("marl.train", "--resume", tmp_path / "none")
    assert proc.returncode == 2 and "holds no checkpoint.pt" in proc.stderr
    scenario.write_text(scenario.read_text() + "p_max: 0.3\n")
    proc = run_module("marl.train", "--resume", run, "--episodes", 16)
    assert proc.returncode == 2 and "scenario p_max (0.2 -> 0.3)" in proc.stderr
    assert load_checkpoint(run / "checkpoint.pt")["counters"]["episodes"] == 8


def test_a_finished_run_is_extended_with_averaging_in_a_copy(tmp_path):
    original = tmp_path / "original"
    assert train_cli(original, "--episodes", 8).returncode == 0
    run = tmp_path / "run"  # a copy continues in its own directory
    shutil.copytree(original, run)
    proc = run_module("marl.train", "--resume", run, "--episodes", 16, "--average-from-slots", 1)
    assert proc.returncode == 0, proc.stderr
    data = load_checkpoint(run / "checkpoint.pt")
    assert data["averaged"] > 0 and data["config"]["learner"]["average_from_slots"] == 1
    assert data["config"]["run"]["run_dir"] == str(run)
    with open(run / "metrics.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == train_module.CSV_FIELDS
        assert [row["episodes"] for row in reader] == ["4", "8", "12", "16"]
    # Once it holds an average, the window it averages is part of what the run is.
    proc = run_module("marl.train", "--resume", run, "--episodes", 24, "--average-from-slots", 2)
    assert proc.returncode == 2 and "average_from_slots (1 -> 2)" in proc.stderr
    assert load_checkpoint(original / "checkpoint.pt")["counters"]["episodes"] == 8


def test_a_second_training_into_a_busy_run_dir_says_who_holds_it(tmp_path):
    run = tmp_path / "run"
    proc = start_background_run(run)
    try:
        wait_for(run / ".lock")
        with pytest.raises(RunDirError, match=f"in use by pid {proc.pid}"):
            Trainer(small_config(tmp_path, run_dir=str(run)), overwrite=True).run()
        wait_for(run / "checkpoint.pt")
        with pytest.raises(RunDirError, match=f"in use by pid {proc.pid}"):
            Trainer(small_config(tmp_path, run_dir=str(run)), overwrite=True).run()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
    # The kernel releases a dead process's lock: the directory is usable again.
    assert run_module("marl.train", "--resume", run, "--episodes", 8).returncode == 0


def test_a_checkpoint_without_its_rng_state_is_one_clear_error_on_resume(tmp_path):
    trainer = Trainer(small_config(tmp_path, episodes=4))
    trainer.run()
    data = load_checkpoint(trainer.checkpoint_path)
    del data["rng"], data["digest"], data["format"]
    save_checkpoint(trainer.checkpoint_path, data)
    with pytest.raises(CheckpointError, match=r"lacks \['rng'\]"):
        Trainer(small_config(tmp_path, episodes=8), resume=True).run()


def test_damaged_or_diverged_weights_are_refused(tmp_path):
    trainer = Trainer(small_config(tmp_path, episodes=4))
    trainer.run()
    path = trainer.checkpoint_path
    data = torch.load(path, weights_only=True)
    flipped = {**data, "agents": dict(data["agents"])}
    weight = flipped["agents"]["uav.fc_in.weight"].clone()
    weight[0, 0] = -weight[0, 0]  # one flipped sign bit
    flipped["agents"]["uav.fc_in.weight"] = weight
    torch.save(flipped, tmp_path / "flipped.pt")
    with pytest.raises(CheckpointError, match="does not match its digest"):
        load_policy(tmp_path / "flipped.pt")
    data.pop("digest"), data.pop("format")
    data["agents"] = {**data["agents"], "uav.fc_in.bias": torch.full_like(weight[0], torch.nan)}
    with pytest.raises(CheckpointError, match="uav.fc_in.bias holds NaN"):
        save_checkpoint(tmp_path / "nan.pt", data)
    proc = run_module("marl.evaluate", "--checkpoint", tmp_path / "flipped.pt")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_weights_of_another_shape_are_one_line(tmp_path):
    trainer = Trainer(small_config(tmp_path, episodes=4))
    trainer.run()
    data = load_checkpoint(trainer.checkpoint_path)
    data.pop("digest"), data.pop("format")
    data["config"]["learner"]["hidden"] = 24
    save_checkpoint(tmp_path / "other.pt", data)
    with pytest.raises(CheckpointError) as info:
        load_policy(tmp_path / "other.pt")
    assert "size mismatch" in str(info.value) and "\n" not in str(info.value)


def test_a_logged_run_prints_progress_lines(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(train_module, "PROGRESS_SECONDS", 0.0)
    Trainer(small_config(tmp_path, episodes=12)).run()
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("episode")]
    assert lines and lines[-1].startswith("episode 12/12,") and "min left" in lines[0]
