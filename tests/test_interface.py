"""The distributed-policy interface: the rule and every kind of checkpoint play through it
exactly as their batched forms do, on-board inputs equal the batched ones, every episode gets
agents of its own, and a policy that breaks the interface is one error that names it."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from env import UplinkEnv
from marl.compiled import EXECUTORS, CompiledInputs
from marl.execution import load_policy, local_rule_plans, rollout_plans
from marl.inputs import AgentInputs
from marl.onboard import (
    CheckpointPolicy,
    OnboardInputs,
    default_name,
    distributed_policy,
    policy_specs,
)
from policies.interface import PolicyError, load_factory
from policies.local_rule import LocalRulePolicy
from policies.play import decision_latency, play_policy

from .conftest import FULL_INPUTS, ROOT, run_module

SHIPPED = ROOT / "checkpoints"


def differing(played, reference) -> list[tuple[int, str]]:
    """The (episode, array) pairs in which two plays' plans differ."""
    return [
        (episode, name)
        for episode, ((_, mine, _), (_, theirs, _)) in enumerate(
            zip(played, reference, strict=True)
        )
        for name, array in mine.arrays().items()
        if not np.array_equal(array, theirs.arrays()[name])
    ]


@pytest.mark.parametrize("sense_range", [None, 3000.0])
def test_the_rule_through_the_interface_plays_the_batched_rules_plans(paper, sense_range):
    seeds = [0, 1]
    played = play_policy(LocalRulePolicy(paper, sense_range=sense_range), paper, seeds)
    assert differing(played, local_rule_plans(paper, seeds, sense_range)) == []
    assert differing(played, local_rule_plans(paper, [1, 2], sense_range)) != []  # can fail


@pytest.mark.parametrize("executor", EXECUTORS)
@pytest.mark.parametrize(
    "name",
    [
        "hc_qmix_tapc_paper",  # the entity agent, every input
        "hc_qmix_tapc_paper_distilled",
        "hc_qmix_tc_paper",  # no GU agents
        "hc_qmix_tapc_paper_full_sensing_fc",  # the paper's FC agent, observing at 3000 m
    ],
)
def test_checkpoints_through_the_interface_play_the_batched_teams_plans(paper, name, executor):
    policy = load_policy(SHIPPED / f"{name}.pt")
    seeds = [3]  # a whole paper episode each: 150 slots of every agent's decisions
    played = play_policy(CheckpointPolicy(policy, executor=executor), paper, seeds)
    assert differing(played, rollout_plans(policy, paper, seeds)) == []


@pytest.mark.parametrize("executor", EXECUTORS)
def test_an_ensembles_agents_compute_the_torch_teams_q_values_slot_by_slot(paper, executor):
    # Six members' mean Q-values tie more often than one network's: a tie broken by float32
    # rounding can differ even between two batch sizes of the torch team, so the agents are
    # held to the team's Q-values, on the team's own inputs, along a whole episode.
    policy = load_policy(SHIPPED / "hc_qmix_tapc_paper_ensemble.pt")
    team, onboard = policy.team, CheckpointPolicy(policy, executor=executor)
    env = UplinkEnv(paper, num_envs=1)
    inputs = AgentInputs(env, team.inputs)
    agents = {k: [onboard.agent(k, i) for i in range(n)] for k, n in (("uav", 4), ("user", 5))}
    hidden = team.initial_state(1, {"uav": 4, "user": 5})
    out, worst = env.reset(seed=[3]), 0.0
    for _ in range(paper.horizon):
        x, _ = inputs.observe(out)
        own = torch.stack(
            [out.state[:, env.obs_layout.state["average"]], (out.info["rates"] > 0).float()], -1
        )
        actions = {}
        for kind, row in agents.items():
            with torch.no_grad():
                q, hidden[kind] = team.q_step(kind, x[kind][0], hidden[kind])
            obs = (out.uav_obs if kind == "uav" else out.user_obs)[0].numpy()
            for i, agent in enumerate(row):
                mine = agent.q_values(obs[i], own[0, i].numpy() if kind == "user" else None)
                worst = max(worst, float(np.abs(mine - q[i].numpy()).max()))
            actions[kind] = q.argmax(-1)
        for i, agent in enumerate(agents["uav"]):
            agent.inputs.played(int(actions["uav"][i]))
        inputs.played(actions["uav"].unsqueeze(0))
        out = env.step(actions["uav"].unsqueeze(0), actions["user"].unsqueeze(0))
    assert worst < 1e-4


