"""Solver runtime and quality: prints one JSON object.

- wall time, rounds, the cvxpy-compile / Clarabel split, Gamma_f of the default, of the
  previous default (`PREVIOUS`: no restarts) and of BCD/SCA alone, and the certified bound
  on tiny, paper, u5m10 (5 UAVs, 10 GUs, 300 slots), u6m20 (6, 20, 150),
  u8m16 (8, 16, 150) and u10m30 (10, 30, 150);
- on seeds 0-9 of the paper scenario: Gamma_f and wall time of the solver (its defaults), of
  the same with every start refined to the end (`UNPRUNED`, the default before starts were
  pruned), of BCD/SCA alone (`refine_rounds=0`), of its initial heuristic plan and of the
  hover-at-cluster-centres plan, all scored by env.evaluate_plan, with the ratios and times;
  with `--time-limits`, the default's mean Gamma_f when stopped after each limit (its anytime
  curve).

    python benchmarks/solver_runtime.py [--seeds 10] [--paper-only] [--time-limits 2,4,8]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics

from env import evaluate_plan, load_scenario
from policies.reference import hover_at_centres_plan
from solvers.bcd import solve_scenario
from solvers.bound import certified_bound, interference_free_slot_bounds, upper_bound_gbit
from solvers.settings import SolverSettings

# The default without its roaming restarts: BCD/SCA, then the refinement of its best plan
# alone, in one process; the difference to the default is what the restarts add.
PREVIOUS = SolverSettings(restarts=0, workers=1)
# The default with every start refined to the end, as before the starts were pruned.
UNPRUNED = SolverSettings(prune_rounds=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--paper-only", action="store_true", help="only the paper's seeds")
    parser.add_argument(
        "--time-limits", default="", help="seconds, comma-separated: the anytime curve"
    )
    args = parser.parse_args()
    limits = [float(x) for x in args.time_limits.split(",") if x]
    settings = SolverSettings()
    out: dict = {"settings": settings.__dict__, "scenarios": {}, "paper_seeds": []}
    for name in () if args.paper_only else ("tiny", "paper", "u5m10", "u6m20", "u8m16", "u10m30"):
        scenario = load_scenario(f"scenarios/{name}.yaml")
        result = solve_scenario(scenario, settings)
        bcd_only = solve_scenario(scenario, dataclasses.replace(settings, refine_rounds=0))
        previous = solve_scenario(scenario, PREVIOUS)
        bound = certified_bound(scenario)
        stats = result.stats()
        out["scenarios"][name] = {
            "wall_s": round(stats["wall_s"], 3),
            "rounds": stats["rounds"],
            "compile_s": round(stats["compile_s"], 3),
            "clarabel_s": round(stats["clarabel_s"], 3),
            "fairness_weighted_gbit": round(result.metrics.fairness_weighted_gbit, 3),
            "bcd_only_gbit": round(bcd_only.metrics.fairness_weighted_gbit, 3),
            "bcd_only_wall_s": round(bcd_only.wall_s, 3),
            "previous_gbit": round(previous.metrics.fairness_weighted_gbit, 3),
            "previous_wall_s": round(previous.wall_s, 3),
            "upper_bound_gbit": round(bound.gbit, 3),
            "upper_bound_kind": bound.kind,
            "violations": len(result.metrics.violations) + len(bcd_only.metrics.violations),
        }
    paper = load_scenario("scenarios/paper.yaml")
    for seed in range(args.seeds):
        scenario = paper.replace(seed=seed)
        result = solve_scenario(scenario, settings)
        unpruned = solve_scenario(scenario, UNPRUNED)
        bcd_only = solve_scenario(scenario, dataclasses.replace(settings, refine_rounds=0))
        previous = solve_scenario(scenario, PREVIOUS)
        anytime = {
            f"{limit:g}": solve_scenario(scenario, dataclasses.replace(settings, time_limit=limit))
            for limit in limits
        }
        hover = evaluate_plan(scenario, hover_at_centres_plan(scenario)).fairness_weighted_gbit
        out["paper_seeds"].append(
            {
                "seed": seed,
                "solver_gbit": round(result.metrics.fairness_weighted_gbit, 3),
                "unpruned_gbit": round(unpruned.metrics.fairness_weighted_gbit, 3),
                "unpruned_wall_s": round(unpruned.wall_s, 3),
                "anytime": {
                    k: [round(r.wall_s, 2), round(r.metrics.fairness_weighted_gbit, 3)]
                    for k, r in anytime.items()
                },
                "bcd_only_gbit": round(bcd_only.metrics.fairness_weighted_gbit, 3),
                "bcd_only_wall_s": round(bcd_only.wall_s, 3),
                "previous_gbit": round(previous.metrics.fairness_weighted_gbit, 3),
                "previous_wall_s": round(previous.wall_s, 3),
                "initial_gbit": round(result.initial_metrics.fairness_weighted_gbit, 3),
                "hover_centres_gbit": round(hover, 3),
                "upper_bound_gbit": round(upper_bound_gbit(scenario), 3),
                "interference_free_bound_gbit": round(
                    float(interference_free_slot_bounds(scenario).sum()) * scenario.slot / 1e9, 3
                ),
                "wall_s": round(result.wall_s, 3),
            }
        )
    rows = out["paper_seeds"]
    if not rows:
        print(json.dumps(out, indent=2))
        return
    out["summary"] = {
        "mean_solver_gbit": statistics.mean(r["solver_gbit"] for r in rows),
        "mean_bcd_only_gbit": statistics.mean(r["bcd_only_gbit"] for r in rows),
        "mean_unpruned_gbit": statistics.mean(r["unpruned_gbit"] for r in rows),
        "mean_unpruned_wall_s": statistics.mean(r["unpruned_wall_s"] for r in rows),
        "seeds_below_unpruned": sum(r["solver_gbit"] < r["unpruned_gbit"] - 1e-9 for r in rows),
        "speedup_over_unpruned": statistics.mean(r["unpruned_wall_s"] for r in rows)
        / statistics.mean(r["wall_s"] for r in rows),
        "anytime_mean": {
            k: [
                statistics.mean(r["anytime"][k][0] for r in rows),
                statistics.mean(r["anytime"][k][1] for r in rows),
            ]
            for k in (rows[0]["anytime"] if rows else {})
        },
        "mean_previous_gbit": statistics.mean(r["previous_gbit"] for r in rows),
        "mean_previous_wall_s": statistics.mean(r["previous_wall_s"] for r in rows),
        "seeds_below_previous": sum(r["solver_gbit"] < r["previous_gbit"] - 1e-9 for r in rows),
        "mean_ratio_solver_over_bcd_only": statistics.mean(
            r["solver_gbit"] / r["bcd_only_gbit"] for r in rows
        ),
        "min_ratio_solver_over_bcd_only": min(r["solver_gbit"] / r["bcd_only_gbit"] for r in rows),
        "mean_bcd_only_wall_s": statistics.mean(r["bcd_only_wall_s"] for r in rows),
        "mean_initial_gbit": statistics.mean(r["initial_gbit"] for r in rows),
        "mean_hover_centres_gbit": statistics.mean(r["hover_centres_gbit"] for r in rows),
        "mean_ratio_solver_over_hover_centres": statistics.mean(
            r["solver_gbit"] / r["hover_centres_gbit"] for r in rows
        ),
        "mean_ratio_solver_over_initial": statistics.mean(
            r["solver_gbit"] / r["initial_gbit"] for r in rows
        ),
        "mean_wall_s": statistics.mean(r["wall_s"] for r in rows),
        "max_wall_s": max(r["wall_s"] for r in rows),
        "mean_certified_gap": statistics.mean(
            1 - r["solver_gbit"] / r["upper_bound_gbit"] for r in rows
        ),
        "mean_certified_gap_interference_free_bound": statistics.mean(
            1 - r["solver_gbit"] / r["interference_free_bound_gbit"] for r in rows
        ),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
