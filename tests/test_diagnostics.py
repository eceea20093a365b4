"""`experiments.diagnostics`: the swapped team, paired differences and service shares."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from env import UplinkEnv
from experiments.diagnostics import SwappedTeam, first_service_slots, service
from marl.execution import RuleActor, play_layouts
from marl.inputs import AgentInputs
from marl.rollout import run_episodes
from marl.trainer import Trainer

from .conftest import ENTITY_INPUTS, entity_team, run_module, small_config


@pytest.mark.parametrize("rule_for", ["uav", "user"])
def test_swapped_team_plays_the_rule_for_one_half_and_the_network_for_the_other(tiny, rule_for):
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
        "experiments.diagnostics", "--checkpoint", checkpoint, "--scenario",
        "scenarios/tiny.yaml", "--rule-for", "user",
    )  # fmt: skip
    assert result.returncode == 2
    assert "--rule-for: the policy has no 'user' agents; it has uav" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_against_pairs_two_policies_layout_by_layout(runs):
    # What every "paired with the rule, se" in the docs is: per layout this policy's Gamma_f
    # minus the other's, its mean, standard error, and the layouts each is ahead on.
    tiny = ("--scenario", "scenarios/tiny.yaml", "--episodes", 4, "--json")
    alone = {
        name: json.loads(run_module("marl.evaluate", *source, *tiny).stdout)["per_episode_gbit"]
        for name, source in (
            ("a", ("--checkpoint", runs["a"])),
            ("b", ("--checkpoint", runs["b"])),
            ("rule", ("--local-rule",)),
        )
    }
    for other in ("rule", "b"):
        against = runs[other] if other == "b" else "rule"
        proc = run_module(
            "experiments.diagnostics", "--checkpoint", runs["a"], "--against", against, *tiny
        )
        assert proc.returncode == 0, proc.stderr
        pair = json.loads(proc.stdout)["against"]
        diff = np.subtract(alone["a"], alone[other])
        assert pair["per_episode_gbit"] == alone[other]
        assert pair["difference_gbit_mean"] == pytest.approx(diff.mean())
        assert pair["difference_gbit_se"] == pytest.approx(diff.std(ddof=1) / 2)
        assert (pair["ahead"], pair["behind"]) == ((diff > 0).sum(), (diff < 0).sum())
    text = run_module(
        "experiments.diagnostics", "--checkpoint", runs["a"], "--against", "rule", *tiny[:-1]
    )
    assert "paired with the local rule on the same layouts" in text.stdout
    assert not np.allclose(alone["a"], alone["rule"])  # the pairs differ, so the test can fail
    for extra, message in (
        (("--against", "missing.pt"), "--against: policy missing.pt: checkpoint 'missing.pt' does"),
        (("--against", "rule", "--episodes", 1), "--against needs at least 2 layouts, got 1"),
    ):
        proc = run_module("experiments.diagnostics", "--checkpoint", runs["a"], *tiny[:2], *extra)
        assert proc.returncode == 2 and message in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1


def test_service_says_when_each_user_is_first_served_and_how_the_worst_fares(tiny):
    env = UplinkEnv(tiny, num_envs=1)
    [(sc, plan, m)] = play_layouts(env, RuleActor(env), tiny, [0])
    t = tiny.horizon
    rates = np.zeros((t, 3))
    rates[0, 1], rates[4, 0] = 1.0, 2.0  # GU 2 first served in slot 1, GU 1 in slot 5
    shares = [1.0, 2.0, 0.0]  # GU 3 never served
    made = dataclasses.replace(m, rates=rates, user_throughput_gbit=shares)
    summary = service([(sc, plan, made), (sc, plan, m)])
    first = first_service_slots(m.rates)
    assert summary["first_service_slot_by_rank"] == pytest.approx(
        (np.array([1, 5, t + 1]) + first) / 2
    )
    worst = min(m.user_throughput_gbit) / np.mean(m.user_throughput_gbit)
    assert summary["worst_user_share_mean"] == pytest.approx(worst / 2)
