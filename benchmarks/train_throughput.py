"""Training throughput: slots collected per second, updates per second and seconds per
batch-32 update, for K = 1 and K = 32 parallel episodes, and, side by side in the same run,
updates on whole episodes (the paper's) against windows with burn-in (`--chunk-slots`,
`--burn-in-slots`: truncated backpropagation through time). Prints one JSON object.

    python benchmarks/train_throughput.py [--scenario scenarios/paper.yaml] [--hidden 128]
        [--chunk-slots 30] [--burn-in-slots 10] [--agent fc|entity] [--gu-head flat|per_uav]
        [--token-relations] [--input-coverage] [--uav-head flat|toward] [--input-forecast]
        [--input-uav-memory]

`--agent entity` measures the entity agent with the inputs it reads (GU memory, last move),
with its options as `marl.train` takes them (the shipped policy's: `--agent entity --gu-head
per_uav --token-relations --input-coverage --uav-head toward --input-forecast
--input-uav-memory --hidden 64`).
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from marl.config import TrainConfig
from marl.trainer import Trainer


def trainer_for(scenario: str, num_envs: int, hidden: int, **settings) -> Trainer:
    cfg = TrainConfig.flat(
        scenario=scenario,
        num_envs=num_envs,
        hidden=hidden,
        episodes=1,
        buffer_episodes=64,
        run_dir="/tmp/train_throughput",
        **settings,
    )
    return Trainer(cfg)


def collection(scenario: str, num_envs: int, hidden: int, **settings) -> float:
    """Slots collected per second by epsilon-greedy acting on K parallel episodes."""
    trainer = trainer_for(scenario, num_envs, hidden, **settings)
    trainer.collect()  # warm-up
    start = time.perf_counter()
    for _ in range(2):
        trainer.collect()
    return 2 * num_envs * trainer.scenario.horizon / (time.perf_counter() - start)


def updates(scenario: str, hidden: int, count: int, **settings) -> dict:
    """Seconds per batch-32 update, and the slots in the loss per second."""
    trainer = trainer_for(scenario, 32, hidden, **settings)
    trainer.collect()
    trainer.learner.train_step(trainer.sample())  # warm-up
    start = time.perf_counter()
    trained = 0.0
    for _ in range(count):
        batch = trainer.sample()
        trained += float(batch.trained.sum())
        trainer.learner.train_step(batch)
    seconds = (time.perf_counter() - start) / count
    return {
        "seconds_per_update_batch32": round(seconds, 4),
        "updates_per_s": round(1 / seconds, 2),
        "loss_slots_per_update": round(trained / count),
        "loss_slots_per_s": round(trained / count / seconds),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--hidden", type=int, default=128)
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument("--chunk-slots", type=int, default=30)
    parser.add_argument("--burn-in-slots", type=int, default=10)
    parser.add_argument("--agent", choices=("fc", "entity"), default="fc")
    parser.add_argument("--gu-head", choices=("flat", "per_uav"), default="flat")
    parser.add_argument("--token-relations", action="store_true")
    parser.add_argument("--input-coverage", action="store_true")
    parser.add_argument("--uav-head", choices=("flat", "toward"), default="flat")
    parser.add_argument("--input-forecast", action="store_true")
    parser.add_argument("--input-uav-memory", action="store_true")
    args = parser.parse_args()
    agent = {"agent": args.agent}
    if args.agent == "entity":
        agent.update(
            memory=True,
            last_action=True,
            gu_head=args.gu_head,
            token_relations=args.token_relations,
            coverage=args.input_coverage,
            uav_head=args.uav_head,
            forecast=args.input_forecast,
            uav_memory=args.input_uav_memory,
        )
    result: dict = {"threads": torch.get_num_threads(), "hidden": args.hidden, **agent}
    for k in (1, 32):
        rate = collection(args.scenario, k, args.hidden, **agent)
        result[f"collected_slots_per_s_K={k}"] = round(rate)
    whole = updates(args.scenario, args.hidden, args.updates, **agent)
    windows = updates(
        args.scenario,
        args.hidden,
        args.updates,
        chunk_slots=args.chunk_slots,
        burn_in_slots=args.burn_in_slots,
        **agent,
    )
    result["whole_episodes"] = whole
    result[f"windows_{args.chunk_slots}+{args.burn_in_slots}"] = windows
    result["updates_per_s_ratio"] = round(windows["updates_per_s"] / whole["updates_per_s"], 2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
