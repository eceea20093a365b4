"""The PettingZoo adapter passes PettingZoo's own parallel API test."""

import pytest
from pettingzoo.test import parallel_api_test

from env import evaluate_plan
from env.pettingzoo_env import UplinkParallelEnv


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
