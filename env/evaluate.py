"""`python -m env.evaluate --scenario S --plan P.npz [--json]`: score any plan."""

from __future__ import annotations

import json
from collections.abc import Sequence

from cli import ArgumentParser, format_metrics, run_cli
from env.plan import evaluate_plan, load_plan
from env.scenario import load_scenario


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
