"""Decision latency of every kind of distributed policy, side by side, one way: each agent's
`act` through the interface (`policies.play.decision_latency`), batch 1, one CPU thread, the
agent building its own inputs included. Every checkpoint is timed on each executor of
`marl.compiled` ("name/numpy", "name/numba"), each against the FC agent on the same one.

Prints one JSON object: per policy, one agent's median decision and a team slot's (every
agent in turn), in microseconds, and their ratios to the paper's FC agent. Each figure is the
best of `--passes` interleaved passes, because a pass on these virtual machines can read up to
2x slow at random.

    python benchmarks/decision_latency.py [--scenario scenarios/paper.yaml] [--passes 3]
        [--policy NAME=TARGET ...] [--executors numpy,numba]
"""

from __future__ import annotations

import argparse
import json
import platform

from env import load_scenario
from marl.compiled import EXECUTORS, check_executor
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
    parser.add_argument(
        "--executors",
        default=",".join(EXECUTORS),
        help="the checkpoints' executors, comma-separated",
    )
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    executors = [check_executor(e) for e in args.executors.split(",")]
    targets = dict(DEFAULT) | dict(policy_specs(args.policy))
    # A checkpoint's agents once per executor ("name/executor"); other policies once.
    policies = {}
    for name, target in targets.items():
        for executor in executors if target.endswith(".pt") else [None]:
            row = name if executor is None else f"{name}/{executor}"
            policies[row] = distributed_policy(target, scenario, name, executor or "auto")
    best: dict[str, dict[str, float]] = {}
    for _ in range(args.passes):
        for name, policy in policies.items():
            figures = decision_latency(policy, scenario, args.episodes, name=name)
            kept = best.setdefault(name, figures)
            for key, value in figures.items():
                kept[key] = min(kept[key], value)

    def ratios(name: str, fc: str) -> dict:
        f, base = best[name], best[fc]
        return {
            "agent_us": round(f["agent_us"], 1),
            "team_slot_us": round(f["team_slot_us"], 1),
            "agent_x_fc": round(f["agent_us"] / base["agent_us"], 2),
            "team_slot_x_fc": round(f["team_slot_us"] / base["team_slot_us"], 2),
        }

    # Each policy against the FC agent on the same executor (the rule and a user's policy
    # against FC on numpy, the executor needing nothing but numpy).
    result = {
        "scenario": args.scenario,
        "machine": platform.processor() or platform.machine(),
        "passes": args.passes,
        "episodes_per_pass": args.episodes,
        "policies": {
            name: ratios(name, "paper_fc_agent/" + (name.partition("/")[2] or executors[0]))
            for name in best
        },
    }
    for executor in executors:
        one = best[f"shipped_entity_agent/{executor}"]["agent_us"]
        ensemble = best[f"seed_ensemble_of_6/{executor}"]["agent_us"]
        result[f"ensemble_agent_x_one_member/{executor}"] = round(ensemble / one, 2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
