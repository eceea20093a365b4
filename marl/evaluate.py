"""Distributed execution of a trained policy, scored by the env's plan evaluator.

    python -m marl.evaluate (--checkpoint C [--rule-for uav|user] | --local-rule)
        [--against rule|C2] [--scenario S] [--episodes N] [--seed K] [--json]
        [--save-plans DIR]

Episode i is played on layout K + i of `env.layouts` (the layouts the solver and the
comparison see; training never plays them). Each agent acts greedily on its own observation
and GRU state (eq. (27)); each episode is recorded as a plan and scored by `env.evaluate_plan`.
Decision latency is the median time of one agent's step (batch 1, one CPU thread) and of a
whole team's slot (every agent's step, one after another). `--rule-for` swaps one half of
the team for the local rule: which agents of a learned policy lose against it. `--against`
plays a second policy on the same layouts and reports the paired difference: its mean over
the layouts, its standard error and on how many layouts each is ahead (scores of two policies
vary far more from layout to layout than between the policies, so only the paired difference
tells them apart).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from cli import ArgumentParser, run_cli


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m marl.evaluate", description=__doc__.split("\n\n")[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--checkpoint",
        help="a checkpoint of marl.train (checkpoints/*.pt) or an ensemble of marl.ensemble",
    )
    source.add_argument(
        "--local-rule",
        action="store_true",
        help="play the local rule (policies.local_rule, TAPC) instead of a checkpoint",
    )
    parser.add_argument(
        "--rule-for",
        choices=("uav", "user"),
        help="with --checkpoint: the local rule plays these agents, the checkpoint the others",
    )
    parser.add_argument(
        "--against",
        metavar="rule|C2",
        help="also play the local rule ('rule') or checkpoint C2 on the same layouts and report "
        "the paired difference (this policy minus that one)",
    )
    parser.add_argument(
        "--scenario", default="scenarios/paper.yaml", help="scenario YAML (physics and scoring)"
    )
    parser.add_argument("--episodes", type=int, default=20, help="layouts to play, one each")
    parser.add_argument("--seed", type=int, default=1000, help="first layout seed (eval stream)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--save-plans", help="write each episode's plan .npz here")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    if args.rule_for and args.local_rule:
        raise ValueError("--rule-for: needs --checkpoint (the rule plays the other half)")
    if args.against and args.episodes < 2:
        raise ValueError(f"--episodes: --against needs at least 2 layouts, got {args.episodes}")
    # Imported after parsing: --help and argument errors answer without loading torch.
    from env import load_scenario
    from marl.execution import (
        decision_latency,
        load_policy,
        local_rule_plans,
        paired_difference,
        rollout_plans,
        summarize,
    )

    scenario = load_scenario(args.scenario)
    seeds = list(range(args.seed, args.seed + args.episodes))
    # Loaded first, so that a bad second checkpoint is refused before anything is played.
    other = None
    if args.against not in (None, "rule"):
        try:
            other = load_policy(args.against)
        except ValueError as error:
            raise ValueError(f"--against: {error}") from None
    report: dict = {}
    if args.local_rule:
        results = local_rule_plans(scenario, seeds)
        report.update(summarize(results), checkpoint=None, algo="local_rule", scheme="tapc")
    else:
        policy = load_policy(args.checkpoint)
        results = rollout_plans(policy, scenario, seeds, args.rule_for)
        report.update(summarize(results), checkpoint=args.checkpoint, rule_for=args.rule_for)
        report.update(algo=policy.config.run.algo, scheme=policy.config.run.scheme)
        report["members"] = len(policy.team.members)  # > 1: a seed ensemble (marl.ensemble)
        report["distilled_from"] = policy.distillation.get("teacher")  # marl.distill's teacher
        report["latency"] = decision_latency(policy, scenario)
    report["seeds"] = [seeds[0], seeds[-1]]
    if args.against:
        theirs = (
            local_rule_plans(scenario, seeds)
            if other is None
            else rollout_plans(other, scenario, seeds)
        )
        report["against"] = {
            "policy": args.against,
            **paired_difference(results, theirs),
        }
    if args.save_plans:
        for (_, plan, _), seed in zip(results, seeds, strict=True):
            plan.save(Path(args.save_plans) / f"plan_seed{seed}.npz")
    if args.json:
        print(json.dumps(report))
        return 0
    swapped = f" with the rule for the {args.rule_for} agents" if args.rule_for else ""
    print(
        f"{report['algo']}/{report['scheme']}{swapped} on {report['episodes']} layouts (seeds "
        f"{seeds[0]}-{seeds[-1]}): Gamma_f {report['fairness_weighted_gbit_mean']:.2f} "
        f"+- {report['fairness_weighted_gbit_std']:.2f} Gbit, total "
        f"{report['total_gbit_mean']:.2f} Gbit, final Jain {report['final_jain_mean']:.3f}, "
        f"collisions {report['collisions']}, plans with violations "
        f"{report['plans_with_violations']}"
    )
    if args.against:
        pair = report["against"]
        print(
            f"paired with {'the local rule' if other is None else args.against} on the same "
            f"layouts ({pair['gbit_mean']:.2f} Gbit): {pair['difference_gbit_mean']:+.2f} Gbit "
            f"(se {pair['difference_gbit_se']:.2f}), ahead on {pair['ahead']} and behind on "
            f"{pair['behind']} of {report['episodes']}"
        )
    first = ", ".join(f"{slot:.1f}" for slot in report["first_service_slot_by_rank"])
    print(
        f"the GUs' first bits, earliest to latest, in slots {first} on average; the "
        f"worst-served GU gets "
        f"{report['worst_user_share_mean']:.2f} of the mean GU's throughput"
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
