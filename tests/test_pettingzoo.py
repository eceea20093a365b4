"""The PettingZoo adapter passes PettingZoo's own API tests, in parallel and AEC form, and
draws training layouts unless asked for another stream."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

from env import Split, draw_layout, evaluate_plan
from env.pettingzoo_env import UplinkParallelEnv, parallel_env
from env.pettingzoo_env import env as aec_env


@pytest.mark.parametrize("scheme", ["tapc", "tc", "fdma_tac"])
def test_parallel_api(tiny, scheme):
    parallel_api_test(UplinkParallelEnv(tiny, scheme), num_cycles=tiny.horizon + 5)


def test_agents_spaces_and_truncation(tiny):
    env = UplinkParallelEnv(tiny)
    assert env.possible_agents == ["uav_0", "uav_1", "user_0", "user_1", "user_2"]
    assert env.observation_space("uav_0") is env.observation_space("uav_0")
    assert env.action_space("user_0").n == tiny.power_levels * (tiny.num_uavs + 1)
    obs, _ = env.reset(seed=3)
    assert set(obs) == set(env.possible_agents)
    assert env.state().shape == env.state_space.shape
    total = 0.0
    for t in range(tiny.horizon):
        _, rewards, terms, truncs, _ = env.step(
            {a: env.action_space(a).sample() for a in env.agents}
        )
        total += rewards["uav_0"]
        assert not any(terms.values())
        assert all(truncs.values()) == (t == tiny.horizon - 1)
    assert env.agents == []
    metrics = evaluate_plan(env._env.episode_scenario(0), env.plan())
    assert metrics.fairness_weighted_gbit == pytest.approx(
        total + tiny.collision_penalty * -metrics.collisions, rel=1e-6
    )


def test_an_outside_trainer_seeding_episodes_never_meets_an_evaluation_layout(tiny):
    # PettingZoo's convention: reset(seed=k) with k = 0, 1, 2, ... in a training loop.
    adapter = parallel_env(tiny)
    assert adapter.layouts == Split.TRAIN
    trained = set()
    for seed in range(10_000):
        adapter.reset(seed=seed)
        trained.add(np.asarray(adapter.episode_scenario().user_positions).tobytes())
    evaluated = {draw_layout(tiny, seed, Split.EVAL)[1].tobytes() for seed in range(10_000)}
    assert len(trained) == 10_000 and trained.isdisjoint(evaluated)


def test_eval_layouts_are_the_ones_every_evaluation_plays(tiny):
    adapter = parallel_env(tiny, layouts="eval")
    adapter.reset(seed=7)
    scenario = adapter.episode_scenario()
    start, users = tiny.replace(seed=7).layout()
    assert np.array_equal(scenario.user_positions, users)
    assert np.array_equal(scenario.uav_start, start)
    with pytest.raises(ValueError, match="layouts: unknown value 'test'; allowed: eval, train"):
        parallel_env(tiny, layouts="test")


def test_the_factory_reads_a_scenario_file_and_the_aec_form_passes_api_test(tiny):
    assert parallel_env("scenarios/tiny.yaml").scenario == tiny
    api_test(aec_env(tiny), num_cycles=tiny.horizon + 5)
