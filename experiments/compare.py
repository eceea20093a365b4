"""The main job: distributed MARL against the centralized BCD/SCA optimizer, honestly.

    python -m experiments.compare [--scenario scenarios/paper.yaml] [--seeds 0-9]
        [--checkpoint checkpoints/hc_qmix_tapc_paper.pt] [--out results/compare] [--json]

For each seed, the scenario's own rule draws the layout (GU positions and UAV starts); the
BCD/SCA solver plans the episode knowing everything; the MARL policy plays it by distributed
execution; reference plans (`policies.reference`) hover where the UAVs start and over k-means
centres; the local rule of `policies.local_rule` plays it on each agent's own observations and
a UAV's memory of them (what a hand-written distributed policy gets), and once more seeing
every entity (its price of partial observation); every other compatible
checkpoint shipped in `checkpoints/` (other schemes, full sensing, the paper method) is played too.
Every plan is scored by `env.evaluate_plan`. The table reports, per method, the mean and
spread over seeds of Gamma_f, total throughput and Jain index, the gap to the solver
(1 - Gamma_f / Gamma_f of BCD/SCA) and to the certified upper bound, the solver's wall time
per scenario and the MARL decision latency per agent and per slot, and their ratio.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

from cli import ArgumentParser, parse_seeds, run_cli

DEFAULT_CHECKPOINT = "checkpoints/hc_qmix_tapc_paper.pt"


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.compare", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--scenario", default="scenarios/paper.yaml", help="scenario YAML")
    parser.add_argument("--seeds", default="0-9", help="layout seeds, e.g. 0-9 or 1,4,7")
    parser.add_argument(
        "--checkpoint",
        default=DEFAULT_CHECKPOINT,
        help="the MARL policy; every compatible checkpoint beside it is played too",
    )
    parser.add_argument(
        "--no-marl",
        action="store_true",
        help="compare the solver, the reference plans and the local rule only",
    )
    parser.add_argument("--out", default="results/compare", help="folder for CSV, JSON, figures")
    parser.add_argument("--json", action="store_true", help="print one JSON object only")
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    # Imported after parsing: --help and argument errors answer without loading torch.
    from env import load_scenario
    from experiments.comparison import (
        RULE,
        RULE_FULL,
        SOLVER,
        format_table,
        run_comparison,
        shipped_checkpoints,
        to_json,
        write_outputs,
    )
    from marl.execution import check_compatible, load_policy

    scenario = load_scenario(args.scenario)
    checkpoints = {}
    if not args.no_marl:
        try:
            check_compatible(load_policy(args.checkpoint), scenario)
        except ValueError as exc:
            raise ValueError(
                f"{args.checkpoint}: {exc}; give --checkpoint a policy trained on this scenario "
                "(python -m marl.train --scenario ...), or --no-marl to compare the solver, the "
                "reference plans and the local rule only"
            ) from None
        checkpoints = shipped_checkpoints(args.checkpoint, scenario)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    references = ["hover_centres", "hover_start", RULE, RULE_FULL]
    methods = ", ".join([SOLVER, *checkpoints, *references])
    progress(f"comparing {methods} on seeds {args.seeds}")
    comparison = run_comparison(scenario, seeds, checkpoints, progress=progress)
    files = write_outputs(comparison, args.out)
    if args.json:
        print(json.dumps(to_json(comparison)))
        return 0
    print(format_table(comparison))
    print(f"\nwritten: {', '.join(str(p) for p in files.values())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
