"""The entity agent (`--agent entity`), the GU memory input, windows with burn-in, Polyak
targets, averaged weights and the best snapshot."""

import csv

import numpy as np
import pytest
import torch

from env import UplinkEnv
from marl.buffer import EpisodeBuffer
from marl.checkpoint import load_checkpoint
from marl.config import InputConfig, LearnerConfig
from marl.deploy import NumpyAgent
from marl.execution import load_policy
from marl.inputs import AgentInputs
from marl.learner import ValueDecompositionLearner, build_agents, build_mixer
from marl.rollout import Team, run_episodes
from marl.trainer import Trainer

from .conftest import run_module, small_config

ENTITY_INPUTS = InputConfig(time=True, last_action=True, memory=True, relative_scale="sense")
# Every input an entity token reads (GU memory with its forecast, UAV memory, coverage) and
# the own features an agent may add (a UAV's shares never seen, a GU's own service).
FULL_INPUTS = InputConfig(
    time=True,
    last_action=True,
    memory=True,
    forecast=True,
    uav_memory=True,
    coverage=True,
    unseen=True,
    own_service=True,
    relative_scale="sense",
)


def entity_team(env, hidden=16, seed=0, inputs_config=ENTITY_INPUTS, **learner):
    torch.manual_seed(seed)
    inputs = AgentInputs(env, inputs_config)
    config = LearnerConfig(hidden, "entity", **learner)
    return Team(build_agents(inputs, env.layout, config), inputs_config)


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


def test_unseen_counts_the_gus_never_seen_and_the_uavs_never_met(tiny):
    # With 150 m sensing UAV 1 sees GU 1 at the start, then flies out of its range; it never
    # sees GUs 2 and 3 nor meets UAV 2 (at least 450 m away throughout).
    s = away_from_a_gu(tiny)
    env = UplinkEnv(s, dtype=torch.float64)
    inputs = AgentInputs(env, InputConfig(memory=True, uav_memory=True, unseen=True))
    lay = inputs.layouts["uav"]
    obs, _ = inputs.observe(env.reset(seed=0))
    moves = torch.tensor([[0, 2]])  # UAV 1 flies +x, UAV 2 -x
    for _ in range(3):
        assert obs["uav"][0, 0, lay["unseen_gus"]].tolist() == pytest.approx([2 / 3])
        assert obs["uav"][0, 0, lay["unmet_uavs"]].tolist() == [1.0]
        inputs.played(moves)
        obs, _ = inputs.observe(env.step(moves, torch.zeros(1, 3, dtype=torch.long)))
    assert obs["uav"][0, 0, env.obs_layout.uav["gu_visible"]].sum() == 0  # GU 1 out of sight
    assert obs["uav"][0, 0, lay["unseen_gus"]].tolist() == pytest.approx([2 / 3])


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


def test_entity_encoder_ignores_the_order_of_the_gus(tiny):
    env = UplinkEnv(tiny, num_envs=1, dtype=torch.float32)
    team = entity_team(env)
    inputs = AgentInputs(env, ENTITY_INPUTS)
    obs, _ = inputs.observe(env.reset(seed=3))
    x = obs["uav"][0].clone()  # [U, D]
    x[:, inputs.layouts["uav"]["gu_visible"]] = 1.0  # every GU in sight, so order matters
    lay = inputs.layouts["uav"]
    perm = torch.tensor([2, 0, 1])
    swapped = x.clone()
    for name in lay.names:
        if name.startswith(("gu_", "memory_")):
            swapped[:, lay[name]] = x[:, lay[name]][:, perm]
    encoder = team.agents["uav"].encoder
    with torch.no_grad():
        assert torch.allclose(encoder(x), encoder(swapped), atol=1e-6)
        # ... but not what the GUs are: moving one GU changes the embedding.
        moved = x.clone()
        moved[:, lay["gu_dx"].start] += 0.3
        assert not torch.allclose(encoder(x), encoder(moved), atol=1e-4)


