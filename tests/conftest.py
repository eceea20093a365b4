import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from env import load_scenario, physics
from marl.config import InputConfig, LearnerConfig, TrainConfig

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))


# What makes a test slow here: a training, a solve, a compiled env, or a command run as a user
# runs it (a new interpreter that imports torch). Such tests are marked `slow`, so that
# `pytest -m "not slow"` is the fast loop; CI runs everything.
SLOW_CALLS = (
    "run_module(",
    "run_cli(",
    "subprocess.",
    "Trainer(",
    "distill(",
    "train_cli(",
    "evaluate_on_tiny(",
    "solve_scenario(",
    "compile=True",
)
SLOW_FIXTURES = {"runs", "tiny_checkpoint", "ensemble", "uninterrupted"}


def pytest_collection_modifyitems(config, items):
    import inspect

    for item in items:
        function = getattr(item, "function", None)
        source = inspect.getsource(function) if function else ""
        fixtures = set(getattr(item, "fixturenames", ()))
        if any(call in source for call in SLOW_CALLS) or fixtures & SLOW_FIXTURES:
            item.add_marker(pytest.mark.slow)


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


ENTITY_INPUTS = InputConfig(time=True, last_action=True, memory=True, relative_scale="sense")
# Every input an entity token reads (GU memory with its forecast, UAV memory, coverage) and
# the own feature a GU may add (its own service).
FULL_INPUTS = InputConfig(
    time=True,
    last_action=True,
    memory=True,
    forecast=True,
    uav_memory=True,
    coverage=True,
    own_service=True,
    relative_scale="sense",
)


def entity_team(env, hidden=16, seed=0, inputs_config=ENTITY_INPUTS, **learner):
    """An untrained entity team (seeded) for the env's scheme."""
    import torch

    from marl.inputs import AgentInputs
    from marl.learner import build_agents
    from marl.policy import Team

    torch.manual_seed(seed)
    inputs = AgentInputs(env, inputs_config)
    config = LearnerConfig(hidden, "entity", **learner)
    return Team(build_agents(inputs, env.layout, config), inputs_config)


def filled_buffer(tiny, episodes=4):
    """A buffer holding `episodes` random episodes of an entity team on the tiny scenario;
    (buffer, their batch, the team, the env)."""
    from env import UplinkEnv
    from marl.buffer import EpisodeBuffer
    from marl.inputs import AgentInputs
    from marl.rollout import run_episodes

    env = UplinkEnv(tiny, num_envs=episodes)
    team = entity_team(env)
    inputs = AgentInputs(env, ENTITY_INPUTS)
    shapes = {
        "uav": (2, inputs.uav_dim, env.layout.num_uav_actions),
        "user": (3, inputs.user_dim, env.layout.num_user_actions),
    }
    buffer = EpisodeBuffer(8, tiny.horizon, shapes, inputs.state_dim)
    batch = run_episodes(env, team, seed=0, epsilon=lambda t: 1.0)
    buffer.add(batch)
    return buffer, batch, team, env
