"""Training throughput of a recipe: slots collected per second for K = 1 and K = 32 parallel
episodes, and seconds per update of the recipe's batch, side by side for its own update (e.g.
windows with burn-in, `chunk_slots`) and for updates on whole episodes (the paper's). Prints
one JSON object.

    python benchmarks/train_throughput.py [--config configs/hc_qmix_tapc_paper.yaml]
        [--updates 10]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from marl.config import TrainConfig, flat_settings, load_recipe
from marl.trainer import Trainer


def trainer_for(recipe: dict, num_envs: int, **settings) -> Trainer:
    """A trainer of the recipe with K = num_envs, a small buffer, nothing written."""
    flat = flat_settings(recipe)
    flat.update(num_envs=num_envs, episodes=1, buffer_episodes=64, **settings)
    return Trainer(TrainConfig.flat(**{**flat, "run_dir": "/tmp/train_throughput"}))


def collection(recipe: dict, num_envs: int) -> float:
    """Slots collected per second by epsilon-greedy acting on K parallel episodes."""
    trainer = trainer_for(recipe, num_envs)
    trainer.collect()  # warm-up
    start = time.perf_counter()
    for _ in range(2):
        trainer.collect()
    return 2 * num_envs * trainer.scenario.horizon / (time.perf_counter() - start)


def updates(recipe: dict, count: int, **settings) -> dict:
    """Seconds per update of the recipe's batch, and the slots in the loss per second."""
    trainer = trainer_for(recipe, 32, **settings)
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
        "seconds_per_update": round(seconds, 4),
        "updates_per_s": round(1 / seconds, 2),
        "loss_slots_per_update": round(trained / count),
        "loss_slots_per_s": round(trained / count / seconds),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/hc_qmix_tapc_paper.yaml")
    parser.add_argument("--updates", type=int, default=10)
    args = parser.parse_args()
    recipe = load_recipe(args.config)
    result: dict = {"config": args.config}
    for k in (1, 32):
        result[f"collected_slots_per_s_K={k}"] = round(collection(recipe, k))
    own = updates(recipe, args.updates)
    whole = updates(recipe, args.updates, chunk_slots=0, burn_in_slots=0)
    result["recipe_updates"] = own
    result["whole_episode_updates"] = whole
    result["updates_per_s_ratio"] = round(own["updates_per_s"] / whole["updates_per_s"], 2)
    result["threads"] = torch.get_num_threads()  # the recipe's, once a trainer has set it
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
