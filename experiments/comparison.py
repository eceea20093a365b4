"""The comparison behind `python -m experiments.compare` (the main job): every method on every
seed's layout, all scored by the same evaluator; its table, CSV, JSON and figures.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import resource
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from env import Metrics, Plan, Scenario, evaluate_plan
from env.scenario import to_dict
from experiments import figures
from marl.execution import check_compatible, load_policy
from marl.onboard import CheckpointPolicy, play
from marl.policy import members_of
from policies.local_rule import LocalRulePolicy
from policies.play import decision_latency
from policies.reference import hover_at_centres_plan, hover_at_start_plan
from solvers.agent_space import agent_space_plan
from solvers.bcd import solve_scenario
from solvers.bound import upper_bound_gbit
from solvers.schemes import rules_of
from solvers.settings import SolverSettings

SOLVER = "bcd_sca"
# The solver's plan made playable by the agents (solvers.agent_space): the same-action-space
# reference, so that a gap to it is the price of deciding apart.
SOLVER_AGENTS = "bcd_sca_agents"
RULE = "local_rule"
RULE_FULL = "local_rule_full_sensing"
COLUMNS = (
    "fairness_weighted_gbit",
    "total_gbit",
    "final_jain",
    "gap_to_solver",
    "gap_to_agents",
    "gap_to_bound",
)


@dataclasses.dataclass
class Comparison:
    scenario: Scenario
    seeds: list[int]
    rows: list[dict]  # one per (method, seed)
    plans: dict[str, dict[int, Plan]]  # method -> seed -> plan
    metrics: dict[str, dict[int, Metrics]]
    solver_wall_s: dict[int, float]
    latency: dict[str, dict[str, float]]  # distributed method -> latency figures (us)
    training: dict[str, dict] = dataclasses.field(default_factory=dict)  # checkpoint -> budget
    summary: dict[str, dict] = dataclasses.field(default_factory=dict)
    solver_cpu_s: dict[int, float] = dataclasses.field(default_factory=dict)
    """per seed, the CPU seconds of the solve: this process and its worker processes"""
    solver_processes: int = 1
    """processes the solver keeps busy at once (`SolverSettings.processes`)"""
    agents_wall_s: dict[int, float] = dataclasses.field(default_factory=dict)
    """per seed, the seconds that made the agents' plan from the solver's (one process)"""


def _stats(values: list[float]) -> dict[str, float]:
    return {
        "mean": statistics.mean(values),
        "std": statistics.pstdev(values) if len(values) > 1 else 0.0,
        "min": min(values),
        "max": max(values),
    }


def shipped_checkpoints(main: str | Path, scenario: Scenario) -> dict[str, Path]:
    """The main checkpoint plus every other compatible one beside it, named by file stem."""
    main = Path(main)
    found = {main.stem: main}
    for path in sorted(main.parent.glob("*.pt")):
        if path == main:
            continue
        try:
            check_compatible(load_policy(path), scenario)
        except ValueError:
            continue
        found[path.stem] = path
    return found


def processes(n: int) -> str:
    return f"{n} process" + ("es" if n > 1 else "")


def _cpu_seconds() -> float:
    """CPU seconds of this process and of its children that have ended (a solve's workers)."""
    own, children = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run_comparison(
    scenario: Scenario,
    seeds: Sequence[int],
    checkpoints: dict[str, str | Path],
    solver_settings: SolverSettings | None = None,
    progress: Callable[[str], None] = lambda line: None,
    policies: dict[str, object] | None = None,
    plans: dict[str, dict[int, Plan]] | None = None,
) -> Comparison:
    """Every method on every seed's layout, all scored by the same evaluator: the solver, the
    reference plans, the local rule, the `checkpoints`, a user's distributed `policies`
    (`policies.interface`) and a user's own `plans` (name -> seed -> plan)."""
    seeds = list(seeds)
    # The relaxed solve is the reference; the agents' plan is made from it here, timed apart.
    settings = dataclasses.replace(solver_settings or SolverSettings(), action_space="relaxed")
    rules = rules_of(settings.scheme)
    played: dict[str, dict[int, Plan]] = {}
    metrics: dict[str, dict[int, Metrics]] = {}
    solver_wall: dict[int, float] = {}
    solver_cpu: dict[int, float] = {}
    agents_wall: dict[int, float] = {}
    bounds: dict[int, float] = {}

    def record(method: str, seed: int, plan: Plan, m: Metrics) -> None:
        played.setdefault(method, {})[seed] = plan
        metrics.setdefault(method, {})[seed] = m

    for seed in seeds:
        sc = scenario.replace(seed=seed)
        cpu = _cpu_seconds()
        result = solve_scenario(sc, settings)
        solver_cpu[seed] = _cpu_seconds() - cpu
        solver_wall[seed] = result.wall_s
        # No progress lines from the bound here: they come by the clock, and the notebooks
        # that print this progress are checked for the same output on every run.
        bounds[seed] = upper_bound_gbit(sc, certifies=result.metrics)
        record(SOLVER, seed, result.plan, result.metrics)
        start = time.perf_counter()
        links = agent_space_plan(sc, result.links, rules)
        agents = rules.plan(sc, links, *sc.layout())
        agents_wall[seed] = time.perf_counter() - start
        record(SOLVER_AGENTS, seed, agents, evaluate_plan(sc, agents))
        for name, make in (
            ("hover_centres", hover_at_centres_plan),
            ("hover_start", hover_at_start_plan),
        ):
            plan = make(sc)
            record(name, seed, plan, evaluate_plan(sc, plan))
        for name, per_seed in (plans or {}).items():
            record(name, seed, per_seed[seed], evaluate_plan(sc, per_seed[seed]))
        progress(
            f"seed {seed}: BCD/SCA {result.metrics.fairness_weighted_gbit:.1f} Gbit in "
            f"{result.wall_s:.2f} s on {processes(settings.processes)}, {solver_cpu[seed]:.1f} "
            f"CPU s (bound {bounds[seed]:.1f}); in the agents' action space "
            f"{metrics[SOLVER_AGENTS][seed].fairness_weighted_gbit:.1f} Gbit "
            f"({agents_wall[seed]:.1f} s more)"
        )
    # The local rule under the scenario's sensing and seeing every entity (observation only:
    # physics and scoring stay the scenario's): its price of partial observation.
    # 1.5 x the side sees the whole square (the diagonal is 1.41 x) and, for the paper, is
    # scenarios/paper_full_sensing.yaml's 3000 m.
    full_sight = max(scenario.sense_range, 1.5 * scenario.area)
    distributed = {
        RULE: LocalRulePolicy(scenario),
        RULE_FULL: LocalRulePolicy(scenario, "tapc", full_sight),
    }
    training: dict[str, dict] = {}
    for name, path in checkpoints.items():
        policy = load_policy(path)
        distributed[name] = CheckpointPolicy(policy, str(path))
        training[name] = {
            "algo": policy.config.run.algo,
            "scheme": policy.config.run.scheme,
            "members": len(members_of(policy.team)[0]),  # > 1: a seed ensemble, its budget summed
            # > 0: one network distilled from a seed ensemble (marl.distill), budget summed
            "teacher_members": policy.distillation.get("teacher_members", 0),
            "episodes": int(policy.counters.get("episodes", 0)),
            "minutes": policy.counters.get("wall_s", 0.0) / 60,
        }
    distributed.update(policies or {})
    latency: dict[str, dict[str, float]] = {}
    for name, policy in distributed.items():
        start = time.perf_counter()
        for sc, plan, m in play(policy, scenario, seeds, name):
            record(name, sc.seed, plan, m)
        # One way for every distributed method: each agent's act, batch 1, one CPU thread.
        latency[name] = decision_latency(policy, scenario, name=name)
        mean = statistics.mean(metrics[name][s].fairness_weighted_gbit for s in seeds)
        elapsed = time.perf_counter() - start
        progress(f"{name}: {mean:.1f} Gbit mean over {len(seeds)} seeds ({elapsed:.1f} s)")

    rows = []
    for method, per_seed in metrics.items():
        for seed in seeds:
            m = per_seed[seed]
            reference = metrics[SOLVER][seed].fairness_weighted_gbit
            same_space = metrics[SOLVER_AGENTS][seed].fairness_weighted_gbit
            rows.append(
                {
                    "method": method,
                    "seed": seed,
                    "fairness_weighted_gbit": m.fairness_weighted_gbit,
                    "total_gbit": m.total_gbit,
                    "final_jain": m.final_jain,
                    "gap_to_solver": 1.0 - m.fairness_weighted_gbit / reference,
                    "gap_to_agents": 1.0 - m.fairness_weighted_gbit / same_space,
                    "gap_to_bound": 1.0 - m.fairness_weighted_gbit / bounds[seed],
                    "violations": len(m.violations),
                    "collisions": m.collisions,
                }
            )
    comparison = Comparison(
        scenario,
        seeds,
        rows,
        played,
        metrics,
        solver_wall,
        latency,
        training,
        solver_cpu_s=solver_cpu,
        solver_processes=settings.processes,
        agents_wall_s=agents_wall,
    )
    comparison.summary = summarize(comparison)
    return comparison


def summarize(c: Comparison) -> dict[str, dict]:
    out: dict[str, dict] = {}
    solver_cpu = statistics.mean(c.solver_cpu_s.values()) if c.solver_cpu_s else math.nan
    for method in c.metrics:
        rows = [r for r in c.rows if r["method"] == method]
        entry = {col: _stats([r[col] for r in rows]) for col in COLUMNS}
        entry["plans_with_violations"] = sum(r["violations"] > 0 for r in rows)
        if method == SOLVER:
            entry["solver_wall_s"] = _stats(list(c.solver_wall_s.values()))
            entry["solver_cpu_s"] = _stats(list(c.solver_cpu_s.values()))
            entry["solver_processes"] = c.solver_processes
        if method == SOLVER_AGENTS:
            entry["agents_wall_s"] = _stats(list(c.agents_wall_s.values()))
        if method in c.latency:
            lat = c.latency[method]
            entry["agent_latency_us"] = lat["agent_us"]
            entry["slot_latency_us"] = lat["team_slot_us"]
            if method in c.training:
                entry["training"] = c.training[method]
            # How many one-thread team slots of decisions the CPU time of one solve buys: like
            # against like, whatever the number of processes the solver used.
            entry["solver_cpu_over_slot_decision"] = solver_cpu / (lat["team_slot_us"] * 1e-6)
        out[method] = entry
    return out


def format_table(c: Comparison) -> str:
    width = max(32, *(len(m) for m in c.summary))
    head = (
        f"{'method':{width}s} {'Gamma_f Gbit':>16s} {'total Gbit':>11s} {'Jain':>6s} "
        f"{'gap solver':>11s} {'gap agents':>11s} {'gap bound':>10s} {'time per decision':>24s}"
    )
    lines = [head, "-" * len(head)]
    for method, e in c.summary.items():
        g = e["fairness_weighted_gbit"]
        if method == SOLVER:
            timing = f"{e['solver_wall_s']['mean']:.2f} s x {e['solver_processes']} proc / episode"
        elif method == SOLVER_AGENTS:
            timing = f"+{e['agents_wall_s']['mean']:.2f} s x 1 proc / episode"
        elif "slot_latency_us" in e:
            timing = f"{e['slot_latency_us']:.0f} us / slot"
        else:
            timing = "-"
        lines.append(
            f"{method:{width}s} {g['mean']:8.1f} +- {g['std']:5.1f} "
            f"{e['total_gbit']['mean']:11.1f} "
            f"{e['final_jain']['mean']:6.3f} {100 * e['gap_to_solver']['mean']:10.1f}% "
            f"{100 * e['gap_to_agents']['mean']:10.1f}% "
            f"{100 * e['gap_to_bound']['mean']:9.1f}% {timing:>24s}"
        )
    solver = c.summary[SOLVER]
    lines.append(
        f"one BCD/SCA solve: {solver['solver_wall_s']['mean']:.2f} s of wall on "
        f"{processes(c.solver_processes)}, {solver['solver_cpu_s']['mean']:.1f} CPU s; a "
        "distributed team decides a slot agent by agent on one CPU thread, batch 1 "
        "(policies.play)"
    )
    for m in c.latency:
        e = c.summary[m]
        line = (
            f"{m}: one agent decides in {e['agent_latency_us']:.0f} us, a team slot in "
            f"{e['slot_latency_us']:.0f} us; one solve's CPU time = "
            f"{e['solver_cpu_over_slot_decision']:,.0f} team slots"
        )
        tr = e.get("training")
        if tr:
            kind, spent = f"{tr['algo']} {tr['scheme']}", f"{tr['minutes']:.0f} min"
            if tr["members"] > 1:
                kind += f", a seed ensemble of {tr['members']} trainings"
            elif tr["teacher_members"] > 1:
                teachers = tr["teacher_members"]
                kind += f", one network distilled from an ensemble of {teachers} trainings"
            if tr["members"] > 1 or tr["teacher_members"] > 1:
                spent += " in all"
            line += f" ({kind}, trained {tr['episodes']:,} episodes in {spent})"
        lines.append(line)
    return "\n".join(lines)


def write_outputs(c: Comparison, out: str | Path) -> dict[str, Path]:
    """CSV (per seed and summary), JSON and the four figures into `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    with open(out / "per_seed.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, list(c.rows[0]))
        writer.writeheader()
        writer.writerows(c.rows)
    files["per_seed_csv"] = out / "per_seed.csv"
    with open(out / "summary.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            [
                "method",
                *[f"{col}_{s}" for col in COLUMNS for s in ("mean", "std")],
                "solver_wall_s_mean",
                "solver_cpu_s_mean",
                "solver_processes",
                "agent_latency_us",
                "slot_latency_us",
            ]
        )
        for method, e in c.summary.items():
            writer.writerow(
                [
                    method,
                    *[e[col][s] for col in COLUMNS for s in ("mean", "std")],
                    e.get("solver_wall_s", {}).get("mean", ""),
                    e.get("solver_cpu_s", {}).get("mean", ""),
                    e.get("solver_processes", ""),
                    e.get("agent_latency_us", ""),
                    e.get("slot_latency_us", ""),
                ]
            )
    files["summary_csv"] = out / "summary.csv"
    (out / "comparison.json").write_text(json.dumps(to_json(c), indent=2))
    files["json"] = out / "comparison.json"
    # The figures show the solver, the main policy (the first checkpoint, else the first
    # policy of one's own) and the local rule on the first seed: the centralized plan, the
    # learned one and the hand-written one.
    seed = c.seeds[0]
    own = [m for m in c.latency if m not in (RULE, RULE_FULL)]
    shown_methods = [SOLVER, *own[:1], RULE]
    shown = {
        f"{figures.label(m)}: {c.metrics[m][seed].fairness_weighted_gbit:.0f} Gbit": c.plans[m][
            seed
        ]
        for m in shown_methods
    }
    files["trajectories"] = figures.plot_trajectories(
        shown, c.scenario.area, out / "trajectories.png", f"layout seed {seed}"
    )
    files["association_power"] = figures.plot_association_power(
        shown, c.scenario.p_max, out / "association_power.png"
    )
    seeds = f"seeds {c.seeds[0]}-{c.seeds[-1]}" if len(c.seeds) > 1 else f"seed {seed}"
    files["gaps"] = figures.plot_gaps(c.summary, out / "gaps.png", seeds)
    solver_s = statistics.mean(c.solver_wall_s.values())
    files["timing"] = figures.plot_timing(solver_s, c.latency, out / "timing.png")
    return files


def to_json(c: Comparison) -> dict:
    return {
        "scenario": to_dict(c.scenario),
        "seeds": c.seeds,
        "summary": c.summary,
        "rows": c.rows,
        "solver_wall_s": c.solver_wall_s,
        "solver_cpu_s": c.solver_cpu_s,
        "solver_processes": c.solver_processes,
        "agents_wall_s": c.agents_wall_s,
        "latency_us": c.latency,
    }