@pytest.mark.parametrize(
    "scheme, learner",
    [
        ("tapc", {}),
        ("tc", {}),
        ("tapc", {"gu_head": "per_uav", "token_relations": True}),
        ("fdma_tac", {"gu_head": "per_uav"}),
        ("tapc", {"inputs_config": FULL_INPUTS, "token_relations": True}),
        ("tc", {"inputs_config": FULL_INPUTS, "uav_head": "toward"}),
    ],
)
def test_numpy_executor_decides_like_the_entity_network(tiny, scheme, learner):
    env = UplinkEnv(tiny, num_envs=1, scheme=scheme)
    team = entity_team(env, hidden=24, seed=2, **learner)
    batch = run_episodes(env, team, seed=5, epsilon=lambda t: 0.5)
    for kind, net in team.agents.items():
        agent = NumpyAgent(net)
        with torch.no_grad():
            q_seq, _ = net(batch.obs[kind][0, :, 0].unsqueeze(0))
        h = agent.initial_state()
        for t in range(10):
            q, h = agent.step(batch.obs[kind][0, t, 0].numpy(), h)
            assert q == pytest.approx(q_seq[0, t].numpy(), abs=1e-5)


@pytest.mark.parametrize("scheme", ["tapc", "fdma_tac"])
def test_per_uav_head_values_each_association_by_its_uav(tiny, scheme):
    # Swapping two UAVs in a GU's input swaps the Q-values of associating with them (the
    # same weights value every UAV's token) and leaves those of no association alone.
    env = UplinkEnv(tiny.replace(num_uavs=3), num_envs=1, scheme=scheme)
    net = entity_team(env, hidden=16, seed=1, gu_head="per_uav").agents["user"]
    inputs = AgentInputs(env, ENTITY_INPUTS)
    lay = inputs.layouts["user"]
    x, _ = inputs.observe(env.reset(seed=2))
    x = x["user"][0].clone()  # [M, D]
    x[:, lay["uav_visible"]] = 1.0
    swapped = x.clone()
    for name in ("uav_visible", "uav_dx", "uav_dy"):
        columns = x[:, lay[name]]
        swapped[:, lay[name]] = columns[:, [1, 0, 2]]
    levels = env.layout.num_user_actions // 4
    # The GRU's input changes too (the ordered tokens), so the head is compared on one h.
    h = torch.randn(len(x), 16)
    with torch.no_grad():
        head = net.head(h, net.encoder.encode(x)[1]).view(-1, 4, levels)
        head_swapped = net.head(h, net.encoder.encode(swapped)[1]).view(-1, 4, levels)
    assert torch.allclose(head_swapped[:, [0, 2, 1, 3]], head, atol=1e-6)
    assert not torch.allclose(head[:, 1], head[:, 2], atol=1e-4)


def test_toward_head_adds_each_targets_weight_times_the_moves_heading(tiny):
    # With every weight fixed to 1 for the GUs in sight and 0 for the rest, the toward part
    # of a move's Q-value is the sum over the visible GUs of the move's projection on
    # offset / sqrt(|offset|^2 + reach^2): a GU far off +x pulls +x by nearly 1.
    env = UplinkEnv(tiny, num_envs=1, scheme="tc")
    net = entity_team(env, inputs_config=FULL_INPUTS, uav_head="toward").agents["uav"]
    with torch.no_grad():
        for name, (_, _, out) in net.toward.items():
            out.weight.zero_()
            out.bias.fill_(1.0 if name == "gus" else 0.0)
        net.toward_spot.weight.zero_()
        net.toward_spot.bias.zero_()
    lay = AgentInputs(env, FULL_INPUTS).layouts["uav"]
    x = torch.zeros(1, 1, lay.dim)
    gu = lambda field, i: lay[field].start + i  # noqa: E731
    x[..., gu("gu_visible", 0)], x[..., gu("gu_dx", 0)] = 1.0, 3.0  # far off +x
    x[..., gu("gu_visible", 1)], x[..., gu("gu_dy", 1)] = 1.0, -net.reach  # one move off -y
    x[..., gu("gu_dx", 2)] = 5.0  # not visible: no pull
    with torch.no_grad():
        q = net.toward_q(x, torch.zeros(1, 1, net.hidden), net.encoder.encode(x)[1])[0, 0]
    far, near = 3.0 / (9.0 + net.reach**2) ** 0.5, 0.5**0.5
    # moves 0..3: +x, +y, -x, -y
    assert q.tolist() == pytest.approx([far, -near, -far, near], abs=1e-5)
    # One move in sense-range units (the inputs scale relative positions by the sense range).
    assert net.reach == pytest.approx(tiny.step_length / tiny.sense_range)


