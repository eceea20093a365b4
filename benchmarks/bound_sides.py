"""Which side of the certified gap is loose: per layout seed, the certified bounds (on the
total throughput, and on Gamma_f: the same, or lower where `solvers.fairness_bound` keeps
Jain's index), the Gamma_f plan's Gamma_f and total, and the total of the plan that maximizes
the total itself (`--objective sum_rate`). A sum-rate plan near the total's bound says the
bound's sum-rate side is tight and the gap lies in what fairness and mobility cost; one far
below says the sum-rate side is loose. Prints one JSON object.

    python benchmarks/bound_sides.py [--scenario scenarios/paper.yaml] [--seeds 0-9]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from cli import parse_seeds
from env import load_scenario
from solvers.bcd import solve_scenario
from solvers.bound import certified_bound
from solvers.settings import SolverSettings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--seeds", default="0-9")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    rows = []
    for seed in parse_seeds(args.seeds):
        sc = scenario.replace(seed=seed)
        bound = certified_bound(sc)
        fair = solve_scenario(sc, SolverSettings()).metrics
        total = solve_scenario(sc, SolverSettings(objective="sum_rate")).metrics
        rows.append(
            {
                "seed": seed,
                "bound_gbit": round(bound.gbit, 2),
                "total_bound_gbit": round(bound.total_gbit, 2),
                "bound_kind": bound.kind,
                "gamma_f_plan_gamma_f": round(fair.fairness_weighted_gbit, 2),
                "gamma_f_plan_total": round(fair.total_gbit, 2),
                "sum_rate_plan_total": round(total.total_gbit, 2),
                "sum_rate_plan_gamma_f": round(total.fairness_weighted_gbit, 2),
            }
        )
        print(json.dumps(rows[-1]), flush=True, file=sys.stderr)  # progress
    keys = [k for k in rows[0] if k not in ("seed", "bound_kind")]
    mean = {k: round(statistics.mean(r[k] for r in rows), 2) for k in keys}
    # Gamma_f against the bound on Gamma_f, totals against the bound on the total.
    ratios = {
        f"{k}_over_bound": round(statistics.mean(r[k] / r[against] for r in rows), 4)
        for k, against in (
            ("gamma_f_plan_gamma_f", "bound_gbit"),
            ("gamma_f_plan_total", "total_bound_gbit"),
            ("sum_rate_plan_total", "total_bound_gbit"),
        )
    }
    print(json.dumps({"scenario": args.scenario, "rows": rows, "mean": mean, **ratios}, indent=2))


if __name__ == "__main__":
    main()
