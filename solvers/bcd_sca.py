"""The offline centralized benchmark: block coordinate descent over SCA power and trajectory
blocks with a heuristic association, scored by the env's evaluator.

    python -m solvers.bcd_sca --scenario scenarios/paper.yaml [--seed K] [--out plan.npz]
        [--json] [--association visit|pf|nearest] [--surrogate pf|maxmin|alpha2]
        [--max-rounds N] [--tol X] [--refine-rounds R] [--scheme tapc|tpc|tc|fdma_tac]
        [--time-limit S] [--restarts N] [--workers K] [--objective gamma_f|sum_rate]
        [--action-space relaxed|agents] [--bound]

Each round re-derives the association from the current trajectory, takes one SCA step on the
powers (`solvers.power`) and one on the trajectory (`solvers.trajectory`), and scores the plan
with `env.evaluate_plan`. Then `solvers.refine` improves the best plan on Gamma_f itself
(exact per-slot scheduling against its first-order weights, and a projected gradient on
trajectories and powers; `--refine-rounds 0` skips it). The plan emitted is the best one by
the evaluator's Gamma_f, never by a surrogate. Powers are continuous and steps any length up
to V tau (a relaxation of the agents' b levels and compass moves, as the plan format allows);
`--action-space agents` turns that plan into one the agents could play (`solvers.agent_space`).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Sequence

from cli import ArgumentParser, add_fields, format_metrics, run_cli
from solvers.settings import (
    ACTION_SPACES,
    ASSOCIATIONS,
    OBJECTIVES,
    SCHEMES,
    SURROGATES,
    SolverSettings,
)


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m solvers.bcd_sca", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml", help="scenario YAML")
    parser.add_argument(
        "--seed", type=int, help="plan layout SEED of the scenario (default: its own `seed`)"
    )
    parser.add_argument("--out", help="write the plan (.npz) here (never a plan with violations)")
    parser.add_argument("--json", action="store_true", help="print one JSON object only")
    add_fields(
        parser,
        SolverSettings,
        types={"time_limit": float},
        choices={
            "association": ASSOCIATIONS,
            "surrogate": SURROGATES,
            "scheme": SCHEMES,
            "action_space": ACTION_SPACES,
            "objective": OBJECTIVES,
        },
    )
    parser.add_argument(
        "--bound",
        action="store_true",
        help="also print the certified bound (solvers.bound; FDMA-TAC's on the UAVs' own bands)",
    )
    args = parser.parse_args(argv)
    settings = SolverSettings(
        **{f.name: getattr(args, f.name) for f in dataclasses.fields(SolverSettings)}
    )
    # Imported after parsing: --help and argument errors answer without loading the solver.
    from env import load_scenario
    from solvers.bcd import RoundLog, solve_scenario
    from solvers.bound import certified_bound
    from solvers.schemes import rules_of

    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        scenario = scenario.replace(seed=args.seed)

    label = "total" if settings.objective == "sum_rate" else "Gamma_f"

    def progress(log: RoundLog) -> None:
        surrogate = "" if log.block != "bcd" else f"surrogate {log.surrogate:.4f}  "
        block = f"refine, start {log.start}" if log.block == "refine" else log.block
        print(
            f"round {log.round} ({block}): {surrogate}"
            f"{label} {log.fairness_weighted_gbit:.3f} Gbit  {log.seconds:.2f} s",
            file=sys.stderr,
            flush=True,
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
        bound = certified_bound(
            scenario,
            rules_of(args.scheme).spectrum,
            lambda line: print(line, file=sys.stderr, flush=True),
            certifies=result.metrics,
        )
        report["upper_bound_gbit"] = bound.gbit
        report["total_upper_bound_gbit"] = bound.total_gbit
        report["upper_bound_kind"] = bound.kind
        report["certified_gap"] = 1.0 - result.metrics.fairness_weighted_gbit / bound.gbit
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
    if "relaxed_fairness_weighted_gbit" in s:
        print(
            f"in the agents' action space, from the relaxed plan's "
            f"{s['relaxed_fairness_weighted_gbit']:.3f} Gbit"
        )
    for name, b in s["blocks"].items():
        print(
            f"  {name:10s} {b['solves']} solves, {b['wall_s']:.2f} s, statuses {b['statuses']}, "
            f"recoveries {b['recoveries']}, failures {b['failures']}"
        )
    if args.bound:
        print(
            f"upper bound {report['upper_bound_gbit']:.3f} Gbit ({report['upper_bound_kind']}); "
            f"certified gap {100 * report['certified_gap']:.1f}%"
        )
    if args.out:
        print(f"plan written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
