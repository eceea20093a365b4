"""`python -m env.evaluate --scenario S (--plan P.npz [--seed K] | --plans DIR [--seeds A-B])`:
score any plan, or many in one process.

A plan is checked against the scenario's layout of seed K (`--seed`; default: the scenario's
own `seed`). `--plans DIR` scores the plans `DIR/plan_seed<K>.npz` (what `marl.evaluate
--save-plans` and `examples/my_optimizer.py` write), each against seed K's layout: every one
in DIR, or those of `--seeds`. Exit status: 0 when every plan is feasible, 1 when one breaks a
constraint (it is still scored and its violations listed), 2 for input that cannot be read as
a scenario or a plan of it (another scenario's shape, larger or smaller, is refused before its
data is read).
"""

from __future__ import annotations

import json
import re
import statistics
from collections.abc import Sequence
from pathlib import Path

from cli import ArgumentParser, format_metrics, parse_seeds, run_cli

PLAN_FILE = re.compile(r"plan_seed(\d+)\.npz")


def plan_files(folder: str, seeds: str | None) -> dict[int, Path]:
    """seed -> `folder/plan_seed<seed>.npz`: the seeds given (each must be there) or all."""
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"--plans: no folder {folder}")
    found = {int(m[1]): p for p in root.iterdir() if (m := PLAN_FILE.fullmatch(p.name))}
    if seeds is None:
        if not found:
            raise ValueError(f"--plans: {folder} holds no plan_seed<K>.npz")
        return dict(sorted(found.items()))
    wanted = parse_seeds(seeds)
    missing = [s for s in wanted if s not in found]
    if missing:
        raise ValueError(f"--plans: {folder} has no plan_seed<K>.npz for seeds {missing}")
    return {s: found[s] for s in wanted}


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m env.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", required=True, help="scenario YAML the plans were made for")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--plan", help="plan .npz (docs/model.md, 'Plans')")
    source.add_argument("--plans", metavar="DIR", help="a folder of plan_seed<K>.npz")
    parser.add_argument("--seed", type=int, help="with --plan: the layout seed it was made for")
    parser.add_argument("--seeds", help="with --plans: only these seeds, e.g. 0-9 (all must be)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per plan")
    args = parser.parse_args(argv)
    if args.plan and args.seeds:
        raise ValueError("--seeds: goes with --plans DIR; one --plan takes --seed K")
    if args.plans and args.seed is not None:
        raise ValueError("--seed: goes with --plan P; --plans DIR takes --seeds A-B")
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    # Imported after parsing: --help and argument errors answer without loading torch.
    from env.plan import evaluate_plan, load_plan
    from env.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.plan:
        seed = scenario.seed if args.seed is None else args.seed
        files = {seed: Path(args.plan)}
    else:
        files = plan_files(args.plans, args.seeds)
    # Every plan is read and checked before the first is scored.
    plans = {s: load_plan(p, scenario.replace(seed=s)) for s, p in files.items()}
    results = {s: evaluate_plan(scenario.replace(seed=s), plan) for s, plan in plans.items()}
    for seed, metrics in results.items():
        if args.json:
            print(json.dumps({"seed": seed, "plan": str(files[seed]), **metrics.to_dict()}))
        elif args.plan:
            print(format_metrics(metrics))
        else:
            feasible = "feasible" if metrics.feasible else "; ".join(metrics.violations)
            print(f"seed {seed}: Gamma_f {metrics.fairness_weighted_gbit:.3f} Gbit ({feasible})")
    if len(results) > 1 and not args.json:
        mean = statistics.mean(m.fairness_weighted_gbit for m in results.values())
        print(f"mean over {len(results)} plans: Gamma_f {mean:.3f} Gbit")
    return 1 if any(m.violations for m in results.values()) else 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
