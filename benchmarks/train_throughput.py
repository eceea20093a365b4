"""Training throughput: slots collected per second, updates per second and seconds per
batch-32 update, for K = 1 and K = 32 parallel episodes. Prints one JSON object.

    python benchmarks/train_throughput.py [--scenario scenarios/paper.yaml] [--hidden 128]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from marl.config import TrainConfig
from marl.trainer import Trainer


def measure(scenario: str, num_envs: int, hidden: int, updates: int) -> dict:
    cfg = TrainConfig.flat(
        scenario=scenario,
        num_envs=num_envs,
        hidden=hidden,
        episodes=1,
        buffer_episodes=64,
        run_dir="/tmp/train_throughput",
    )
    trainer = Trainer(cfg)
    start = time.perf_counter()
    collections = 0
    batch = cfg.learner.batch_episodes
    while trainer.buffer.size < batch or collections < 2:
        trainer.collect()
        collections += 1
    collect_s = time.perf_counter() - start
    slots = collections * num_envs * trainer.scenario.horizon
    trainer.learner.train_step(trainer.buffer.sample(batch, trainer.generator))
    start = time.perf_counter()
    for _ in range(updates):
        trainer.learner.train_step(trainer.buffer.sample(batch, trainer.generator))
    update_s = (time.perf_counter() - start) / updates
    return {
        "slots_collected_per_s": round(slots / collect_s),
        "seconds_per_update_batch32": round(update_s, 4),
        "updates_per_s": round(1 / update_s, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--hidden", type=int, default=128)
    parser.add_argument("--updates", type=int, default=5)
    args = parser.parse_args()
    result = {"threads": torch.get_num_threads(), "hidden": args.hidden}
    for k in (1, 32):
        result[f"K={k}"] = measure(args.scenario, k, args.hidden, args.updates)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
