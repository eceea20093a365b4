"""The one layout sampler: the same layout for a seed everywhere, disjoint streams, bounded."""

import numpy as np
import pytest

from env import Scenario, ScenarioError, Split, UplinkEnv, draw_layout, sample_layouts
from env.layouts import layout_rng
from policies.reference import hover_at_start_plan

from .conftest import run_module


def test_the_env_the_scenario_and_the_reference_plans_share_one_layout(paper):
    seeds = [1000, 1001, 1002]
    uav, users = sample_layouts(paper, seeds)
    env = UplinkEnv(paper, num_envs=3)
    env.reset(seed=1000)
    assert np.allclose(env.uav_start.double().numpy(), uav, atol=1e-3)
    assert np.allclose(env.user_xy.double().numpy(), users, atol=1e-3)
    env.reset(seed=seeds[::-1])
    assert np.allclose(env.user_xy[0].double().numpy(), users[2], atol=1e-3)
    for i, seed in enumerate(seeds):
        scenario_uav, scenario_users = paper.replace(seed=seed).layout()
        assert np.array_equal(scenario_uav, uav[i]) and np.array_equal(scenario_users, users[i])
        assert np.array_equal(hover_at_start_plan(paper.replace(seed=seed)).uav_start, uav[i])


def test_uav_starts_keep_the_minimum_distance_apart():
    crowded = Scenario(num_uavs=6, area=60.0, min_distance=10.0, sense_range=0.0)
    uav, _ = sample_layouts(crowded, list(range(50)), Split.TRAIN)
    gaps = np.linalg.norm(uav[:, :, None] - uav[:, None], axis=-1)
    off_diagonal = gaps[:, ~np.eye(6, dtype=bool)]
    assert off_diagonal.min() >= 10.0


def test_the_streams_are_disjoint_and_eval_is_numpys_default(paper):
    seeds = list(range(200))
    by_split = {
        split: sample_layouts(paper, seeds, split)[1].reshape(len(seeds), -1) for split in Split
    }
    assert np.array_equal(layout_rng(7).uniform(size=3), np.random.default_rng(7).uniform(size=3))
    for a in Split:
        for b in Split:
            if a != b:
                # No layout of one stream is a layout of another (GU positions are continuous).
                assert not np.isin(by_split[a], by_split[b]).any()


def test_an_impossible_layout_is_one_clear_error_not_a_hang():
    impossible = Scenario(num_uavs=3, area=10.0, min_distance=100.0)
    with pytest.raises(ScenarioError, match="min_distance = 100 m"):
        draw_layout(impossible, 0)
    with pytest.raises(ValueError, match="seed"):
        draw_layout(Scenario(), -1)


@pytest.mark.parametrize(
    "module, args",
    [
        ("solvers.bcd_sca", []),
        ("marl.evaluate", ["--local-rule", "--episodes", "2"]),
        ("marl.train", ["--episodes", "4"]),
    ],
)
def test_every_command_refuses_an_impossible_layout_in_one_line(tmp_path, module, args):
    scenario = tmp_path / "impossible.yaml"
    scenario.write_text("num_uavs: 3\narea: 10\nmin_distance: 100\n")
    extra = ["--run-dir", str(tmp_path / "run")] if module == "marl.train" else []
    proc = run_module(module, "--scenario", scenario, *args, *extra)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "min_distance = 100 m" in lines[0]