def test_token_relations_give_each_gu_the_margin_of_the_nearest_other_uav():
    from marl.networks import MARGIN_CLIP, gu_margin

    gu = torch.tensor([[[1.0, 0.0], [0.0, 0.5], [0.0, -3.0]]])  # [1, M=3, 2], own UAV at 0
    uav = torch.tensor([[[1.0, 0.5], [5.0, 5.0]]])  # [1, 2, 2]
    visible = torch.tensor([[True, False]])
    margin = gu_margin(gu, uav, visible)[0, :, 0]
    # GU 1: the visible UAV is 0.5 away, the agent 1.0: margin -0.5 (another UAV is nearer).
    # GU 2: 1.0 against 0.5: +0.5. GU 3: 3.64 against 3: +0.64. The far UAV is out of sight.
    expected = [0.5 - 1.0, 1.0 - 0.5, (1.0 + 3.5**2) ** 0.5 - 3.0]
    assert margin.tolist() == pytest.approx(expected, abs=1e-6)
    none_in_sight = gu_margin(gu, uav, torch.tensor([[False, False]]))[0, :, 0]
    assert none_in_sight.tolist() == [MARGIN_CLIP] * 3


def test_entity_execution_is_decentralized(tiny):
    env = UplinkEnv(tiny, num_envs=1)
    team = entity_team(env)
    inputs = AgentInputs(env, ENTITY_INPUTS)
    out = env.reset(seed=0)
    obs, _ = inputs.observe(out)
    avail = {"uav": out.uav_avail > 0, "user": out.user_avail > 0}
    hidden = team.initial_state(1, {"uav": 2, "user": 3})
    with torch.no_grad():
        base = {k: net.step(obs[k][0], hidden[k])[0] for k, net in team.agents.items()}
        for kind in ("uav", "user"):
            changed = {k: v.clone() for k, v in obs.items()}
            changed[kind][0, 0] = torch.rand_like(changed[kind][0, 0])
            q = team.agents[kind].step(changed[kind][0], hidden[kind])[0]
            assert torch.equal(q[1:], base[kind][1:]) and not torch.equal(q[0], base[kind][0])
    actions, _ = team.act(obs, avail, hidden)
    assert actions["uav"].shape == (1, 2)


def filled_buffer(tiny, episodes=4):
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


