"""The offline centralized benchmark: block coordinate descent over SCA power and trajectory
blocks with a heuristic association, scored by the env's evaluator.

    python -m solvers.bcd_sca --scenario scenarios/paper.yaml [--out plan.npz] [--json]
        [--association visit|pf|nearest] [--surrogate pf|maxmin] [--max-rounds N] [--tol X]
        [--bound]

Each round re-derives the association from the current trajectory, takes one SCA step on the
powers (`solvers.power`) and one on the trajectory (`solvers.trajectory`), and scores the plan
with `env.evaluate_plan`. The plan emitted is the best one by the evaluator's Gamma_f, never
by the surrogate.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from cli import ArgumentParser, format_metrics, run_cli
from env import Metrics, Plan, Scenario, evaluate_plan, load_scenario
from policies.reference import cluster_users
from solvers.association import ASSOCIATIONS, candidate_trajectories, matching
from solvers.bound import upper_bound_gbit
from solvers.convex import BlockStats
from solvers.links import LinkPlan, link_rates, project_feasible
from solvers.power import power_step, true_objective
from solvers.trajectory import trajectory_step

SURROGATES = ("pf", "maxmin", "alpha2")


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """BCD/SCA options; the defaults are the best measured on the paper scenario."""

    # nearest was best on seeds 0-9 of the paper scenario (benchmarks/solver_runtime.py).
    association: str = "nearest"  # nearest | pf | visit
    surrogate: str = "pf"  # pf (proportional fairness) | maxmin | alpha2 (alpha-fair, alpha=2)
    max_rounds: int = 4
    tol: float = 1e-3  # stop when the surrogate improves by less than this, relatively

    def __post_init__(self) -> None:
        if self.association not in ASSOCIATIONS:
            raise ValueError(
                f"--association: unknown value {self.association!r}; "
                f"allowed: {', '.join(ASSOCIATIONS)}"
            )
        if self.surrogate not in SURROGATES:
            raise ValueError(
                f"--surrogate: unknown value {self.surrogate!r}; allowed: {', '.join(SURROGATES)}"
            )
        if self.max_rounds < 0:
            raise ValueError(f"--max-rounds: must be >= 0, got {self.max_rounds}")
        if not self.tol >= 0:
            raise ValueError(f"--tol: must be >= 0, got {self.tol}")


@dataclasses.dataclass
class RoundLog:
    round: int
    surrogate: float  # the surrogate's objective on the true rates of the round's iterate
    fairness_weighted_gbit: float  # the evaluator's Gamma_f
    seconds: float


@dataclasses.dataclass
class SolverResult:
    plan: Plan
    metrics: Metrics
    initial_name: str
    initial_metrics: Metrics
    rounds: list[RoundLog]
    blocks: dict[str, BlockStats]
    wall_s: float

    def stats(self) -> dict:
        compile_s = sum(b.compile_s for b in self.blocks.values())
        solve_s = sum(b.solve_s for b in self.blocks.values())
        return {
            "rounds": len(self.rounds),
            "wall_s": self.wall_s,
            "compile_s": compile_s,
            "clarabel_s": solve_s,
            "initial": self.initial_name,
            "initial_fairness_weighted_gbit": self.initial_metrics.fairness_weighted_gbit,
            "blocks": {name: b.to_dict() for name, b in self.blocks.items()},
            "recoveries": sum(b.recoveries for b in self.blocks.values()),
            "failures": sum(b.failures for b in self.blocks.values()),
            "history": [dataclasses.asdict(r) for r in self.rounds],
        }


def surrogate_value(scenario: Scenario, links: LinkPlan, users: np.ndarray, kind: str) -> float:
    """The surrogate objective on true rates; Phi_m = GU m's nats/Hz summed over slots."""
    nats = link_rates(scenario, links, users) / scenario.bandwidth * np.log(2.0)
    per_user = nats.sum(0)
    has_link = ((links.served >= 0) & (links.power > 0)).any()
    return true_objective(per_user[per_user > 0], kind) if has_link else -np.inf


def _rematch(kind: str, scenario: Scenario, links: LinkPlan, users, owner) -> LinkPlan:
    """Re-derive the matching on the current trajectory; links that change start at Pmax."""
    served = matching(kind, scenario, links.uav_xy, users, owner)
    power = np.where(served == links.served, links.power, 1.0)
    return LinkPlan(links.uav_xy, served, np.where(served >= 0, power, 0.0))


