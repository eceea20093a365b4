"""Agent inputs (marl.inputs): the extras an agent appends to its own observation."""

import dataclasses

import numpy as np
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
    # What an ensemble's member takes (`marl.policy.EnsembleTeam`): its own inputs, read as
    # columns of the inputs of every member, equal the inputs it would build alone.
    members = [
        InputConfig(time=True, last_action=True),
        InputConfig(memory=True, forecast=True, coverage=True),
        InputConfig(memory=True, uav_memory=True),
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


def away_from_a_gu(tiny):
    """UAV 1 starts 50 m from GU 1 with 150 m sensing; flying +x it loses it after two moves."""
    return tiny.replace(
        sense_range=150.0,
        uav_start=[[50.0, 100.0], [550.0, 550.0]],
        user_positions=[[100.0, 100.0], [300.0, 300.0], [550.0, 450.0]],
    )


def test_memory_keeps_the_last_sight_of_a_gu_gone_out_of_range(tiny):
    # One UAV flies away from a GU it starts next to: once out of range, the memory still
    # holds where it saw it (relative to where the UAV is now) and how long ago.
    s = away_from_a_gu(tiny)
    env = UplinkEnv(s, dtype=torch.float64)
    inputs = AgentInputs(env, InputConfig(memory=True))
    lay, m = inputs.layouts["uav"], s.num_users
    out = env.reset(seed=0)
    obs, _ = inputs.observe(out)
    assert obs["uav"][0, 0, lay["memory_known"]].tolist() == [1.0, 0.0, 0.0]
    moves = torch.tensor([[0, 2]])  # UAV 1 flies +x, UAV 2 -x
    last_sight = 0
    for t in range(1, 4):
        inputs.played(moves)
        out = env.step(moves, torch.zeros(1, m, dtype=torch.long))
        obs, _ = inputs.observe(out)
        if out.uav_obs[0, 0, env.obs_layout.uav["gu_visible"]][0] > 0:
            last_sight = t
            xy = out.uav_obs[0, 0, env.obs_layout.uav["own_xy"]] * s.area
    x = obs["uav"][0, 0]
    assert x[env.obs_layout.uav["gu_visible"]][0] == 0  # now out of sight (250 m away)
    assert x[lay["memory_known"]][0] == 1
    assert last_sight == 2  # 150 m away after two moves: still in range
    assert float(xy[0]) == pytest.approx(250.0)
    flown = 3 * s.step_length
    assert float(x[lay["memory_dx"]][0]) == pytest.approx((50.0 - flown) / s.area)
    assert float(x[lay["memory_dy"]][0]) == pytest.approx(0.0)
    assert float(x[lay["memory_age"]][0]) == pytest.approx(1 / s.horizon)
    # A GU never seen is all zeros.
    assert x[lay["memory_known"]][1] == 0 and x[lay["memory_dx"]][1] == 0


def test_forecast_lowers_a_remembered_average_as_one_over_t(tiny):
    # The same flight: GU 1 is served in slots 1-2 and last seen at slot 2; unserved since
    # (it requests nobody), its average at slot t is the average then x 2 / t, and in sight
    # the forecast is the average itself.
    s = away_from_a_gu(tiny)
    env = UplinkEnv(s, dtype=torch.float64)
    inputs = AgentInputs(env, InputConfig(memory=True, forecast=True))
    lay = inputs.layouts["uav"]
    inputs.observe(env.reset(seed=0))
    moves = torch.tensor([[0, 2]])
    # GU 1 requests UAV 1 at full power in the first two slots, then nobody.
    served = s.power_levels * 1 + (s.power_levels - 1)
    for t in range(1, 6):
        inputs.played(moves)
        users = torch.tensor([[served if t <= 2 else 0, 0, 0]])
        obs, _ = inputs.observe(env.step(moves, users))
        x = obs["uav"][0, 0]
        if t == 2:
            average_then = float(x[lay["gu_average"]][0])
            assert float(x[lay["memory_forecast"]][0]) == pytest.approx(average_then)
    assert average_then > 0 and x[env.obs_layout.uav["gu_visible"]][0] == 0
    assert float(x[lay["memory_forecast"]][0]) == pytest.approx(average_then * 2 / 5)
    assert float(x[lay["memory_average"]][0]) == pytest.approx(average_then)


def test_uav_memory_keeps_the_last_sight_of_another_uav(tiny):
    # Two UAVs 100 m apart fly apart (200 m a slot relative): with 350 m sensing they still
    # see each other after one slot, not after two; then each remembers where the other was.
    s = tiny.replace(sense_range=350.0, uav_start=[[250.0, 300.0], [350.0, 300.0]])
    env = UplinkEnv(s, dtype=torch.float64)
    inputs = AgentInputs(env, InputConfig(uav_memory=True))
    lay = inputs.layouts["uav"]
    obs, _ = inputs.observe(env.reset(seed=0))
    assert obs["uav"][0, :, lay["uav_memory_known"]].tolist() == [[1.0], [1.0]]
    moves = torch.tensor([[2, 0]])  # UAV 1 flies -x, UAV 2 +x
    for _ in range(2):
        inputs.played(moves)
        obs, _ = inputs.observe(env.step(moves, torch.zeros(1, 3, dtype=torch.long)))
    x = obs["uav"][0, 0]
    assert x[env.obs_layout.uav["uav_visible"]][0] == 0  # 500 m apart now
    assert x[lay["uav_memory_known"]][0] == 1
    # UAV 2 was last seen at slot 1 at 450 m; UAV 1 is at 50 m now.
    assert float(x[lay["uav_memory_dx"]][0]) * s.area == pytest.approx(450.0 - 50.0)
    assert float(x[lay["uav_memory_dy"]][0]) == pytest.approx(0.0)
    assert float(x[lay["uav_memory_age"]][0]) == pytest.approx(1 / s.horizon)
    # UAV 2 remembers UAV 1 the mirror way.
    assert float(obs["uav"][0, 1, lay["uav_memory_dx"]][0]) * s.area == pytest.approx(-400.0)


def test_coverage_points_to_the_nearest_spot_never_sensed(tiny):
    # A 600 m area has 30 m cells; a UAV in a corner with 100 m sensing covers the cells whose
    # centres lie within 100 m, and the nearest one left is just beyond that.
    s = tiny.replace(sense_range=100.0, uav_start=[[0.0, 0.0], [600.0, 600.0]])
    env = UplinkEnv(s, dtype=torch.float64)
    inputs = AgentInputs(env, InputConfig(coverage=True))
    lay = inputs.layouts["uav"]
    obs, _ = inputs.observe(env.reset(seed=0))
    x = obs["uav"][0, 0]
    centres = (np.arange(20) + 0.5) * 30.0
    dist = np.hypot(*np.meshgrid(centres, centres, indexing="ij"))
    assert float(x[lay["coverage_left"]][0]) == pytest.approx((dist > 100.0).mean())
    offset = np.array([float(x[lay["coverage_dx"]][0]), float(x[lay["coverage_dy"]][0])])
    assert np.hypot(*offset) * s.area == pytest.approx(dist[dist > 100.0].min())
    # The map remembers: after flying away, the corner stays covered.
    moves = torch.tensor([[0, 2]])
    for _ in range(3):
        inputs.played(moves)
        obs, _ = inputs.observe(env.step(moves, torch.zeros(1, 3, dtype=torch.long)))
    left = float(obs["uav"][0, 0, lay["coverage_left"]][0])
    assert left < (dist > 100.0).mean()