def test_windows_are_slices_of_their_episodes_with_burn_in_out_of_the_loss(tiny):
    buffer, whole, _, _ = filled_buffer(tiny)
    gen = torch.Generator().manual_seed(0)
    slots, burn = 6, 4
    for _ in range(20):
        w = buffer.sample_windows(4, slots, burn, gen)
        assert w.obs["uav"].shape[1] == slots + burn + 1
        assert w.reward.shape[1] == slots + burn
        # Exactly `slots` trained slots per window, all after its burn-in.
        assert w.loss_mask.sum(1).tolist() == [float(slots)] * 4
        for b in range(4):
            # The window is a contiguous piece of one stored episode.
            match = [
                (e, t0)
                for e in range(4)
                for t0 in range(tiny.horizon - slots - burn + 1)
                if torch.equal(w.reward[b], whole.reward[e, t0 : t0 + slots + burn])
                and torch.equal(w.obs["user"][b], whole.obs["user"][e, t0 : t0 + slots + burn + 1])
            ]
            assert match, "window is not a slice of a stored episode"
            e, t0 = match[0]
            trained = w.loss_mask[b].nonzero().flatten()
            first = int(trained[0])
            # Burn-in before the trained slots: `burn` slots, or the episode's own start.
            assert first == burn or t0 == 0
            assert bool(w.truncated[b]) == (t0 + slots + burn < tiny.horizon)
    with pytest.raises(ValueError, match="exceeds the horizon"):
        buffer.sample_windows(4, tiny.horizon, 1, gen)


def test_a_window_of_the_whole_episode_has_the_whole_episode_loss(tiny):
    buffer, whole, team, env = filled_buffer(tiny)
    cfg = LearnerConfig(hidden=16, td_lambda=0.6)
    mixer = build_mixer("hc_qmix", [2, 3], buffer.state.shape[-1], cfg)
    learner = ValueDecompositionLearner(team.agents, mixer, cfg)
    w = buffer.sample_windows(4, tiny.horizon, 0, torch.Generator().manual_seed(0))
    assert not w.truncated.any()
    order = [int((whole.reward == r).all(1).nonzero()[0]) for r in w.reward]
    ref = buffer.sample(4, torch.Generator().manual_seed(1))
    ref_order = [int((whole.reward == r).all(1).nonzero()[0]) for r in ref.reward]
    assert sorted(order) == sorted(ref_order) == [0, 1, 2, 3]
    with torch.no_grad():
        loss_w, _ = learner.loss(w)
        loss_whole, _ = learner.loss(ref)
        assert float(loss_w) == pytest.approx(float(loss_whole), rel=1e-5)
        # A window cut before its episode's end bootstraps from the step after it: taking
        # its last slot as terminal instead gives another loss.
        short = buffer.sample_windows(4, 5, 2, torch.Generator().manual_seed(3))
        assert short.truncated.all()
        _, info = learner.loss(short)
        short.truncated = torch.zeros_like(short.truncated)
        _, terminal = learner.loss(short)
        assert info["target_mean"] > terminal["target_mean"]


def test_polyak_targets_move_by_tau(tiny):
    _, _, team, _ = filled_buffer(tiny)
    cfg = LearnerConfig(hidden=16, target_tau=0.25)
    mixer = build_mixer("hc_qmix", [2, 3], 10, cfg)
    learner = ValueDecompositionLearner(team.agents, mixer, cfg)
    before = [p.clone() for p in learner.target_agents.parameters()]
    with torch.no_grad():
        for p in learner.agents.parameters():
            p.add_(1.0)
    learner.soft_update_targets(0.25)
    for old, new, online in zip(
        before, learner.target_agents.parameters(), learner.agents.parameters(), strict=True
    ):
        assert torch.allclose(new, old + 0.25 * (online - old))


def test_the_averaged_agents_are_the_mean_of_the_online_snapshots(tiny):
    _, batch, team, _ = filled_buffer(tiny)
    cfg = LearnerConfig(hidden=16, average_from_slots=1)
    learner = ValueDecompositionLearner(team.agents, build_mixer("vdn", [2, 3], 10, cfg), cfg)
    snapshots = []
    for _ in range(3):
        learner.train_step(batch)
        learner.add_to_average()
        snapshots.append([p.clone() for p in learner.agents.parameters()])
    assert learner.averaged == 3
    for i, average in enumerate(learner.average_agents.parameters()):
        mean = sum(s[i] for s in snapshots) / 3
        assert torch.allclose(average, mean, atol=1e-6)
    assert not all(torch.equal(s0, s2) for s0, s2 in zip(snapshots[0], snapshots[2], strict=True))


