"""Distributed execution of a trained policy, scored by the env's plan evaluator.

    python -m marl.evaluate (--checkpoint C | --local-rule) [--scenario S] [--episodes N]
        [--seed K] [--json] [--save-plans DIR]

Episode i is played on layout K + i of `env.layouts` (the layouts the solver and the
comparison see; training never plays them). Each agent acts greedily on its own observation
and GRU state (eq. (27)); each episode is recorded as a plan and scored by `env.evaluate_plan`.
Decision latency is the median time of one agent's step (batch 1, one CPU thread) and of a
whole team's slot (every agent's step, one after another). Paired differences between two
policies and other diagnostics are `python -m experiments.diagnostics`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from cli import ArgumentParser, add_policy_and_layouts, layout_seeds, run_cli


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m marl.evaluate", description=__doc__.split("\n\n")[0])
    add_policy_and_layouts(parser)
    parser.add_argument("--save-plans", help="write each episode's plan .npz here")
    args = parser.parse_args(argv)
    seeds = layout_seeds(args)
    # Imported after parsing: --help and argument errors answer without loading torch.
    from env import load_scenario
    from marl.execution import load_policy, local_rule_plans, rollout_plans, summarize
    from marl.latency import decision_latency

    scenario = load_scenario(args.scenario)
    report: dict = {}
    if args.local_rule:
        results = local_rule_plans(scenario, seeds)
        report.update(summarize(results), checkpoint=None, algo="local_rule", scheme="tapc")
    else:
        policy = load_policy(args.checkpoint)
        results = rollout_plans(policy, scenario, seeds)
        report.update(summarize(results), checkpoint=args.checkpoint)
        report.update(algo=policy.config.run.algo, scheme=policy.config.run.scheme)
        report["latency"] = decision_latency(policy, scenario)
    report["seeds"] = [seeds[0], seeds[-1]]
    if args.save_plans:
        for (_, plan, _), seed in zip(results, seeds, strict=True):
            plan.save(Path(args.save_plans) / f"plan_seed{seed}.npz")
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"{report['algo']}/{report['scheme']} on {report['episodes']} layouts (seeds "
        f"{seeds[0]}-{seeds[-1]}): Gamma_f {report['fairness_weighted_gbit_mean']:.2f} "
        f"+- {report['fairness_weighted_gbit_std']:.2f} Gbit, total "
        f"{report['total_gbit_mean']:.2f} Gbit, final Jain {report['final_jain_mean']:.3f}, "
        f"collisions {report['collisions']}, plans with violations "
        f"{report['plans_with_violations']}"
    )
    if args.local_rule:
        return 0
    lat = report["latency"]
    print(
        f"decision latency (batch 1, one CPU thread): {lat['agent_us']:.0f} us per agent and "
        f"{lat['team_slot_us']:.0f} us per team slot with torch; {lat['numpy_agent_us']:.0f} us "
        f"and {lat['numpy_team_slot_us']:.0f} us with the numpy executor of marl.deploy"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
