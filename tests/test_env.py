"""The batched environment: plans re-score to the env's numbers, seeding, observations."""

import numpy as np
import pytest
import torch

from env import Scheme, UplinkEnv, evaluate_plan


def play(env, seed=0, action_seed=0):
    gen = torch.Generator().manual_seed(action_seed)
    out = env.reset(seed=seed)
    outs = [out]
    n_uav, n_user = env.layout.num_uav_actions, max(env.layout.num_user_actions, 1)
    for _ in range(env.scenario.horizon):
        uav = torch.randint(n_uav, (env.num_envs, env.num_uavs), generator=gen)
        user = torch.randint(n_user, (env.num_envs, env.num_users), generator=gen)
        out = env.step(uav, user if env.num_user_agents else None)
        outs.append(out)
    return outs


@pytest.mark.parametrize("scheme", list(Scheme))
def test_plan_rescored_by_the_evaluator_equals_the_env(tiny, scheme):
    env = UplinkEnv(tiny, num_envs=3, scheme=scheme)
    outs = play(env)
    rewards = torch.stack([o.reward for o in outs[1:]])  # [T,B]
    for b in range(3):
        metrics = evaluate_plan(env.episode_scenario(b), env.plan(b))
        gamma_f = float(env.fairness_weighted[b]) / 1e9
        assert metrics.fairness_weighted_gbit == pytest.approx(gamma_f, rel=1e-5)
        assert metrics.total_gbit == pytest.approx(float(env.total_bits[b]) / 1e9, rel=1e-5)
        assert metrics.fairness_weighted_gbit > 0
        if metrics.collisions == 0:
            # Without collisions the reward sums to Gamma_f in Gbit (w_r = 1e-9).
            assert float(rewards[:, b].sum()) == pytest.approx(gamma_f, rel=1e-4)
        assert not [v for v in metrics.violations if not v.startswith("collision")]


def test_same_seed_gives_the_same_episode(tiny):
    a = play(UplinkEnv(tiny, num_envs=2), seed=5, action_seed=1)
    b = play(UplinkEnv(tiny, num_envs=2), seed=5, action_seed=1)
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x.uav_obs, y.uav_obs) and torch.equal(x.user_obs, y.user_obs)
        assert torch.equal(x.state, y.state) and torch.equal(x.reward, y.reward)
    c = play(UplinkEnv(tiny, num_envs=2), seed=6, action_seed=1)
    assert not torch.equal(a[0].state, c[0].state)


def test_shapes_masks_and_done(tiny):
    env = UplinkEnv(tiny, num_envs=4)
    out = env.reset(seed=0)
    u, m = tiny.num_uavs, tiny.num_users
    assert out.uav_obs.shape == (4, u, 2 + 3 * (u - 1) + 5 * m)
    assert out.user_obs.shape == (4, m, 2 + (u + 1) + 1 + 3 * u)
    assert out.state.shape == (4, 2 * u + 2 * m + m * (u + 1) + 2 * m)
    assert out.uav_avail.shape == (4, u, 4)
    assert out.user_avail.shape == (4, m, tiny.power_levels * (u + 1))
    outs = play(env)
    assert not outs[-2].done.any() and outs[-1].done.all()
    with pytest.raises(RuntimeError, match="episodes are over"):
        env.step(torch.zeros(4, u, dtype=torch.long), torch.zeros(4, m, dtype=torch.long))


def test_tc_exposes_no_user_agents(tiny):
    env = UplinkEnv(tiny, num_envs=2, scheme="tc")
    out = env.reset(seed=0)
    assert out.user_obs.shape[1] == 0 and env.num_user_agents == 0
    out = env.step(torch.zeros(2, tiny.num_uavs, dtype=torch.long))
    assert (out.info["power"] == tiny.p_max).all()
    assert (out.info["association"] >= 1).all()  # largest-g association


