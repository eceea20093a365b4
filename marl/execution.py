"""Distributed execution of a trained policy (or the local rule) on evaluation layouts, every
episode recorded as a plan and scored by `env.evaluate_plan`. `python -m marl.evaluate` is its
command line; `policies.play` times the decisions of any distributed policy.
"""

from __future__ import annotations

import dataclasses
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from env import Metrics, Plan, Scenario, UplinkEnv, evaluate_plan
from env.scenario import from_dict
from marl.checkpoint import deployed_agents, load_checkpoint, reading, settings_of
from marl.config import InputConfig, TrainConfig
from marl.inputs import AgentInputs, columns, effective_inputs, union_inputs
from marl.learner import build_agents
from marl.policy import EnsembleTeam, Team
from marl.rollout import Actor, explore, run_episodes
from policies.local_rule import LocalRule


@dataclasses.dataclass
class Policy:
    """A trained team ready for distributed execution."""

    team: Team | EnsembleTeam
    config: TrainConfig
    trained_on: Scenario
    counters: dict[str, float] = dataclasses.field(default_factory=dict)
    """the training budget it took: episodes, updates, wall_s (seconds)"""
    distillation: dict = dataclasses.field(default_factory=dict)
    """for a policy of `marl.distill`: its teacher, settings and rounds (else empty)"""

    def make_env(self, scenario: Scenario, num_envs: int) -> UplinkEnv:
        return UplinkEnv(scenario, num_envs, self.config.run.scheme)


def load_policy(path: str | Path) -> Policy:
    """A checkpoint of `marl.train`, or an ensemble of several (`marl.ensemble`)."""
    return policy_from(load_checkpoint(path), path)


def policy_from(data: dict, path: str | Path) -> Policy:
    """The policy of a checkpoint's payload already loaded from `path` (`load_checkpoint`)."""
    members = data.get("members", [data])
    with reading(f"{path}: not a usable policy checkpoint"):
        configs = [settings_of(member["config"]) for member in members]
        trained_on = from_dict(members[0]["scenario"])
        env = UplinkEnv(trained_on, 1, configs[0].run.scheme)
        # An ensemble's agents build every input any member takes; each member reads its own.
        config = dataclasses.replace(configs[0], inputs=union_inputs([c.inputs for c in configs]))
        team_inputs = effective_inputs(config)
        layouts = AgentInputs(env, team_inputs).layouts
        nets, reads = [], []
        for member, member_config in zip(members, configs, strict=True):
            inputs = AgentInputs(env, effective_inputs(member_config))
            agents = build_agents(inputs, env.layout, member_config.learner)
            agents.load_state_dict(deployed_agents(member))
            nets.append(agents.eval())
            reads.append({k: columns(layouts[k], inputs.layouts[k]) for k in agents})
    team = Team(nets[0], team_inputs) if len(nets) == 1 else EnsembleTeam(nets, team_inputs, reads)
    counters, distillation = dict(data.get("counters", {})), dict(data.get("distillation", {}))
    return Policy(team, config, trained_on, counters, distillation)


def check_compatible(policy: Policy, scenario: Scenario) -> None:
    t = policy.trained_on
    for key in ("num_uavs", "num_users", "power_levels", "hover_action"):
        if getattr(t, key) != getattr(scenario, key):
            raise ValueError(
                f"scenario {key} = {getattr(scenario, key)} but the policy was trained with "
                f"{key} = {getattr(t, key)}"
            )


def policy_env(policy: Policy, scenario: Scenario, num_envs: int) -> UplinkEnv:
    """The env `policy` plays `scenario` in: it observes with the sensing range it was trained
    with (e.g. full sensing); the physics, and the scoring, are the scenario's."""
    check_compatible(policy, scenario)
    return policy.make_env(scenario.replace(sense_range=policy.trained_on.sense_range), num_envs)


def rollout_plans(
    policy: Policy, scenario: Scenario, seeds: Sequence[int]
) -> list[tuple[Scenario, Plan, Metrics]]:
    """Greedy episodes on the layouts of `seeds`; each (seed's scenario, plan, metrics)."""
    return play_layouts(policy_env(policy, scenario, len(seeds)), policy.team, scenario, seeds)


class RuleActor:
    """The local rule (`policies.local_rule`) played as a policy on each agent's own
    observation, a UAV's last move and its memory of its own past observations."""

    inputs = InputConfig()  # the bare observations

    def __init__(self, env: UplinkEnv) -> None:
        self.rule = LocalRule(env.scenario, env.scheme)
        self.kinds = ("uav", "user") if env.num_user_agents else ("uav",)

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, Any]:
        """Each UAV's last move (-1 = none yet) and its empty memory."""
        shape = (batch, counts["uav"])
        return {"uav": np.full(shape, -1), "memory": self.rule.initial_memory(shape)}

    def act(
        self,
        obs: dict[str, torch.Tensor],
        avail: dict[str, torch.Tensor],
        hidden: dict[str, Any],
        epsilon: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        device = obs["uav"].device
        uav, memory = self.rule.uav_actions(
            obs["uav"].cpu().numpy(), hidden["uav"], hidden["memory"]
        )
        actions = {
            "uav": explore(torch.from_numpy(uav).to(device), avail["uav"], epsilon, generator)
        }
        if "user" in self.kinds:
            user = torch.from_numpy(self.rule.user_actions(obs["user"].cpu().numpy()))
            actions["user"] = explore(user.to(device), avail["user"], epsilon, generator)
        return actions, {"uav": actions["uav"].cpu().numpy(), "memory": memory}


def local_rule_plans(
    scenario: Scenario,
    seeds: Sequence[int],
    sense_range: float | None = None,
    scheme: str = "tapc",
) -> list[tuple[Scenario, Plan, Metrics]]:
    """The local rule under `scheme` on the layouts of `seeds`, observing with `sense_range`
    (default: the scenario's); physics and scoring stay the scenario's."""
    sensing = scenario if sense_range is None else scenario.replace(sense_range=sense_range)
    env = UplinkEnv(sensing, num_envs=len(seeds), scheme=scheme)
    return play_layouts(env, RuleActor(env), scenario, seeds)


def play_layouts(
    env: UplinkEnv, team: Actor, scenario: Scenario, seeds: Sequence[int]
) -> list[tuple[Scenario, Plan, Metrics]]:
    """`team` plays one episode of `env` (built with len(seeds) envs) on each seed's layout;
    each plan is scored against the seed's scenario."""
    scenarios = [scenario.replace(seed=s) for s in seeds]
    run_episodes(env, team, seed=list(seeds))
    out = []
    for b, sc in enumerate(scenarios):
        plan = env.plan(b)
        out.append((sc, plan, evaluate_plan(sc, plan)))
    return out


def summarize(results: list[tuple[Scenario, Plan, Metrics]]) -> dict:
    values = [m.fairness_weighted_gbit for _, _, m in results]
    return {
        "episodes": len(values),
        "fairness_weighted_gbit_mean": statistics.mean(values),
        "fairness_weighted_gbit_std": statistics.pstdev(values),
        "total_gbit_mean": statistics.mean(m.total_gbit for _, _, m in results),
        "final_jain_mean": statistics.mean(m.final_jain for _, _, m in results),
        "collisions": sum(m.collisions for _, _, m in results),
        # A GU with no bit all episode: the usual way a local policy loses (Jain <= (M-1)/M).
        "episodes_with_an_unserved_user": sum(
            min(m.user_throughput_gbit) == 0 for _, _, m in results
        ),
        "plans_with_violations": sum(bool(m.violations) for _, _, m in results),
        "per_episode_gbit": values,
    }
