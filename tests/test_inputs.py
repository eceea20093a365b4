"""Agent inputs (marl.inputs): the extras an agent appends to its own observation."""

import dataclasses

import pytest
import torch

from env import UplinkEnv
from marl.config import InputConfig
from marl.inputs import AgentInputs, columns, union_inputs

BOOL_INPUTS = [f.name for f in dataclasses.fields(InputConfig) if f.type in (bool, "bool")]


def test_no_extra_input_is_the_bare_observation(tiny):
    env = UplinkEnv(tiny, num_envs=2)
    out = env.reset(seed=0)
    obs, state = AgentInputs(env, InputConfig()).observe(out)
    assert torch.equal(obs["uav"], out.uav_obs) and torch.equal(obs["user"], out.user_obs)
    assert torch.equal(state, out.state)


def test_last_move_time_and_agent_id_are_appended_in_order(tiny):
    env = UplinkEnv(tiny, num_envs=2)
    inputs = AgentInputs(env, InputConfig(agent_id=True, time=True, last_action=True))
    u, d = tiny.num_uavs, env.uav_obs_dim
    assert inputs.uav_dim == d + u + 1 + 4 and inputs.state_dim == env.state_dim + 1
    obs, state = inputs.observe(env.reset(seed=0))
    assert torch.equal(obs["uav"][..., d : d + u], torch.eye(u).expand(2, u, u))
    assert (obs["uav"][..., d + u] == 0).all() and (state[:, -1] == 0).all()
    assert torch.equal(obs["uav"][..., -4:], torch.zeros(2, u, 4))  # no move yet
    moves = torch.tensor([[0, 3], [2, 1]])
    inputs.played(moves)
    out = env.step(moves, torch.zeros(2, 3, dtype=torch.long))
    obs, state = inputs.observe(out)
    assert torch.equal(obs["uav"][..., :d], out.uav_obs)
    assert torch.equal(obs["uav"][..., -4:].argmax(-1), moves)
    assert torch.equal(obs["uav"][..., -4:].sum(-1), torch.ones(2, u))
    assert state[:, -1].tolist() == pytest.approx([1 / tiny.horizon] * 2)
    assert obs["user"].shape[-1] == env.user_obs_dim + tiny.num_users + 1


def test_relative_positions_scaled_by_the_sense_range_on_request(tiny):
    s = tiny.replace(
        sense_range=150.0,
        uav_start=[[0.0, 0.0], [100.0, 50.0]],
        user_positions=[[100.0, 0.0], [600.0, 500.0], [300.0, 300.0]],
    )
    env = UplinkEnv(s, dtype=torch.float64)
    out = env.reset(seed=0)
    obs, state = AgentInputs(env, InputConfig(relative_scale="sense")).observe(out)
    lay, ratio = env.obs_layout.uav, s.area / s.sense_range
    assert obs["uav"][0, 0, lay["uav_dx"]].tolist() == pytest.approx([100.0 / 150.0])
    assert obs["uav"][0, 0, lay["uav_dy"]].tolist() == pytest.approx([50.0 / 150.0])
    for name in ("gu_dx", "gu_dy"):
        assert torch.allclose(obs["uav"][..., lay[name]], out.uav_obs[..., lay[name]] * ratio)
    # Own positions and everything else stay as the model scales them.
    for name in ("own_xy", "gu_visible", "gu_average"):
        assert torch.equal(obs["uav"][..., lay[name]], out.uav_obs[..., lay[name]])
    assert torch.equal(state, out.state)


def test_own_service_is_what_a_gu_sent(tiny):
    # GUs 1 and 2 both ask UAV 1 (over GU 1 after its first move) at full power; GU 3 asks
    # nobody. UAV 1 serves the nearer GU 1; the next slot GU 1 goes quiet and GU 2 is served.
    s = tiny.replace(
        uav_start=[[0.0, 100.0], [500.0, 500.0]],
        user_positions=[[100.0, 100.0], [100.0, 300.0], [500.0, 100.0]],
    )
    env = UplinkEnv(s, dtype=torch.float64)
    inputs = AgentInputs(env, InputConfig(own_service=True))
    lay, seen = inputs.layouts["user"], env.obs_layout.uav["gu_average"]
    obs, _ = inputs.observe(env.reset(seed=0))
    assert inputs.user_dim == env.user_obs_dim + 2
    assert obs["user"][0, :, -2:].abs().sum() == 0  # nothing sent before the first slot
    full, moves = s.power_levels - 1, torch.tensor([[0, 2]])  # UAV 1 +x, UAV 2 -x
    averages = []
    for quiet in (None, 0):
        # A GU's action index is association * levels + level; 0 asks nobody.
        actions = [s.power_levels + full if i < 2 and i != quiet else 0 for i in range(3)]
        out = env.step(moves, torch.tensor([actions]))
        obs, _ = inputs.observe(out)
        x = obs["user"][0]
        averages.append(x[:, lay["own_average"]].flatten().tolist())
        served = x[:, lay["own_served"]].flatten().tolist()
        assert served == ([1.0, 0.0, 0.0] if quiet is None else [0.0, 1.0, 0.0])
        # A GU's own average is the one a UAV in range sees of it.
        assert float(x[0, lay["own_average"]][0]) == pytest.approx(
            float(out.uav_obs[0, 0, seen][0])
        )
    (first, _, _), (again, second, none) = averages
    assert first > 0 and again == pytest.approx(first / 2) and second > 0 and none == 0


def test_an_agent_taking_fewer_inputs_reads_its_own_within_every_input(tiny):
    # What an ensemble's member takes (`marl.rollout.EnsembleTeam`): its own inputs, read as
    # columns of the inputs of every member, equal the inputs it would build alone.
    members = [
        InputConfig(time=True, last_action=True),
        InputConfig(memory=True, forecast=True, coverage=True),
        InputConfig(memory=True, uav_memory=True, unseen=True),
        InputConfig(agent_id=True, own_service=True),
    ]
    # Relative positions in sense-range units, so that a scale lost on the way would show.
    scales = [dataclasses.replace(m, relative_scale="sense") for m in members]
    every = union_inputs(scales)
    assert every == InputConfig(**{f: True for f in BOOL_INPUTS}, relative_scale="sense")
    env = UplinkEnv(tiny, num_envs=3)
    built = [AgentInputs(env, c) for c in [every, *scales]]
    reads = [
        {k: columns(built[0].layouts[k], b.layouts[k]) for k in ("uav", "user")} for b in built[1:]
    ]
    generator = torch.Generator().manual_seed(0)
    out = env.reset(seed=0)
    for _ in range(tiny.horizon):
        obs = [b.observe(out)[0] for b in built]
        for own, read in zip(obs[1:], reads, strict=True):
            for kind, x in own.items():
                assert torch.equal(obs[0][kind][..., read[kind]], x)
        moves = torch.randint(env.layout.num_uav_actions, (3, tiny.num_uavs), generator=generator)
        gus = torch.randint(env.layout.num_user_actions, (3, tiny.num_users), generator=generator)
        for b in built:
            b.played(moves)
        out = env.step(moves, gus)
    # A segment the larger input lays out otherwise cannot be read from it.
    other = AgentInputs(UplinkEnv(tiny.replace(num_users=4), num_envs=1), InputConfig())
    with pytest.raises(ValueError, match="segment 'gu_visible'"):
        columns(built[0].layouts["uav"], other.layouts["uav"])