def test_observations_hide_what_is_out_of_range(tiny):
    s = tiny.replace(
        sense_range=150.0,
        uav_start=[[0.0, 0.0], [600.0, 600.0]],
        user_positions=[[100.0, 0.0], [600.0, 500.0], [300.0, 300.0]],
    )
    env = UplinkEnv(s, num_envs=1, dtype=torch.float64)
    out = env.reset(seed=0)
    lay = env.obs_layout
    obs = out.uav_obs[0, 0]
    assert obs[lay.uav["gu_visible"]].tolist() == [1.0, 0.0, 0.0]
    assert obs[lay.uav["gu_dx"]].tolist() == pytest.approx([100.0 / 600.0, 0.0, 0.0])
    assert obs[lay.uav["uav_visible"]].tolist() == [0.0]  # the other UAV is far away
    user_obs = out.user_obs[0, 1]  # GU1 sees UAV1 100 m away only
    assert user_obs[lay.user["uav_visible"]].tolist() == [0.0, 1.0]
    assert user_obs[lay.user["uav_dy"]].tolist() == pytest.approx([0.0, 100.0 / 600.0])


def test_every_segment_of_the_layout_holds_what_its_name_says(tiny):
    env = UplinkEnv(tiny.replace(sense_range=5000.0), num_envs=2, dtype=torch.float64)
    env.reset(seed=1)
    moves = torch.tensor([[0, 3], [2, 1]])
    out = env.step(moves, torch.full((2, 3), 2 * tiny.power_levels - 1))  # UAV 1, full power
    lay, s = env.obs_layout, env.scenario
    assert lay.uav.dim == out.uav_obs.shape[-1] and lay.user.dim == out.user_obs.shape[-1]
    assert lay.state.dim == out.state.shape[-1]
    uav, user, state = out.uav_obs, out.user_obs, out.state
    assert torch.allclose(uav[..., lay.uav["own_xy"]], env.uav_xy / s.area)
    rel = (env.user_xy.unsqueeze(1) - env.uav_xy.unsqueeze(2)) / s.area  # [B,U,M,2]
    assert torch.allclose(uav[..., lay.uav["gu_dx"]], rel[..., 0])
    assert torch.allclose(uav[..., lay.uav["gu_dy"]], rel[..., 1])
    assert torch.allclose(
        uav[:, 0, lay.uav["uav_dx"]], (env.uav_xy[:, 1:, 0] - env.uav_xy[:, :1, 0]) / s.area
    )
    average = env.cumulative / s.throughput_norm
    assert torch.allclose(uav[:, 1, lay.uav["gu_average"]], average)
    assert torch.allclose(uav[:, 1, lay.uav["gu_power"]], torch.ones(2, 3, dtype=torch.float64))
    assert torch.allclose(user[..., lay.user["own_xy"]], env.user_xy / s.area)
    assert torch.equal(user[..., lay.user["last_association"]].argmax(-1), torch.ones(2, 3).long())
    assert (env.cumulative > 0).any()
    assert torch.allclose(user[..., lay.user["uav_dx"]], -rel[..., 0].transpose(1, 2))
    assert torch.allclose(state[:, lay.state["uav_xy"]], env.uav_xy.flatten(1) / s.area)
    assert torch.allclose(state[:, lay.state["average"]], average)
    assert torch.allclose(state[:, lay.state["last_power"]], torch.ones(2, 3, dtype=torch.float64))


def test_explicit_layout_is_used(tiny):
    env = UplinkEnv(tiny, num_envs=2)
    start = np.array([[10.0, 10.0], [500.0, 500.0]])
    env.reset(seed=0, uav_start=start)
    assert torch.allclose(env.uav_xy[1].double(), torch.from_numpy(start))
    with pytest.raises(ValueError, match="uav_start: expected shape"):
        env.reset(seed=0, uav_start=np.zeros((3, 2)))


def test_compiled_slots_match_eager(tiny):
    eager = play(UplinkEnv(tiny, num_envs=2), seed=2)
    compiled = play(UplinkEnv(tiny, num_envs=2, compile=True), seed=2)
    for x, y in zip(eager, compiled, strict=True):
        assert torch.allclose(x.uav_obs, y.uav_obs, atol=1e-6)
        assert torch.allclose(x.reward, y.reward, rtol=1e-5, atol=1e-7)


def test_a_single_uav_and_a_single_user_work(tiny):
    s = tiny.replace(num_uavs=1, num_users=1)
    env = UplinkEnv(s, num_envs=2)
    outs = play(env)
    assert outs[0].uav_obs.shape == (2, 1, 2 + 5)
    metrics = evaluate_plan(env.episode_scenario(0), env.plan(0))
    assert metrics.fairness_weighted_gbit == pytest.approx(
        float(env.fairness_weighted[0]) / 1e9, rel=1e-5
    )
