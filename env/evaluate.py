"""`python -m env.evaluate --scenario S --plan P.npz [--json]`: score any plan.

Exit status: 0 for a feasible plan, 1 for a plan that breaks a constraint (it is still scored
and its violations listed), 2 for input that cannot be read as a scenario or a plan.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from cli import ArgumentParser, format_metrics, run_cli


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m env.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--scenario", required=True, help="scenario YAML the plan was made for (its layout too)"
    )
    parser.add_argument("--plan", required=True, help="plan .npz (docs/model.md, 'Plans')")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    # Imported after parsing: --help and argument errors answer without loading torch.
    from env.plan import evaluate_plan, load_plan
    from env.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    metrics = evaluate_plan(scenario, load_plan(args.plan, scenario))
    print(json.dumps(metrics.to_dict()) if args.json else format_metrics(metrics))
    return 1 if metrics.violations else 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
