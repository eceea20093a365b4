"""Training throughput of a recipe: slots collected per second for K = 1 and K = 32 parallel
episodes, seconds per update of the recipe's batch, side by side for its own update (e.g.
windows with burn-in, `chunk_slots`) and for updates on whole episodes (the paper's), and
where a training second goes: the recipe trained for `--seconds` with the trainer's own
stopwatch (collect, sample, update, average, validate; the rest is logging and checkpoints),
with `--num-envs K` beside it when given (updates per collection scaled to keep the
recipe's updates per episode), and with `--compile` the update with the agents through
`torch.compile` beside it. Prints one JSON object.

    python benchmarks/train_throughput.py [--config configs/hc_qmix_tapc_paper.yaml]
        [--updates 10] [--seconds 180] [--num-envs 32] [--device cpu] [--compile]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch

from marl.config import TrainConfig, flat_settings, load_recipe
from marl.trainer import Trainer


def trainer_for(recipe: dict, num_envs: int, **settings) -> Trainer:
    """A trainer of the recipe with K = num_envs, a small buffer, nothing written."""
    flat = flat_settings(recipe)
    flat.update(num_envs=num_envs, episodes=1, buffer_episodes=64, **settings)
    return Trainer(TrainConfig.flat(**{**flat, "run_dir": "/tmp/train_throughput"}))


def collection(recipe: dict, num_envs: int, **settings) -> float:
    """Slots collected per second by epsilon-greedy acting on K parallel episodes."""
    trainer = trainer_for(recipe, num_envs, **settings)
    trainer.collect()  # warm-up
    start = time.perf_counter()
    for _ in range(2):
        trainer.collect()
    return 2 * num_envs * trainer.scenario.horizon / (time.perf_counter() - start)


def updates(recipe: dict, count: int, compiled: bool = False, **settings) -> dict:
    """Seconds per update of the recipe's batch, and the slots in the loss per second; with
    `compiled`, the online and target agents' forward through `torch.compile`, and the
    seconds its first update took (the compilation, `compile_s`)."""
    trainer = trainer_for(recipe, 32, **settings)
    trainer.collect()
    out = {}
    if compiled:
        for agents in (trainer.learner.agents, trainer.learner.target_agents):
            for net in agents.values():
                net.forward = torch.compile(net.forward, dynamic=False)
        start = time.perf_counter()
        trainer.learner.train_step(trainer.sample())
        out["compile_s"] = round(time.perf_counter() - start, 1)
    trainer.learner.train_step(trainer.sample())  # warm-up
    start = time.perf_counter()
    trained = 0.0
    for _ in range(count):
        batch = trainer.sample()
        trained += float(batch.trained.sum())
        trainer.learner.train_step(batch)
    seconds = (time.perf_counter() - start) / count
    return out | {
        "seconds_per_update": round(seconds, 4),
        "updates_per_s": round(1 / seconds, 2),
        "loss_slots_per_update": round(trained / count),
        "loss_slots_per_s": round(trained / count / seconds),
    }


def breakdown(recipe: dict, seconds: float, **settings) -> dict:
    """The recipe trained for `seconds` of wall time: where the time went, and its rates."""
    flat = flat_settings(recipe)
    flat.update(minutes=seconds / 60, episodes=None, **settings)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(TrainConfig.flat(**{**flat, "run_dir": run_dir}))
        summary = trainer.run()
    wall = summary["wall_s"]
    parts = dict(trainer.stopwatch.seconds)
    parts["logging_checkpoints_targets"] = wall - sum(parts.values())
    return {
        "num_envs": trainer.config.run.num_envs,
        "updates_per_collection": trainer.config.learner.updates_per_collection,
        "wall_s": round(wall, 1),
        "share": {k: round(v / wall, 3) for k, v in parts.items()},
        "collected_slots_per_s": round(trainer.counters["slots"] / wall),
        "updates_per_s": round(summary["updates"] / wall, 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/hc_qmix_tapc_paper.yaml")
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=180.0, help="0: no breakdown")
    parser.add_argument("--num-envs", type=int, help="a second breakdown with K episodes")
    parser.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:N")
    parser.add_argument(
        "--compile", action="store_true", help="also the update with torch.compile'd agents"
    )
    args = parser.parse_args()
    recipe = load_recipe(args.config)
    result: dict = {"config": args.config, "device": args.device}
    if args.seconds > 0:
        result["breakdown"] = [breakdown(recipe, args.seconds, device=args.device)]
        if args.num_envs:
            own = result["breakdown"][0]
            scale = args.num_envs / own["num_envs"]
            per = max(1, round(own["updates_per_collection"] * scale))
            result["breakdown"].append(
                breakdown(
                    recipe,
                    args.seconds,
                    device=args.device,
                    num_envs=args.num_envs,
                    updates_per_collection=per,
                )
            )
    for k in (1, 32):
        result[f"collected_slots_per_s_K={k}"] = round(collection(recipe, k, device=args.device))
    own = updates(recipe, args.updates, device=args.device)
    whole = updates(recipe, args.updates, chunk_slots=0, burn_in_slots=0, device=args.device)
    result["recipe_updates"] = own
    result["whole_episode_updates"] = whole
    result["updates_per_s_ratio"] = round(own["updates_per_s"] / whole["updates_per_s"], 2)
    if args.compile:
        fused = updates(recipe, args.updates, compiled=True, device=args.device)
        result["compiled_recipe_updates"] = fused
        ratio = own["seconds_per_update"] / fused["seconds_per_update"]
        result["compiled_speedup"] = round(ratio, 2)
    result["threads"] = torch.get_num_threads()  # the recipe's, once a trainer has set it
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
