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
    resumed = train_cli(run, "--resume", "--minutes", 10, "--episodes", saved + 8)
    assert resumed.returncode == 0, resumed.stderr
    assert f"at episode {saved:,}" in resumed.stderr and "replay buffer" in resumed.stderr
    episodes = logged_episodes(run)
    assert len(episodes) == len(set(episodes)) and episodes == sorted(episodes)
    assert episodes[-1] == saved + 8


def test_a_resume_with_other_settings_names_them(tmp_path):
    run = tmp_path / "run"
    assert train_cli(run, "--episodes", 8).returncode == 0
    proc = train_cli(run, "--episodes", 16, "--resume", "--hidden", 32, "--lr", 0.01)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "hidden (16 -> 32)" in proc.stderr and "lr (0.0005 -> 0.01)" in proc.stderr
    other = tmp_path / "other.yaml"
    other.write_text((ROOT / "scenarios" / "tiny.yaml").read_text() + "p_max: 0.3\n")
    proc = train_cli(run, "--episodes", 16, "--resume", "--scenario", other)
    assert proc.returncode == 2 and "scenario p_max (0.2 -> 0.3)" in proc.stderr
    assert train_cli(run, "--episodes", 16, "--resume").returncode == 0


def test_a_finished_run_is_extended_with_averaging_under_the_log_columns_of_today(tmp_path):
    original = tmp_path / "original"
    assert train_cli(original, "--episodes", 8).returncode == 0
    run = tmp_path / "run"  # a copy continues in its own directory
    shutil.copytree(original, run)
    # A log begun before a column was added: the resume rewrites it under today's header.
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    old_fields = [k for k in rows[0] if k != "eval_online_gamma_f_gbit"]
    with open(run / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, old_fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    proc = train_cli(run, "--episodes", 16, "--resume", "--average-from-slots", 1)
    assert proc.returncode == 0, proc.stderr
    data = load_checkpoint(run / "checkpoint.pt")
    assert data["averaged"] > 0 and data["config"]["learner"]["average_from_slots"] == 1
    with open(run / "metrics.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == train_module.CSV_FIELDS
        logged = list(reader)
    assert [row["episodes"] for row in logged] == ["4", "8", "12", "16"]
    assert logged[1]["eval_gamma_f_gbit"] == rows[1]["eval_gamma_f_gbit"] != ""
    assert logged[1]["eval_online_gamma_f_gbit"] == "" != logged[-1]["eval_online_gamma_f_gbit"]
    # Once it holds an average, the window it averages is part of what the run is.
    proc = train_cli(run, "--episodes", 24, "--resume", "--average-from-slots", 2)
    assert proc.returncode == 2 and "average_from_slots (1 -> 2)" in proc.stderr
    assert load_checkpoint(original / "checkpoint.pt")["counters"]["episodes"] == 8


def test_a_second_training_into_a_busy_run_dir_says_who_holds_it(tmp_path):
    run = tmp_path / "run"
    proc = start_background_run(run)
    try:
        wait_for(run / ".lock")
        with pytest.raises(RunDirError, match=f"in use by pid {proc.pid}"):
            Trainer(small_config(tmp_path, run_dir=str(run), overwrite=True)).run()
        wait_for(run / "checkpoint.pt")
        with pytest.raises(RunDirError, match=f"in use by pid {proc.pid}"):
            Trainer(small_config(tmp_path, run_dir=str(run), overwrite=True)).run()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
    # The kernel releases a dead process's lock: the directory is usable again.
    assert train_cli(run, "--resume", "--minutes", 10, "--episodes", 8).returncode == 0


def test_a_checkpoint_without_its_rng_state_is_one_clear_error_on_resume(tmp_path):
    trainer = Trainer(small_config(tmp_path, episodes=4))
    trainer.run()
    data = load_checkpoint(trainer.checkpoint_path)
    del data["rng"], data["digest"], data["format"]
    save_checkpoint(trainer.checkpoint_path, data)
    with pytest.raises(CheckpointError, match=r"lacks \['rng'\]"):
        Trainer(small_config(tmp_path, episodes=8, resume=True)).run()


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


def test_a_run_started_from_another_begins_with_the_weights_it_deploys(tmp_path):
    source = Trainer(
        small_config(tmp_path, episodes=8, run_dir=str(tmp_path / "src"), average_from_slots=1)
    )
    source.run()
    src = load_checkpoint(source.checkpoint_path)
    assert src["averaged"] > 0
    # A batch larger than what is collected: no update, so the run still holds where it began.
    tuned = Trainer(
        small_config(
            tmp_path,
            episodes=4,
            batch_episodes=8,
            run_dir=str(tmp_path / "new"),
            init_from=str(source.checkpoint_path),
        )
    )
    tuned.run()
    data = load_checkpoint(tuned.checkpoint_path)
    assert data["counters"]["episodes"] == 4 and data["updates"] == 0
    for key in ("agents", "target_agents"):
        for name, weight in src["average_agents"].items():
            assert torch.equal(data[key][name], weight)
        assert not all(torch.equal(data[key][n], w) for n, w in src["agents"].items())
    for key in ("mixer", "target_mixer"):
        for name, weight in src["mixer"].items():
            assert torch.equal(data[key][name], weight)


def test_a_run_started_from_an_unlike_run_names_what_differs_and_writes_nothing(tmp_path):
    source = Trainer(small_config(tmp_path, episodes=4, run_dir=str(tmp_path / "src")))
    source.run()
    proc = train_cli(
        tmp_path / "timed", "--episodes", 4, "--input-time", "--init-from", source.checkpoint_path
    )
    assert proc.returncode == 2
    assert "inputs.time = False, this run True" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    proc = train_cli(
        tmp_path / "wider", "--episodes", 4, "--hidden", 24, "--init-from", source.checkpoint_path
    )
    assert proc.returncode == 2 and "does not fit this run's networks" in proc.stderr
    for run in ("timed", "wider"):
        assert not (tmp_path / run / "checkpoint.pt").exists()
        assert not (tmp_path / run / "metrics.csv").exists()
