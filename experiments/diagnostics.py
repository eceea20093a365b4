"""Diagnostics of distributed policies, beyond their score: how two policies differ on the same
layouts, which half of a learned team loses against the local rule, how evenly the GUs are
served.

    python -m experiments.diagnostics (--checkpoint C | --local-rule | --policy TARGET)
        [--against TARGET]
        [--rule-for uav|user] [--scenario S] [--episodes N] [--seed K] [--json]

`--against` plays a second policy (`rule`, a checkpoint or MODULE:FACTORY, as `--policy`
takes) on the same layouts and reports the paired difference: its
mean over the layouts, its standard error and on how many layouts each is ahead (scores vary
far more from layout to layout than between two policies, so only the paired difference tells
them apart). `--rule-for` lets the local rule play one agent type of a learned team in its
place (`SwappedTeam`). Every run reports when the GUs get their first bits and the worst-served
GU's share of the mean GU's throughput.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Sequence
from typing import Any

from cli import ArgumentParser, add_policy_and_layouts, layout_seeds, run_cli

# torch-backed modules are imported where they are used, so that --help answers at once.


class SwappedTeam:
    """A learned team with the local rule playing one agent type in its place (the swap
    test: which half of a learned policy loses against the rule). The rule reads each agent's
    bare observation, recovered from the team's inputs (`AgentInputs.bare`)."""

    def __init__(self, env, team, rule_for: str) -> None:
        from marl.execution import RuleActor
        from marl.inputs import AgentInputs

        if rule_for not in team.kinds:
            raise ValueError(
                f"--rule-for: the policy has no {rule_for!r} agents; it has {', '.join(team.kinds)}"
            )
        self.team, self.rule, self.rule_for = team, RuleActor(env), rule_for
        self.inputs, self.kinds = team.inputs, team.kinds
        self.bare = AgentInputs(env, team.inputs).bare

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, Any]:
        return {
            "team": self.team.initial_state(batch, counts),
            "rule": self.rule.initial_state(batch, counts),
        }

    def act(self, obs, avail, hidden, epsilon=0.0, generator=None):
        learned, team_hidden = self.team.act(obs, avail, hidden["team"], epsilon, generator)
        bare = {k: self.bare(x, k) for k, x in obs.items()}
        ruled, rule_hidden = self.rule.act(bare, avail, hidden["rule"], epsilon, generator)
        actions = {k: ruled[k] if k == self.rule_for else learned[k] for k in self.kinds}
        # The rule's UAVs remember the move that was played.
        rule_hidden["uav"] = actions["uav"].cpu().numpy()
        return actions, {"team": team_hidden, "rule": rule_hidden}


def paired_difference(mine: list[tuple], theirs: list[tuple]) -> dict:
    """Two policies' (scenario, plan, metrics) episodes on the same layouts: the other's mean
    Gamma_f, and per layout mine minus theirs (Gbit): its mean, the standard error of that
    mean, and on how many layouts mine is ahead and behind."""
    if [sc.seed for sc, _, _ in mine] != [sc.seed for sc, _, _ in theirs]:
        raise ValueError("a paired difference needs both policies on the same layouts")
    others = [m.fairness_weighted_gbit for _, _, m in theirs]
    diff = [m.fairness_weighted_gbit - o for (_, _, m), o in zip(mine, others, strict=True)]
    return {
        "gbit_mean": statistics.mean(others),
        "difference_gbit_mean": statistics.mean(diff),
        "difference_gbit_se": statistics.stdev(diff) / len(diff) ** 0.5,
        "ahead": sum(d > 0 for d in diff),
        "behind": sum(d < 0 for d in diff),
        "per_episode_gbit": others,
    }


def first_service_slots(rates):
    """rates [T, M] -> the 1-based slot of each GU's first nonzero rate, sorted ascending
    (T + 1 for a GU never served)."""
    import numpy as np

    served = rates > 0
    first = np.where(served.any(0), served.argmax(0) + 1, rates.shape[0] + 1)
    return np.sort(first)