def test_a_run_that_averages_validates_and_ships_the_mean_once_it_begins(tmp_path):
    # tiny.yaml: 4 envs x 20 slots per collection; averaging begins at the third collection.
    cfg = small_config(tmp_path, average_from_slots=240, episodes=24)
    Trainer(cfg).run()
    run = tmp_path / "run"
    data = load_checkpoint(run / "checkpoint.pt")
    online, average = data["agents"], data["average_agents"]
    # Collections 3-6 ran one update each after the buffer filled: all four are averaged.
    assert data["averaged"] == 4
    assert any(not torch.equal(online[k], average[k]) for k in online)
    shipped = load_policy(run / "checkpoint.pt").team.agents.state_dict()
    assert all(torch.equal(shipped[k], average[k]) for k in average)
    rows = [r for r in csv.DictReader(open(run / "metrics.csv")) if r["eval_gamma_f_gbit"]]
    # Episode 8 is scored before averaging (online only), 16 and 24 as the mean beside it.
    assert [r["eval_online_gamma_f_gbit"] != "" for r in rows] == [False, True, True]
    assert float(rows[-1]["eval_gamma_f_gbit"]) == pytest.approx(data["evaluations"][-1][1])


def test_the_learning_rate_falls_linearly_to_lr_end_over_the_anneal(tmp_path):
    # tiny.yaml: 4 envs x 20 slots = 80 slots per collection; the anneal ends at 300.
    cfg = small_config(tmp_path, lr=1e-3, lr_anneal_slots=300, lr_end=2e-4, episodes=8)
    trainer = Trainer(cfg)
    assert [trainer.learning_rate(s) for s in (0, 150, 300, 900)] == pytest.approx(
        [1e-3, 6e-4, 2e-4, 2e-4]
    )
    trainer.run()
    # Two collections: the last updates ran at the rate of the 160 slots collected by then.
    lr = load_checkpoint(tmp_path / "run" / "checkpoint.pt")["optimizer"]["param_groups"][0]["lr"]
    assert lr == pytest.approx(trainer.learning_rate(160)) and lr < 1e-3


def test_entity_training_keeps_the_best_snapshot_and_it_loads(tmp_path):
    cfg = small_config(
        tmp_path,
        agent="entity",
        uav_head="toward",
        memory=True,
        coverage=True,
        last_action=True,
        chunk_slots=8,
        burn_in_slots=4,
        target_tau=0.05,
        episodes=24,
    )
    Trainer(cfg).run()
    run = tmp_path / "run"
    best = load_checkpoint(run / "best.pt")
    final = load_checkpoint(run / "checkpoint.pt")
    scores = [e[1] for e in final["evaluations"]]
    assert len(scores) >= 2
    # best.pt holds the snapshot of the best validation score, taken when it was scored.
    assert best["evaluations"][-1][1] == max(scores)
    policy = load_policy(run / "best.pt")
    assert policy.config.learner.agent == "entity" and policy.config.inputs.memory
    assert policy.config.learner.uav_head == "toward"
    assert np.isfinite(best["evaluations"][-1][1])


