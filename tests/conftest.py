import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from env import load_scenario, physics
from marl.config import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))


@pytest.fixture(scope="session")
def paper():
    return load_scenario(ROOT / "scenarios" / "paper.yaml")


@pytest.fixture(scope="session")
def tiny():
    return load_scenario(ROOT / "scenarios" / "tiny.yaml")


def run_module(module: str, *args) -> subprocess.CompletedProcess:
    """Run `python -m module args...` from the repository root, as a user would."""
    command = [sys.executable, "-m", module, *map(str, args)]
    return subprocess.run(command, capture_output=True, text=True, cwd=ROOT)


def evaluate_on_tiny(checkpoint, episodes: int = 2) -> dict:
    """`python -m marl.evaluate --json` of a checkpoint on the tiny scenario, as a user runs it."""
    proc = run_module(
        "marl.evaluate",
        "--checkpoint",
        checkpoint,
        "--scenario",
        "scenarios/tiny.yaml",
        "--episodes",
        episodes,
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def without(x, where: slice):
    """x [..., D] without the columns `where` of its last dimension."""
    import torch

    return torch.cat([x[..., : where.start], x[..., where.stop :]], -1)


@pytest.fixture(scope="session")
def runs(tmp_path_factory):
    """Four tiny trainings: two that observe alike (other seeds and network sizes), one with an
    extra input and one that scales its relative positions otherwise (read only: tests write
    their own files elsewhere)."""
    from marl.trainer import Trainer

    root = tmp_path_factory.mktemp("runs")
    settings = {
        "a": {"seed": 0},
        "b": {"seed": 1, "hidden": 24},
        "c": {"time": True},
        "d": {"relative_scale": "sense"},
    }
    paths = {}
    for name, kw in settings.items():
        trainer = Trainer(small_config(root, episodes=8, run_dir=str(root / name), **kw))
        trainer.run()
        paths[name] = trainer.checkpoint_path
    return paths


def small_config(tmp_path, **kw) -> TrainConfig:
    """Training settings small enough for a test on the tiny scenario."""
    base = dict(
        scenario=str(ROOT / "scenarios" / "tiny.yaml"),
        episodes=16,
        num_envs=4,
        hidden=16,
        batch_episodes=4,
        buffer_episodes=32,
        eval_episodes=3,
        eval_every_episodes=8,
        run_dir=str(tmp_path / "run"),
    )
    base.update(kw)
    return TrainConfig.flat(**base)


def assert_scheme_rules(plan, scenario, scheme: str) -> None:
    """The scheme's fixed rules (docs/model.md, "Schemes") hold in every slot of `plan`."""
    assert plan.spectrum == ("fdma" if scheme == "fdma_tac" else "shared")
    users = np.broadcast_to(plan.user_xy, (scenario.horizon, *plan.user_xy.shape))
    gain = physics.channel_gain(plan.uav_xy, users, scenario.height, scenario.rho0)
    if scheme in ("tpc", "tc"):
        assert np.array_equal(plan.association, gain.argmax(1) + 1)
    if scheme in ("tc", "fdma_tac"):
        assert np.allclose(plan.power, scenario.p_max)
