"""The local Q-networks (`marl.networks`): the entity agent, its GU and UAV heads, and the
numpy executor that runs them on board (`marl.deploy`)."""

import pytest
import torch

from env import UplinkEnv
from marl.compiled import EXECUTORS
from marl.deploy import NumpyAgent, NumpyEnsemble
from marl.inputs import AgentInputs
from marl.rollout import run_episodes

from .conftest import ENTITY_INPUTS, FULL_INPUTS, entity_team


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
@pytest.mark.parametrize("executor", EXECUTORS)
def test_numpy_executor_decides_like_the_entity_network(tiny, scheme, learner, executor):
    env = UplinkEnv(tiny, num_envs=1, scheme=scheme)
    team = entity_team(env, hidden=24, seed=2, **learner)
    batch = run_episodes(env, team, seed=5, epsilon=lambda t: 0.5)
    for kind, net in team.agents.items():
        agent = NumpyAgent(net, executor)
        with torch.no_grad():
            q_seq, _ = net(batch.obs[kind][0, :, 0].unsqueeze(0))
        h = agent.initial_state()
        for t in range(10):
            q, h = agent.step(batch.obs[kind][0, t, 0].numpy(), h)
            assert q == pytest.approx(q_seq[0, t].numpy(), abs=1e-5)


@pytest.mark.parametrize(
    "scheme, learner",
    [
        ("tapc", {"gu_head": "per_uav", "token_relations": True}),
        ("tc", {"inputs_config": FULL_INPUTS, "uav_head": "toward", "token_relations": True}),
    ],
)
@pytest.mark.parametrize("executor", EXECUTORS)
def test_an_ensemble_of_entity_networks_runs_stacked_as_torch_means(
    tiny, scheme, learner, executor
):
    # Three members of one architecture are one stacked network; a fourth of another
    # hidden size is its own stack; the mean Q-values are torch's, slot after slot.
    env = UplinkEnv(tiny, num_envs=1, scheme=scheme)
    teams = [entity_team(env, hidden=24, seed=s, **learner) for s in (1, 2, 3)]
    teams.append(entity_team(env, hidden=16, seed=4, **learner))
    batch = run_episodes(env, teams[0], seed=5, epsilon=lambda t: 0.5)
    for kind in teams[0].agents:
        nets = [team.agents[kind] for team in teams]
        deployed = NumpyEnsemble(nets, executor=executor)
        assert sorted(stack.size for stack, _ in deployed.stacks) == [1, 3]
        obs = batch.obs[kind][0, :, 0]
        with torch.no_grad():
            mean = torch.stack([net(obs.unsqueeze(0))[0][0] for net in nets]).mean(0)
        h = deployed.initial_state()
        for t in range(10):
            q, h = deployed.step(obs[t].numpy(), h)
            assert q == pytest.approx(mean[t].numpy(), abs=1e-5)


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
