"""`python -m env.evaluate --scenario S --plan P.npz [--json]`: score any plan."""

from __future__ import annotations

import json
from collections.abc import Sequence

from env.cli import ArgumentParser, run_cli
from env.plan import Metrics, evaluate_plan, load_plan
from env.scenario import load_scenario


def format_metrics(metrics: Metrics) -> str:
    """A short human-readable report of one plan's metrics."""
    lines = [
        f"fairness-weighted throughput  {metrics.fairness_weighted_gbit:10.3f} Gbit",
        f"total throughput              {metrics.total_gbit:10.3f} Gbit",
        f"Jain index (last slot, mean)  {metrics.final_jain:10.4f} {metrics.mean_jain:8.4f}",
        "per-GU throughput (Gbit)      "
        + " ".join(f"{g:.2f}" for g in metrics.user_throughput_gbit),
        f"collisions                    {metrics.collisions:10d}",
    ]
    if metrics.violations:
        lines.append(f"violations ({len(metrics.violations)}):")
        lines += [f"  - {v}" for v in metrics.violations]
    else:
        lines.append("violations                          none")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m env.evaluate", description=__doc__)
    parser.add_argument("--scenario", default="scenarios/paper.yaml", help="scenario YAML")
    parser.add_argument("--plan", required=True, help="plan .npz")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    metrics = evaluate_plan(scenario, load_plan(args.plan))
    print(json.dumps(metrics.to_dict()) if args.json else format_metrics(metrics))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
