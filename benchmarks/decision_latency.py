"""Decision latency of every kind of distributed policy, side by side, one way: each agent's
`act` through the interface (`policies.play.decision_latency`), batch 1, one CPU thread, the
agent building its own inputs included.

Prints one JSON object: per policy, one agent's median decision and a team slot's (every
agent in turn), in microseconds, and their ratios to the paper's FC agent. Each figure is the
best of `--passes` interleaved passes, because a pass on these virtual machines can read up to
2x slow at random.

    python benchmarks/decision_latency.py [--scenario scenarios/paper.yaml] [--passes 3]
        [--policy NAME=TARGET ...]
"""

from __future__ import annotations

import argparse
import json
import platform

from env import load_scenario
from marl.onboard import distributed_policy, policy_specs
from policies.play import decision_latency

DEFAULT = {
    "local_rule": "rule",
    "greedy_example": "examples/greedy.py:make",
    "paper_fc_agent": "checkpoints/hc_qmix_tapc_paper_fc.pt",
    "shipped_entity_agent": "checkpoints/hc_qmix_tapc_paper.pt",
    "distilled": "checkpoints/hc_qmix_tapc_paper_distilled.pt",
    "seed_ensemble_of_6": "checkpoints/hc_qmix_tapc_paper_ensemble.pt",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=2, help="whole episodes per pass")
    parser.add_argument("--policy", action="append", help="more policies, NAME=TARGET")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    targets = dict(DEFAULT) | dict(policy_specs(args.policy))
    policies = {name: distributed_policy(t, scenario, name) for name, t in targets.items()}
    best: dict[str, dict[str, float]] = {}
    for _ in range(args.passes):
        for name, policy in policies.items():
            figures = decision_latency(policy, scenario, args.episodes, name=name)
            kept = best.setdefault(name, figures)
            for key, value in figures.items():
                kept[key] = min(kept[key], value)
    fc = best["paper_fc_agent"]
    result = {
        "scenario": args.scenario,
        "machine": platform.processor() or platform.machine(),
        "passes": args.passes,
        "episodes_per_pass": args.episodes,
        "policies": {
            name: {
                "agent_us": round(f["agent_us"], 1),
                "team_slot_us": round(f["team_slot_us"], 1),
                "agent_x_fc": round(f["agent_us"] / fc["agent_us"], 2),
                "team_slot_x_fc": round(f["team_slot_us"] / fc["team_slot_us"], 2),
            }
            for name, f in best.items()
        },
    }
    one = best["shipped_entity_agent"]["agent_us"]
    result["ensemble_agent_x_one_member"] = round(best["seed_ensemble_of_6"]["agent_us"] / one, 2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