def worst_user_share(metrics) -> float:
    """The lowest GU throughput of an episode over the mean GU's (1 = all equal, 0 = one GU
    unserved)."""
    import numpy as np

    throughput = np.asarray(metrics.user_throughput_gbit)
    return float(throughput.min() / throughput.mean()) if throughput.mean() > 0 else 0.0


def service(results: list[tuple]) -> dict:
    """How fast and how evenly the GUs get served, averaged over the episodes: the slot at
    which the k-th GU to get a first bit got it, and the worst-served GU's share."""
    import numpy as np

    return {
        "first_service_slot_by_rank": np.mean(
            [first_service_slots(m.rates) for _, _, m in results], 0
        ).tolist(),
        "worst_user_share_mean": statistics.mean(worst_user_share(m) for _, _, m in results),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.diagnostics", description=__doc__.split("\n\n")[0]
    )
    add_policy_and_layouts(parser)
    parser.add_argument(
        "--against",
        metavar="TARGET",
        help="also play this policy on the same layouts ('rule', a checkpoint .pt or "
        "MODULE:FACTORY) and report the paired difference (this policy minus that one)",
    )
    parser.add_argument(
        "--rule-for",
        choices=("uav", "user"),
        help="with --checkpoint: the local rule plays these agents, the checkpoint the others",
    )
    args = parser.parse_args(argv)
    seeds = layout_seeds(args)
    if args.rule_for and not args.checkpoint:
        raise ValueError("--rule-for: needs --checkpoint (the rule plays the other half)")
    if args.policy and len(args.policy) > 1:
        raise ValueError("--policy: one policy here; --against names the second")
    if args.against and args.episodes < 2:
        raise ValueError(f"--episodes: --against needs at least 2 layouts, got {args.episodes}")
    from env import load_scenario
    from marl.execution import play_layouts, policy_env, summarize
    from marl.onboard import CheckpointPolicy, chosen_policies, distributed_policy, play
    from policies.interface import PolicyError

    scenario = load_scenario(args.scenario)
    # Loaded first, so that a bad policy is refused before anything is played.
    ((name, policy),) = chosen_policies(args, scenario)
    other = None
    if args.against:
        try:
            other = distributed_policy(args.against, scenario, args.against)
        except PolicyError as error:
            raise ValueError(f"--against: {error}") from None
    if args.rule_for:
        if not isinstance(policy, CheckpointPolicy):
            raise ValueError(f"--rule-for: needs a checkpoint of marl.train; {name} is not one")
        env = policy_env(policy.policy, scenario, len(seeds))
        team = SwappedTeam(env, policy.policy.team, args.rule_for)
        results = play_layouts(env, team, scenario, seeds)
    else:
        results = play(policy, scenario, seeds, name)
    report = {"policy": name, "rule_for": args.rule_for, "seeds": [seeds[0], seeds[-1]]}
    report.update(summarize(results), **service(results))
    if args.against:
        theirs = play(other, scenario, seeds, args.against)
        report["against"] = {"policy": args.against, **paired_difference(results, theirs)}
    if args.json:
        print(json.dumps(report))
        return 0
    swapped = f" with the rule for the {args.rule_for} agents" if args.rule_for else ""
    print(
        f"{name}{swapped} on {report['episodes']} layouts (seeds {seeds[0]}-{seeds[-1]}): "
        f"Gamma_f {report['fairness_weighted_gbit_mean']:.2f} Gbit"
    )
    if args.against:
        pair = report["against"]
        them = "the local rule" if args.against == "rule" else args.against
        print(
            f"paired with {them} on the same layouts ({pair['gbit_mean']:.2f} Gbit): "
            f"{pair['difference_gbit_mean']:+.2f} Gbit "
            f"(se {pair['difference_gbit_se']:.2f}), ahead on {pair['ahead']} and behind on "
            f"{pair['behind']} of {report['episodes']}"
        )
    first = ", ".join(f"{slot:.1f}" for slot in report["first_service_slot_by_rank"])
    print(
        f"the GUs' first bits, earliest to latest, in slots {first} on average; the "
        f"worst-served GU gets {report['worst_user_share_mean']:.2f} of the mean GU's throughput"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