@pytest.mark.parametrize("executor", EXECUTORS)
@pytest.mark.parametrize(
    "relative_scale, changes",
    [
        ("area", {}),
        ("sense", {}),
        ("sense", {"memory": False, "forecast": False, "agent_id": False}),  # UAV memory alone
        ("area", {"uav_memory": False, "coverage": False, "last_action": False, "time": False}),
    ],
)
def test_onboard_inputs_equal_the_batched_inputs_agent_by_agent(
    tiny, relative_scale, changes, executor
):
    changes = {"agent_id": True, **changes}
    config = dataclasses.replace(FULL_INPUTS, relative_scale=relative_scale, **changes)
    env = UplinkEnv(tiny, num_envs=2)
    batched = AgentInputs(env, config)
    counts = {"uav": env.num_uavs, "user": env.num_user_agents}
    moves = env.layout.num_uav_actions

    def made(kind, index):
        inputs = OnboardInputs(kind, index, tiny, config, moves)
        return CompiledInputs(inputs) if executor == "numba" else inputs

    onboard = [{k: [made(k, i) for i in range(n)] for k, n in counts.items()} for _ in range(2)]
    generator = torch.Generator().manual_seed(0)
    out = env.reset(seed=[0, 1])
    for _ in range(tiny.horizon):
        inputs, _ = batched.observe(out)
        average = out.state[:, env.obs_layout.state["average"]]
        own = torch.stack([average, (out.info["rates"] > 0).float()], -1).numpy()
        for b, team in enumerate(onboard):
            for kind, agents in team.items():
                for i, agent in enumerate(agents):
                    view = own[b, i] if kind == "user" else None
                    obs = (out.uav_obs if kind == "uav" else out.user_obs)[b, i].numpy()
                    assert np.array_equal(agent.observe(obs, view), inputs[kind][b, i].numpy())
        uav = torch.randint(moves, (2, env.num_uavs), generator=generator)
        user = torch.randint(env.layout.num_user_actions, (2, env.num_users), generator=generator)
        batched.played(uav)
        for b, team in enumerate(onboard):
            for i, agent in enumerate(team["uav"]):
                agent.played(int(uav[b, i]))
        out = env.step(uav, user)


class Counting:
    """A policy whose agents count themselves and refuse to act before a reset."""

    scheme = "tpc"

    def __init__(self, scenario):
        self.made = []

    def agent(self, kind, index):
        policy = self

        class Agent:
            def __init__(self):
                self.acts, self.resets = 0, 0
                policy.made.append(self)

            def reset(self):
                self.resets += 1

            def act(self, obs, avail, own):
                assert self.resets == 1 and obs.dtype == np.float32 and avail.dtype == bool
                assert (own is None) == (kind == "uav") and (own is None or own.shape == (2,))
                self.acts += 1
                return np.int64(self.acts % len(avail))

        return Agent()


def test_every_episode_gets_agents_of_its_own(tiny):
    policy = Counting(tiny)
    results = play_policy(policy, tiny, [0, 1, 2])
    assert len(results) == 3 and not any(m.violations for _, _, m in results)
    agents = tiny.num_uavs + tiny.num_users
    assert len(policy.made) == 3 * agents
    assert all(a.acts == tiny.horizon and a.resets == 1 for a in policy.made)


