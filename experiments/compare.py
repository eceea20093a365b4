"""The main job: distributed MARL against the centralized BCD/SCA optimizer, honestly.

    python -m experiments.compare [--scenario scenarios/paper.yaml] [--seeds 0-9]
        [--checkpoint checkpoints/hc_qmix_tapc_paper.pt] [--policy [NAME=]TARGET ...]
        [--plans NAME=DIR ...] [--solver-FLAG V ...] [--out results/compare] [--json]

For each seed, the scenario's own rule draws the layout (GU positions and UAV starts); the
BCD/SCA solver plans the episode knowing everything; the MARL policy plays it by distributed
execution; reference plans (`policies.reference`) hover where the UAVs start and over k-means
centres; the local rule of `policies.local_rule` plays it on each agent's own observations and
a UAV's memory of them (what a hand-written distributed policy gets), and once more seeing
every entity (its price of partial observation); every other compatible
checkpoint shipped in `checkpoints/` (other schemes, full sensing, the paper method) is played too.
`--policy` adds a distributed policy of one's own (`policies.interface`: 'rule', a checkpoint
or MODULE:FACTORY) and `--plans NAME=DIR` a centralized method's plans, one
`plan_seed<K>.npz` per seed (docs/usage.md). Every plan is scored by `env.evaluate_plan`. The
table reports, per method, the mean and spread over seeds of Gamma_f, total throughput and
Jain index, the gap to the solver (1 - Gamma_f / Gamma_f of BCD/SCA), to the solver's plan made
playable by the agents (`bcd_sca_agents`: compass moves of V tau and the b power levels,
`solvers.agent_space`; the price of deciding apart alone) and to the certified
upper bound, the solver's wall time per scenario with its process count and CPU time, and
every distributed policy's decision latency per agent and per slot (`policies.play`), with how
many team slots the CPU time of one solve buys.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from cli import ArgumentParser, add_fields, parse_seeds, run_cli
from solvers.settings import ASSOCIATIONS, SCHEMES, SURROGATES, SolverSettings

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
    parser.add_argument(
        "--policy",
        action="append",
        metavar="[NAME=]TARGET",
        help="also play a distributed policy (repeatable): 'rule', a checkpoint .pt, or "
        "MODULE:FACTORY with MODULE a module or a .py file (docs/usage.md); NAME names its row",
    )
    parser.add_argument(
        "--plans",
        action="append",
        metavar="NAME=DIR",
        help="also score a method's own plans (repeatable): DIR holds plan_seed<K>.npz for "
        "every seed K",
    )
    parser.add_argument("--out", default="results/compare", help="folder for CSV, JSON, figures")
    parser.add_argument("--json", action="store_true", help="print one JSON object only")
    solver = parser.add_argument_group("the reference solver (python -m solvers.bcd_sca --help)")
    add_fields(
        solver,
        SolverSettings,
        prefix="solver-",
        types={"time_limit": float},
        choices={"association": ASSOCIATIONS, "surrogate": SURROGATES, "scheme": SCHEMES},
        # The references are Gamma_f's, and both are always made: the relaxed plan and the
        # agents' plan from it.
        exclude=("action_space", "objective"),
    )
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    solver_settings = SolverSettings(
        **{
            f.name: getattr(args, f.name)
            for f in dataclasses.fields(SolverSettings)
            if f.name not in ("action_space", "objective")
        }
    )
    # Imported after parsing: --help and argument errors answer without loading torch.
    from env import load_scenario
    from experiments.comparison import (
        RULE,
        RULE_FULL,
        SOLVER,
        SOLVER_AGENTS,
        format_table,
        run_comparison,
        shipped_checkpoints,
        to_json,
        write_outputs,
    )
    from marl.execution import check_compatible, load_policy
    from marl.onboard import distributed_policy, policy_specs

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
    own_policies, own_plans = policy_specs(args.policy), plan_specs(args.plans)
    methods = [
        SOLVER,
        SOLVER_AGENTS,
        *references,
        *checkpoints,
        *(n for n, _ in own_policies + own_plans),
    ]
    taken = sorted({m for m in methods if methods.count(m) > 1})
    if taken:
        raise ValueError(f"--policy/--plans: the row name {taken[0]!r} is taken; name it NAME=")
    # Everything a user gave is read and checked before the first solve.
    policies = {n: distributed_policy(t, scenario, n) for n, t in own_policies}
    plans = {n: read_plans(folder, scenario, seeds) for n, folder in own_plans}
    progress(f"comparing {', '.join(methods)} on seeds {args.seeds}")
    comparison = run_comparison(
        scenario, seeds, checkpoints, solver_settings, progress, policies, plans
    )
    files = write_outputs(comparison, args.out)
    if args.json:
        print(json.dumps(to_json(comparison)))
        return 0
    print(format_table(comparison))
    print(f"\nwritten: {', '.join(str(p) for p in files.values())}")
    return 0


def plan_specs(specs: list[str] | None) -> list[tuple[str, str]]:
    """`--plans NAME=DIR` options as (name, folder) pairs."""
    out = []
    for spec in specs or []:
        name, sep, folder = spec.partition("=")
        if not sep or not name or not folder:
            raise ValueError(f"--plans {spec!r}: expected NAME=DIR")
        out.append((name, folder))
    return out


def read_plans(folder: str, scenario, seeds: list[int]) -> dict:
    """Each seed's plan from `folder/plan_seed<K>.npz`, checked to be a plan of that seed's
    layout of `scenario` (`env.load_plan` refuses another scenario's shape)."""
    from env import load_plan

    missing = [s for s in seeds if not (Path(folder) / f"plan_seed{s}.npz").is_file()]
    if missing:
        raise ValueError(
            f"--plans {folder}: no plan_seed<K>.npz for seeds {missing} (of {len(seeds)} asked)"
        )
    plans = {}
    for seed in seeds:
        sc = scenario.replace(seed=seed)
        path = Path(folder) / f"plan_seed{seed}.npz"
        plan = load_plan(path, sc)
        start, users = sc.layout()
        if not (close(plan.uav_start, start) and close(plan.user_xy, users)):
            raise ValueError(
                f"{path}: its layout (UAV starts, GU positions) is not seed {seed}'s of "
                "the scenario"
            )
        plans[seed] = plan
    return plans


def close(a, b) -> bool:
    import numpy as np

    return a.shape == b.shape and bool(np.allclose(a, b, rtol=0, atol=1e-3))


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