@pytest.mark.parametrize(
    "args, message",
    [
        (("--chunk-slots", 18, "--burn-in-slots", 5), "--chunk-slots + --burn-in-slots: 18 + 5"),
        (("--burn-in-slots", 5), "--burn-in-slots: needs --chunk-slots > 0"),
        (("--agent", "attention"), "--agent: unknown value 'attention'; allowed: fc, entity"),
        (("--target-tau", 2), "--target-tau: must be in [0, 1], got 2.0"),
        (("--average-from-slots", -1), "--average-from-slots: must be >= 0, got -1"),
        (("--lr-anneal-slots", 10, "--lr-end", 1), "--lr-end: must be in (0, --lr = 0.0005]"),
        (
            ("--gu-head", "per_uav"),
            "--gu-head, --uav-head and --token-relations: need --agent entity",
        ),
        (("--uav-head", "toward"), "--gu-head, --uav-head and --token-relations: need"),
        (("--agent", "entity", "--uav-head", "pointer"), "--uav-head: unknown value 'pointer'"),
        (("--input-forecast",), "--input-forecast: needs --input-memory"),
        (
            ("--input-unseen", "--input-memory"),
            "--input-unseen: needs --input-memory and --input-uav-memory",
        ),
        (
            ("--agent", "entity", "--gu-head", "per_uav", "--scheme", "tpc"),
            "--gu-head per_uav: the GU actions of --scheme tpc name no UAV",
        ),
        (("--agent", "entity", "--gu-head", "pointer"), "--gu-head: unknown value 'pointer'"),
    ],
)
def test_bad_learning_options_are_one_line_and_leave_no_run(tmp_path, args, message):
    run = tmp_path / "run"
    result = run_module(
        "marl.train", "--scenario", "scenarios/tiny.yaml", "--episodes", 4, "--run-dir", run, *args
    )
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not run.exists()


def test_a_config_from_before_the_advice_was_removed_loads_only_without_it():
    from marl.config import TrainConfig

    data = TrainConfig().to_dict()
    data["inputs"]["rule_advice"] = False
    assert TrainConfig.from_dict(data) == TrainConfig()
    data["inputs"]["rule_advice"] = True
    with pytest.raises(ValueError, match="--input-rule-advice was removed"):
        TrainConfig.from_dict(data)


@pytest.mark.parametrize("rule_for", ["uav", "user"])
def test_swapped_team_plays_the_rule_for_one_half_and_the_network_for_the_other(tiny, rule_for):
    from marl.rollout import RuleActor, SwappedTeam

    env = UplinkEnv(tiny, num_envs=3)
    team = entity_team(env, gu_head="per_uav", token_relations=True)
    swapped = SwappedTeam(env, team, rule_for)
    batch = run_episodes(env, swapped, seed=4)
    # Replaying the recorded inputs: the rule's half made exactly the rule's decisions on
    # the bare observations, the other half the network's greedy ones.
    rule, counts = RuleActor(env), {"uav": 2, "user": 3}
    rule_hidden, team_hidden = rule.initial_state(3, counts), team.initial_state(3, counts)
    for t in range(tiny.horizon):
        obs = {k: batch.obs[k][:, t] for k in team.kinds}
        avail = {k: batch.avail[k][:, t] for k in team.kinds}
        bare = {k: swapped.bare(x, k) for k, x in obs.items()}
        ruled, rule_hidden = rule.act(bare, avail, rule_hidden)
        learned, team_hidden = team.act(obs, avail, team_hidden)
        rule_hidden["uav"] = batch.actions["uav"][:, t].numpy()
        for kind in team.kinds:
            expected = ruled[kind] if kind == rule_for else learned[kind]
            assert torch.equal(batch.actions[kind][:, t], expected), (t, kind)
    # The bare observation is the env's own: relative positions back in area units.
    out = env.reset(seed=4)
    inputs = AgentInputs(env, ENTITY_INPUTS)
    obs, _ = inputs.observe(out)
    assert torch.allclose(swapped.bare(obs["uav"], "uav"), out.uav_obs, atol=1e-6)
    assert torch.allclose(swapped.bare(obs["user"], "user"), out.user_obs, atol=1e-6)


def test_rule_for_a_missing_half_is_one_line(tmp_path):
    cfg = small_config(tmp_path, scheme="tc", episodes=4)
    Trainer(cfg).run()
    checkpoint = tmp_path / "run" / "checkpoint.pt"
    result = run_module(
        "marl.evaluate", "--checkpoint", checkpoint, "--scenario", "scenarios/tiny.yaml",
        "--rule-for", "user",
    )  # fmt: skip
    assert result.returncode == 2
    assert "--rule-for: the policy has no 'user' agents; it has uav" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