def test_decision_latency_times_every_kind_of_agent(tiny):
    latency = decision_latency(LocalRulePolicy(tiny), tiny, episodes=1)
    assert set(latency) == {"uav_agent_us", "user_agent_us", "agent_us", "team_slot_us"}
    assert latency["agent_us"] == max(latency["uav_agent_us"], latency["user_agent_us"])
    # A team slot is every agent's decision one after another: at least the slower agent's.
    assert latency["team_slot_us"] >= latency["uav_agent_us"]


def answering(action):
    class Policy:
        scheme = "tapc"

        def agent(self, kind, index):
            class Agent:
                def reset(self):
                    pass

                def act(self, obs, avail, own):
                    if isinstance(action, Exception):
                        raise action
                    return action

            return Agent()

    return Policy()


@pytest.mark.parametrize(
    "action, message",
    [
        (1.5, "returned 1.5 (float); expected an int"),
        (np.array([1, 2]), "(ndarray); expected an int"),
        (True, "(bool); expected an int"),
        (99, "returned action 99; allowed: 0..3"),
        (-1, "returned action -1; allowed: 0..3"),
        (RuntimeError("lost"), "uav 0.act raised RuntimeError('lost') at slot 0"),
    ],
)
def test_a_policy_that_breaks_the_interface_is_one_error_naming_it(tiny, action, message):
    with pytest.raises(PolicyError, match="^policy mine: ") as error:
        play_policy(answering(action), tiny, [0], name="mine")
    assert message in str(error.value)


def test_an_unavailable_action_is_refused():
    from policies.play import _checked

    with pytest.raises(PolicyError, match="returned action 2, which is not available"):
        _checked("mine", "user", 1, 3, 2, np.array([True, True, False]))


def test_targets_resolve_or_name_the_problem(tiny, tmp_path):
    assert isinstance(distributed_policy("rule", tiny), LocalRulePolicy)
    assert callable(load_factory("policies.local_rule:make"))
    (tmp_path / "fails.py").write_text("raise ImportError('broken')\n")
    (tmp_path / "mine.py").write_text(
        "class P:\n    scheme = 'nope'\n    def agent(self, k, i): ...\n"
        "def make(scenario):\n    return P()\ndef boom(scenario):\n    raise KeyError('x')\n"
    )
    for target, message in (
        ("examples/nope.py:make", "no file examples/nope.py"),
        ("no_such_module:make", "no module 'no_such_module'"),
        (f"{tmp_path}/fails.py:make", "fails to import: ImportError('broken')"),
        ("examples/greedy.py:nope", "has no callable 'nope'"),
        ("examples/greedy.py", "expected MODULE:FACTORY"),
        (f"{tmp_path}/mine.py:make", "scheme: unknown value 'nope'"),
        (f"{tmp_path}/mine.py:boom", "its factory failed: KeyError('x')"),
        (str(SHIPPED / "hc_qmix_tapc_paper.pt"), "num_uavs = 2 but the policy was trained"),
        ("missing.pt", "checkpoint 'missing.pt' does not exist"),
    ):
        with pytest.raises(PolicyError, match="^policy x: ") as error:
            distributed_policy(target, tiny, "x")
        assert message in str(error.value), target


def test_rows_are_named_by_the_user_or_after_the_target():
    assert default_name("examples/greedy.py:make") == "greedy"
    assert default_name("examples.greedy:make") == "greedy"
    assert default_name("checkpoints/hc_qmix_tapc_paper.pt") == "hc_qmix_tapc_paper"
    assert policy_specs(["rule", "g=examples/greedy.py:make"]) == [
        ("rule", "rule"),
        ("g", "examples/greedy.py:make"),
    ]
    with pytest.raises(PolicyError, match="a row named 'rule' is already given"):
        policy_specs(["rule", "rule=examples/greedy.py:make"])


