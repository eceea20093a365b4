"""Distributed execution of policies, scored by the env's plan evaluator.

    python -m marl.evaluate (--checkpoint C | --local-rule | --policy [NAME=]TARGET ...)
        [--scenario S] [--episodes N] [--seed K] [--json] [--save-plans DIR]

Episode i is played on layout K + i of `env.layouts` (the layouts the solver and the
comparison see; training never plays them). Each agent acts on its own observation and what
it holds on board (a checkpoint's agents greedily on their GRU state, eq. (27)); each episode
is recorded as a plan and scored by `env.evaluate_plan`. `--policy` takes `rule`, a checkpoint
or a user's MODULE:FACTORY (`policies.interface`, docs/usage.md), several times for several
rows. Decision latency is measured one way for every policy (`policies.play`): the median of
one agent's `act` and of a whole team's slot, batch 1, one CPU thread, input building
included. Paired differences between two policies and other diagnostics are
`python -m experiments.diagnostics`.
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
    from marl.execution import summarize
    from marl.onboard import CheckpointPolicy, algorithm_of, chosen_policies, play
    from policies.play import decision_latency

    scenario = load_scenario(args.scenario)
    chosen = chosen_policies(args, scenario)
    reports, plans = [], []
    for name, policy in chosen:
        results = play(policy, scenario, seeds, name)
        report = {"policy": name, **summarize(results), "scheme": policy.scheme}
        report["algo"] = algorithm_of(policy)
        if isinstance(policy, CheckpointPolicy):
            report["checkpoint"] = policy.path
        report["latency"] = decision_latency(policy, scenario, name=name)
        report["seeds"] = [seeds[0], seeds[-1]]
        reports.append(report)
        plans.append([plan for _, plan, _ in results])
    # Written once every policy has played: a policy that breaks the interface leaves nothing.
    if args.save_plans:
        for (name, _), played in zip(chosen, plans, strict=True):
            folder = Path(args.save_plans) / (name if len(chosen) > 1 else "")
            for plan, seed in zip(played, seeds, strict=True):
                plan.save(folder / f"plan_seed{seed}.npz")
    for report in reports:
        if args.json:
            print(json.dumps(report))
            continue
        lat = report["latency"]
        print(
            f"{report['policy']} ({report['scheme']}) on {report['episodes']} layouts (seeds "
            f"{seeds[0]}-{seeds[-1]}): Gamma_f {report['fairness_weighted_gbit_mean']:.2f} "
            f"+- {report['fairness_weighted_gbit_std']:.2f} Gbit, total "
            f"{report['total_gbit_mean']:.2f} Gbit, final Jain {report['final_jain_mean']:.3f}, "
            f"collisions {report['collisions']}, plans with violations "
            f"{report['plans_with_violations']}; decision latency (batch 1, one CPU thread) "
            f"{lat['agent_us']:.0f} us per agent, {lat['team_slot_us']:.0f} us per team slot"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
