"""The local rule (policies.local_rule): what it does, that it is decentralized, and that one
implementation acts the same batched (training) and at batch 1 (on board)."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from env import Scenario, UplinkEnv
from marl.execution import RuleActor, local_rule_plans, play_layouts, summarize
from marl.rollout import availability, run_episodes
from policies.local_rule import LocalRule

from .conftest import run_module

WIDE = dict(area=2000.0, horizon=20, sense_range=500.0)


def first_actions(scenario: Scenario, uav_start, user_xy):
    env = UplinkEnv(scenario, num_envs=1)
    out = env.reset(uav_start=uav_start, user_xy=user_xy)
    actor = RuleActor(env)
    obs = {"uav": out.uav_obs, "user": out.user_obs}
    hidden = actor.initial_state(1, {"uav": env.num_uavs})
    actions, _ = actor.act(obs, availability(out), hidden)
    return actions["uav"][0].tolist(), actions["user"][0].tolist()


def test_the_rule_chases_a_visible_user_and_searches_until_it_finds_one():
    sc = Scenario(num_uavs=1, num_users=1, **WIDE)
    top = sc.power_levels - 1  # UAV 1 at full power: index 1 * b + (b - 1)
    assert first_actions(sc, [[300, 100]], [[600, 100]]) == ([0], [sc.power_levels + top])
    # Out of sight the GU keeps its last association (none yet: UAV 1), and the UAV searches
    # the spots it has not sensed until it finds it.
    far = Scenario(num_uavs=1, num_users=1, **{**WIDE, "horizon": 40})
    env = UplinkEnv(far, num_envs=1)
    run_episodes(env, RuleActor(env), seed=0, uav_start=[[300, 100]], user_xy=[[1900, 1900]])
    assert env.cumulative[0, 0] > 0


def test_the_rule_leaves_a_user_to_a_closer_uav_in_sight():
    sc = Scenario(num_uavs=2, num_users=1, **WIDE)
    uav, user = first_actions(sc, [[500, 300], [900, 300]], [[800, 300]])
    # UAV 1 would chase +x but UAV 2 is closer to the GU: UAV 1 searches elsewhere.
    assert uav[0] != 0 and uav[1] == 2
    assert user[0] // sc.power_levels == 2


def test_the_rule_remembers_what_a_uav_saw(paper):
    env = UplinkEnv(paper, num_envs=1)
    rule = LocalRule(paper, "tapc")
    out = env.reset(uav_start=[[1000, 1000]] * 4, user_xy=[[1200, 1000]] + [[100, 100]] * 4)
    memory = rule.initial_memory((1, 4))
    _, memory = rule.uav_actions(out.uav_obs.numpy(), np.full((1, 4), -1), memory)
    assert memory.known[0, :, 0].all() and not memory.known[0, :, 1:].any()
    assert np.allclose(memory.position[0, :, 0], [0.6, 0.5])
    # Every UAV sees the others at the same spot (not strictly closer): nobody defers.
    assert memory.met.all() and not memory.claimed.any()
    assert (memory.slots == 1).all() and (memory.seen_at[0, :, 0] == 1).all()


def test_the_rule_explores_early_and_serves_users_it_could_not_see_at_the_start():
    # A UAV that settled over GU 1 would never see GUs 2 and 3 (800 m away and more); with
    # two unseen GUs and no other UAV, it explores first, then shares its time among all.
    sc = Scenario(num_uavs=1, num_users=3, **{**WIDE, "horizon": 60})
    env = UplinkEnv(sc, num_envs=1)
    users = [[400, 300], [300, 1100], [300, 1550]]
    run_episodes(env, RuleActor(env), seed=0, uav_start=[[300, 300]], user_xy=users)
    assert (env.cumulative > 0).all()


def test_the_rule_lifts_the_worst_served_user():
    # One UAV between two GUs: the nearer always wins the scheduling, so only a UAV that
    # turns to the GU with the lower average gets both served.
    sc = Scenario(num_uavs=1, num_users=2, **WIDE)
    env = UplinkEnv(sc, num_envs=1)
    users = [[1200, 1000], [700, 1000]]
    run_episodes(env, RuleActor(env), seed=0, uav_start=[[1000, 1000]], user_xy=users)
    assert (env.cumulative > 0).all()


def test_the_rule_is_decentralized(tiny):
    env = UplinkEnv(tiny, num_envs=1)
    out = env.reset(seed=3)
    actor = RuleActor(env)
    obs = {"uav": out.uav_obs, "user": out.user_obs}
    avail = availability(out)
    hidden = actor.initial_state(1, {"uav": 2})
    base, _ = actor.act(obs, avail, hidden)
    torch.manual_seed(0)
    for kind, n in (("uav", 2), ("user", 3)):
        for other in range(n):
            changed = {k: v.clone() for k, v in obs.items()}
            changed[kind][0, other] = torch.rand_like(changed[kind][0, other])
            acts, _ = actor.act(changed, avail, hidden)
            for k2, a in acts.items():
                for i in range(a.shape[1]):
                    if (k2, i) != (kind, other):
                        assert a[0, i] == base[k2][0, i]


@pytest.mark.parametrize("scheme", ["tapc", "tpc", "fdma_tac"])
def test_one_agent_on_board_acts_like_its_row_of_the_batch(paper, scheme):
    env = UplinkEnv(paper, num_envs=3, scheme=scheme)
    actor = RuleActor(env)
    # Exploring play (epsilon) visits more of what the rule can meet than its own play.
    batch = run_episodes(env, actor, seed=7, epsilon=lambda t: 0.3)
    obs = {k: v.numpy() for k, v in batch.obs.items()}
    played = batch.actions["uav"].numpy()
    rule = actor.rule
    last, memory = np.full((3, 4), -1), rule.initial_memory((3, 4))
    batched = []
    for t in range(paper.horizon):
        action, memory = rule.uav_actions(obs["uav"][:, t], last, memory)
        batched.append(action)
        last = played[:, t]
    for b in range(3):
        for i in range(paper.num_uavs):
            memory, last = rule.initial_memory(), np.array(-1)
            for t in range(paper.horizon):
                action, memory = rule.uav_actions(obs["uav"][b, t, i], last, memory)
                assert action == batched[t][b, i]
                last = played[b, t, i]
        for j in range(paper.num_users):
            alone = [int(rule.user_actions(obs["user"][b, t, j])) for t in range(paper.horizon)]
            assert alone == rule.user_actions(obs["user"][b, :-1, j]).tolist()


def test_the_rule_turns_away_from_a_spot_another_uav_can_reach(paper):
    rule = LocalRule(paper, "tapc")
    step = rule.step
    own = np.array([[0.3, 0.5]], np.float32)
    other = np.array([[[step, step]]], np.float32)  # one move right and one up
    seen = np.array([[True]])
    # +x lands where the other lands moving -y, +y where it lands moving -x: turn to -x.
    assert rule.avoid_collisions(own, other, seen, np.array([0])).tolist() == [2]
    assert rule.avoid_collisions(own, other, seen, np.array([3])).tolist() == [3]
    assert rule.avoid_collisions(own, other, ~seen, np.array([0])).tolist() == [0]


def test_the_rule_keeps_clear_where_two_uavs_once_collided(paper):
    # On this layout two UAVs serving neighbouring GUs landed 3 m apart before the rule
    # looked at where the UAVs in sight can go.
    ((_, _, metrics),) = local_rule_plans(paper, [5041])
    assert metrics.collisions == 0 and metrics.violations == []


def test_the_local_rule_is_evaluated_from_the_cli():
    args = ["--local-rule", "--scenario", "scenarios/tiny.yaml", "--episodes", 3, "--json"]
    proc = run_module("marl.evaluate", *args)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    summary = (report["algo"], report["episodes"], report["plans_with_violations"])
    assert summary == ("local_rule", 3, 0)
    assert report["fairness_weighted_gbit_mean"] > 0


def test_summary_counts_episodes_that_leave_a_user_unserved(tiny):
    env = UplinkEnv(tiny, num_envs=2)
    results = play_layouts(env, RuleActor(env), tiny, [0, 1])
    assert all(min(m.user_throughput_gbit) > 0 for _, _, m in results)
    assert summarize(results)["episodes_with_an_unserved_user"] == 0
    sc, plan, m = results[1]
    starved = dataclasses.replace(m, user_throughput_gbit=[0.0, *m.user_throughput_gbit[1:]])
    assert summarize([results[0], (sc, plan, starved)])["episodes_with_an_unserved_user"] == 1