def test_evaluate_plays_a_users_policy_and_refuses_a_bad_one_writing_nothing(tmp_path):
    tiny = ("--scenario", "scenarios/tiny.yaml", "--episodes", 2)
    plans = tmp_path / "plans"
    proc = run_module(
        "marl.evaluate", "--policy", "examples/greedy.py:make", "--policy", "rule", *tiny,
        "--save-plans", plans, "--json",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    greedy, rule = (json.loads(line) for line in proc.stdout.splitlines())
    assert (greedy["policy"], rule["policy"]) == ("greedy", "rule")
    assert (greedy["algo"], rule["algo"]) == ("own", "local_rule")
    assert greedy["latency"]["agent_us"] > 0 and rule["latency"]["team_slot_us"] > 0
    assert greedy["per_episode_gbit"] != rule["per_episode_gbit"]
    assert sorted(p.name for p in (plans / "greedy").iterdir()) == [
        "plan_seed1000.npz",
        "plan_seed1001.npz",
    ]
    bad = tmp_path / "bad.py"
    bad.write_text(
        "class A:\n    def reset(self): pass\n    def act(self, obs, avail, own): return 7.0\n"
        "class P:\n    scheme = 'tapc'\n    def agent(self, kind, index): return A()\n"
        "def make(scenario): return P()\n"
    )
    out = tmp_path / "none"
    proc = run_module("marl.evaluate", "--policy", f"{bad}:make", *tiny, "--save-plans", out)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "policy bad: uav 0 at slot 0 returned 7.0 (float); expected an int" in proc.stderr
    assert not out.exists()


def test_an_exported_actor_that_samples_draws_from_its_softmax_and_replays(tiny, tmp_path):
    """`decide: sample`: each agent's draws follow the softmax of its logits over the available
    actions (a chi-square bound at p = 1e-4), each agent and episode with a stream of its own,
    the same on every run."""
    from marl.onboard import MlpPolicy, read_mlp_policy, save_mlp_policy

    rng = np.random.default_rng(0)
    dim, actions = 6, 5
    layers = [(rng.normal(size=(8, dim)), rng.normal(size=8))]
    layers.append((rng.normal(size=(actions, 8)), rng.normal(size=actions)))
    groups = {"uav": {"layers": layers, "shared": True}}
    save_mlp_policy(tmp_path / "p.pt", tiny, "tapc", groups, "relu", {}, decide="sample")
    payload = read_mlp_policy(tmp_path / "p.pt")
    obs = rng.uniform(-1, 1, dim).astype(np.float32)
    avail = np.array([True, True, False, True, True])
    hidden = np.maximum(layers[0][0].astype(np.float32) @ obs + layers[0][1], 0)
    logits = np.where(avail, layers[1][0] @ hidden + layers[1][1], -np.inf)
    expected = np.exp(logits - logits.max()) / np.exp(logits - logits.max()).sum()

    def draws(policy, index, n=4000):
        agent = policy.agent("uav", index)
        return np.array([agent.act(obs, avail, None) for _ in range(n)])

    first = draws(MlpPolicy(payload), 0)
    counts = np.bincount(first, minlength=actions)
    assert counts[2] == 0  # an unavailable action is never drawn
    keep = avail & (expected * len(first) > 5)
    chi2 = ((counts[keep] - len(first) * expected[keep]) ** 2 / (len(first) * expected[keep])).sum()
    assert chi2 < 23.5  # the chi-square 1e-4 quantile at 4 degrees of freedom (or fewer)
    again = MlpPolicy(payload)
    assert np.array_equal(draws(again, 0), first)  # the same seed: the same draws
    assert not np.array_equal(draws(again, 0), first)  # the next episode: new draws
    assert not np.array_equal(draws(MlpPolicy(payload), 1), first)  # another agent: its own
    payload["decide"] = "greedy"
    assert set(draws(MlpPolicy(payload), 0, 20)) == {int(np.argmax(logits))}