def solve_scenario(
    scenario: Scenario,
    settings: SolverSettings = SolverSettings(),
    progress: Callable[[RoundLog], None] | None = None,
) -> SolverResult:
    """Plan the whole episode of `scenario` (its layout known in advance) by BCD over SCA."""
    wall = time.perf_counter()
    uav_start, users = scenario.layout()
    owner = cluster_users(scenario, uav_start, users)
    blocks = {"power": BlockStats(), "trajectory": BlockStats()}

    def score(links: LinkPlan) -> tuple[Plan, Metrics]:
        plan = links.to_plan(scenario, uav_start, users)
        return plan, evaluate_plan(scenario, plan)

    # The start decides much of the result: try each candidate trajectory with the heuristic.
    best: tuple[float, str, LinkPlan, Plan, Metrics] | None = None
    for name, xy in candidate_trajectories(scenario, uav_start, users, owner).items():
        served = matching(settings.association, scenario, xy, users, owner)
        links = LinkPlan(xy, served, np.where(served >= 0, 1.0, 0.0))
        plan, metrics = score(links)
        if metrics.violations:
            continue
        if best is None or metrics.fairness_weighted_gbit > best[0]:
            best = (metrics.fairness_weighted_gbit, name, links, plan, metrics)
    if best is None:
        raise RuntimeError("no feasible initial trajectory (UAV starts closer than l_min?)")
    _, initial_name, links, best_plan, best_metrics = best
    initial_metrics = best_metrics
    rounds: list[RoundLog] = []
    previous = surrogate_value(scenario, links, users, settings.surrogate)
    for k in range(1, settings.max_rounds + 1):
        start = time.perf_counter()
        if k > 1:
            links = _rematch(settings.association, scenario, links, users, owner)
        links = power_step(scenario, links, users, settings.surrogate, blocks["power"])
        links = trajectory_step(
            scenario, links, users, uav_start, settings.surrogate, blocks["trajectory"]
        )
        links.uav_xy = project_feasible(scenario, links.uav_xy, uav_start)
        plan, metrics = score(links)
        value = surrogate_value(scenario, links, users, settings.surrogate)
        log = RoundLog(k, value, metrics.fairness_weighted_gbit, time.perf_counter() - start)
        rounds.append(log)
        if progress:
            progress(log)
        if (
            not metrics.violations
            and metrics.fairness_weighted_gbit > best_metrics.fairness_weighted_gbit
        ):
            best_plan, best_metrics = plan, metrics
        scale = max(abs(previous), 1e-12) if np.isfinite(previous) else 1.0
        if np.isfinite(previous) and (value - previous) / scale < settings.tol:
            break
        previous = value
    return SolverResult(
        best_plan,
        best_metrics,
        initial_name,
        initial_metrics,
        rounds,
        blocks,
        time.perf_counter() - wall,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m solvers.bcd_sca", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--out", help="write the plan (.npz) here")
    parser.add_argument("--json", action="store_true", help="print one JSON object only")
    parser.add_argument("--association", default=SolverSettings.association, choices=ASSOCIATIONS)
    parser.add_argument("--surrogate", default=SolverSettings.surrogate, choices=SURROGATES)
    parser.add_argument("--max-rounds", type=int, default=SolverSettings.max_rounds)
    parser.add_argument("--tol", type=float, default=SolverSettings.tol)
    parser.add_argument("--bound", action="store_true", help="also print the certified bound")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    settings = SolverSettings(args.association, args.surrogate, args.max_rounds, args.tol)

    def progress(log: RoundLog) -> None:
        print(
            f"round {log.round}: surrogate {log.surrogate:.4f}  "
            f"Gamma_f {log.fairness_weighted_gbit:.3f} Gbit  {log.seconds:.2f} s",
            file=sys.stderr,
        )

    result = solve_scenario(scenario, settings, progress)
    if result.metrics.violations:
        print(
            "error: the best plan breaks constraints; not written: "
            + "; ".join(result.metrics.violations),
            file=sys.stderr,
        )
        return 1
    if args.out:
        result.plan.save(args.out)
    report = {"metrics": result.metrics.to_dict(), "solver": result.stats()}
    report["settings"] = dataclasses.asdict(settings)
    if args.bound:
        bound = upper_bound_gbit(scenario)
        report["upper_bound_gbit"] = bound
        report["certified_gap"] = 1.0 - result.metrics.fairness_weighted_gbit / bound
    if args.json:
        print(json.dumps(report))
        return 0
    print(format_metrics(result.metrics))
    s = report["solver"]
    print(
        f"solver: {s['rounds']} rounds, {s['wall_s']:.2f} s wall "
        f"(cvxpy compile {s['compile_s']:.2f} s, Clarabel {s['clarabel_s']:.2f} s), "
        f"start '{s['initial']}' at {s['initial_fairness_weighted_gbit']:.3f} Gbit"
    )
    for name, b in s["blocks"].items():
        print(
            f"  {name:10s} {b['solves']} solves, {b['wall_s']:.2f} s, statuses {b['statuses']}, "
            f"recoveries {b['recoveries']}, failures {b['failures']}"
        )
    if args.bound:
        print(
            f"upper bound {report['upper_bound_gbit']:.3f} Gbit; "
            f"certified gap {100 * report['certified_gap']:.1f}%"
        )
    if args.out:
        print(f"plan written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
