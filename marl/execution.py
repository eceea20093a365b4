"""Distributed execution of a trained policy (or the local rule) on evaluation layouts, every
episode recorded as a plan and scored by `env.evaluate_plan`; decision latency on one CPU
thread. `python -m marl.evaluate` is its command line.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from env import Metrics, Plan, Scenario, UplinkEnv, evaluate_plan
from env.scenario import from_dict
from marl.checkpoint import deployed_agents, load_checkpoint, reading
from marl.config import TrainConfig
from marl.deploy import NumpyAgent, NumpyEnsemble
from marl.inputs import AgentInputs, columns, effective_inputs, union_inputs
from marl.learner import build_agents
from marl.rollout import Actor, EnsembleTeam, RuleActor, SwappedTeam, Team, run_episodes


@dataclasses.dataclass
class Policy:
    """A trained team ready for distributed execution."""

    team: Team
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
        configs = [TrainConfig.from_dict(member["config"]) for member in members]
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


def rollout_plans(
    policy: Policy, scenario: Scenario, seeds: Sequence[int], rule_for: str | None = None
) -> list[tuple[Scenario, Plan, Metrics]]:
    """Greedy episodes on the layouts of `seeds`; each (seed's scenario, plan, metrics).
    With `rule_for` ("uav" or "user") the local rule plays those agents (`SwappedTeam`)."""
    check_compatible(policy, scenario)
    # The policy observes with the sensing range it was trained with (e.g. full sensing);
    # the physics, and the scoring, are the scenario's.
    sensing = scenario.replace(sense_range=policy.trained_on.sense_range)
    env = policy.make_env(sensing, len(seeds))
    team = policy.team if rule_for is None else SwappedTeam(env, policy.team, rule_for)
    return play_layouts(env, team, scenario, seeds)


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


def _median_us(step, repeats: int) -> float:
    for _ in range(20):
        step()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6


def decision_latency(policy: Policy, scenario: Scenario, repeats: int = 300) -> dict[str, float]:
    """Median microseconds of one agent's decision (batch 1, one CPU thread) and of a whole
    team's slot (every agent's decision, one after another), for the torch networks and for
    the numpy executor a deployed agent would run (`marl.deploy`), on inputs already built."""
    env = policy.make_env(scenario, 1)
    out = env.reset(seed=0)
    inputs = AgentInputs(env, policy.team.inputs)
    obs, _ = inputs.observe(out)
    # An ensemble's agent runs every member's network (`marl.ensemble`).
    team, kinds = policy.team, policy.team.kinds
    deployed = {
        k: NumpyAgent(team.agents[k])
        if len(team.members) == 1
        else NumpyEnsemble([m[k] for m in team.members], [r[k] for r in team.reads])
        for k in kinds
    }
    obs = {k: obs[k][0] for k in kinds}
    obs_np = {k: obs[k].numpy() for k in kinds}
    one = team.initial_state(1, dict.fromkeys(kinds, 1))

    def torch_step(kind: str, i: int):
        return lambda: team.q_step(kind, obs[kind][i : i + 1], one[kind])[0].argmax(-1)

    def numpy_step(kind: str, i: int):
        agent = deployed[kind]
        return lambda: agent.act(obs_np[kind][i], agent.initial_state())

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    result: dict[str, float] = {}
    try:
        with torch.inference_mode():
            for name, make in (("torch", torch_step), ("numpy", numpy_step)):
                per_agent = {k: _median_us(make(k, 0), repeats) for k in kinds}
                steps = [make(k, i) for k in kinds for i in range(obs[k].shape[0])]
                slot = _median_us(lambda steps=steps: [f() for f in steps], max(repeats // 5, 20))
                prefix = "" if name == "torch" else "numpy_"
                result.update({f"{prefix}{k}_agent_us": v for k, v in per_agent.items()})
                result[f"{prefix}agent_us"] = max(per_agent.values())
                result[f"{prefix}team_slot_us"] = slot
    finally:
        torch.set_num_threads(threads)
    return result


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
        # How fast and how evenly the GUs get served: the slot (1-based) at which the k-th GU
        # to get a first bit got it (T + 1 for one never served), and the worst-served GU's
        # throughput over the mean GU's, each averaged over the episodes.
        "first_service_slot_by_rank": np.mean(
            [first_service_slots(m.rates) for _, _, m in results], 0
        ).tolist(),
        "worst_user_share_mean": statistics.mean(worst_user_share(m) for _, _, m in results),
        "per_episode_gbit": values,
    }


def paired_difference(
    mine: list[tuple[Scenario, Plan, Metrics]], theirs: list[tuple[Scenario, Plan, Metrics]]
) -> dict:
    """Two policies' episodes on the same layouts: the other's mean Gamma_f, and per layout
    mine minus theirs (Gbit): its mean, the standard error of that mean, and on how many
    layouts mine is ahead and behind."""
    if [sc.seed for sc, _, _ in mine] != [sc.seed for sc, _, _ in theirs]:
        raise ValueError("a paired difference needs both policies on the same layouts")
    others = [m.fairness_weighted_gbit for _, _, m in theirs]
    diff = [m.fairness_weighted_gbit - o for (_, _, m), o in zip(mine, others, strict=True)]
    return {
        "gbit_mean": statistics.mean(others),
        "difference_gbit_mean": statistics.mean(diff),
        "difference_gbit_se": statistics.stdev(diff) / len(diff) ** 0.5,
        "ahead": sum(d > 0 for d in diff),
        "behind": sum(d < 0 for d in diff),
        "per_episode_gbit": others,
    }


def first_service_slots(rates: np.ndarray) -> np.ndarray:
    """rates [T, M] -> the 1-based slot of each GU's first nonzero rate, sorted ascending
    (T + 1 for a GU never served)."""
    served = rates > 0
    first = np.where(served.any(0), served.argmax(0) + 1, rates.shape[0] + 1)
    return np.sort(first)


def worst_user_share(metrics: Metrics) -> float:
    """The lowest GU throughput of an episode over the mean GU's (1 = all equal, 0 = one GU
    unserved)."""
    throughput = np.asarray(metrics.user_throughput_gbit)
    return float(throughput.min() / throughput.mean()) if throughput.mean() > 0 else 0.0
