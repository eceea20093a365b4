"""Centralized training (Algorithm 1): `python -m marl.train --scenario scenarios/paper.yaml
--algo hc_qmix --scheme tapc [--episodes N | --minutes M] [--num-envs K] [--seed S]
[--run-dir runs/NAME] [--resume] [--device cpu|cuda]` and every field of `TrainConfig`.

Writes `checkpoint.pt` (atomically, every few minutes, at the end and on SIGINT/SIGTERM),
TensorBoard scalars (`charts/`, `losses/`) and `metrics.csv` into the run directory.
The replay buffer is not checkpointed: a resumed run refills it before updating again.
With `--demo-episodes N` the run first plays N episodes of `marl.teacher`'s local greedy
policy into a second buffer that it keeps throughout (replayed the same on resume), optionally
pretrains on them alone, then fills `--demo-batch` episodes of every batch from it and adds
DQfD's margin loss on them; `--demo-relabel` puts the teacher's labels on the agents' own
episodes as well (DAgger) and `--demo-anneal-episodes` fades the margin loss out.
"""

from __future__ import annotations

import argparse
import ast
import csv
import dataclasses
import inspect
import math
import random
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from env import UplinkEnv, load_scenario
from env.cli import ArgumentParser, run_cli
from env.scenario import to_dict
from marl.buffer import EpisodeBuffer
from marl.checkpoint import (
    CheckpointError,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from marl.config import TrainConfig
from marl.learner import ValueDecompositionLearner, build_agents, build_mixer
from marl.maddpg import MADDPGLearner
from marl.rollout import EVAL_SEED, Team, make_env, run_episodes
from marl.teacher import LocalGreedyTeacher

CSV_FIELDS = (
    "episodes",
    "slots",
    "updates",
    "epsilon",
    "loss",
    "train_gamma_f_gbit",
    "eval_gamma_f_gbit",
    "wall_s",
)


def build_learner(config: TrainConfig, env: UplinkEnv):
    """The algorithm's learner: the value-decomposition family with its mixer, or MADDPG."""
    agents = build_agents(env, config)
    if config.algo == "maddpg":
        counts = {"uav": env.num_uavs, "user": env.num_user_agents}
        return MADDPGLearner(agents, env.state_dim, {k: counts[k] for k in agents}, config)
    groups = [env.num_uavs, env.num_user_agents]
    mixer = build_mixer(config.algo, groups, env.state_dim, config)
    return ValueDecompositionLearner(agents, mixer, config)


class Trainer:
    """Collects episodes with epsilon-greedy local policies, learns from the episode buffer."""

    def __init__(self, config: TrainConfig) -> None:
        self.config = config
        if config.threads:
            torch.set_num_threads(config.threads)
        self.scenario = load_scenario(config.scenario)
        random.seed(config.seed)
        np.random.seed(config.seed % 2**32)
        torch.manual_seed(config.seed)
        self.env = make_env(config, self.scenario, config.num_envs)
        self.eval_env = make_env(config, self.scenario, config.eval_episodes)
        self.learner = build_learner(config, self.env)
        self.team = Team(self.learner.agents)
        shapes = {"uav": (self.env.num_uavs, self.env.uav_obs_dim, self.env.layout.num_uav_actions)}
        if self.env.num_user_agents:
            shapes["user"] = (
                self.env.num_user_agents,
                self.env.user_obs_dim,
                self.env.layout.num_user_actions,
            )
        horizon, labels = self.scenario.horizon, config.demo_relabel
        self.buffer = EpisodeBuffer(
            config.buffer_episodes, horizon, shapes, self.env.state_dim, expert=labels
        )
        self.teacher = LocalGreedyTeacher(self.env) if config.demo_episodes else None
        # Episodes of each batch from the agents' own buffer (the rest are demonstrations).
        self.own_batch = config.batch_episodes - (config.demo_batch if config.demo_episodes else 0)
        self.demos = (
            EpisodeBuffer(config.demo_episodes, horizon, shapes, self.env.state_dim, labels)
            if config.demo_episodes
            else None
        )
        self.generator = torch.Generator().manual_seed(config.seed)
        self.counters = {
            "episodes": 0,
            "slots": 0,
            "collections": 0,
            "last_target_episode": 0,
            "last_eval_episode": 0,
            "wall_s": 0.0,
        }
        self.evaluations: list[list[float]] = []  # [episodes, eval Gamma_f]
        self.stop_requested = False

    # ----------------------------------------------------------------- schedule
    def epsilon(self, slots: int) -> float:
        cfg = self.config
        frac = min(slots / max(cfg.epsilon_anneal_slots, 1), 1.0)
        return cfg.epsilon_start + frac * (cfg.epsilon_end - cfg.epsilon_start)

    # ----------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        return {
            "config": self.config.to_dict(),
            "scenario": to_dict(self.scenario),
            **self.learner.state_dict(),
            "counters": dict(self.counters),
            "evaluations": self.evaluations,
            "rng": rng_state(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, data: dict[str, Any]) -> None:
        try:
            self.learner.load_state_dict(data)
        except (KeyError, RuntimeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint does not match these settings: {exc}") from None
        self.counters.update(data["counters"])
        self.evaluations = [list(e) for e in data["evaluations"]]
        set_rng_state(data["rng"])
        self.generator.set_state(data["generator"])

    @property
    def checkpoint_path(self) -> Path:
        return Path(self.config.run_dir) / "checkpoint.pt"

    def save(self) -> None:
        save_checkpoint(self.checkpoint_path, self.state_dict())

    # ----------------------------------------------------------------- steps
    def collect(self) -> float:
        """Play num_envs episodes, store them; returns their mean Gamma_f (Gbit)."""
        k = self.config.num_envs
        base_slots = self.counters["slots"]
        seed = self.config.seed * 10**9 + self.counters["collections"]
        batch = run_episodes(
            self.env,
            self.team,
            seed=seed,
            epsilon=lambda t: self.epsilon(base_slots + t * k),
            generator=self.generator,
        )
        if self.config.demo_relabel:
            batch.expert = self.teacher.label(batch)
        self.buffer.add(batch)
        self.counters["collections"] += 1
        self.counters["episodes"] += k
        self.counters["slots"] += k * self.scenario.horizon
        return float(self.env.fairness_weighted.mean()) / 1e9

    def collect_demonstrations(self) -> float:
        """Fill the demonstration buffer with teacher episodes; returns their mean Gamma_f.

        Their layouts come from a seed range that training's collections never reach
        (collection c uses seed * 1e9 + c), so they are replayed identically on resume."""
        cfg, values = self.config, []
        for i in range(math.ceil(cfg.demo_episodes / cfg.num_envs)):
            batch = run_episodes(self.env, self.teacher, seed=cfg.seed * 10**9 + 5 * 10**8 + i)
            batch.expert = batch.actions if cfg.demo_relabel else None
            self.demos.add(batch)
            values.append(float(self.env.fairness_weighted.mean()) / 1e9)
        return float(np.mean(values))

    def sample(self) -> tuple[Any, int]:
        """A training batch and how many of its first episodes carry the teacher's labels:
        the demonstrations, and with `demo_relabel` the agents' own episodes too."""
        cfg = self.config
        if self.demos is None:
            return self.buffer.sample(cfg.batch_episodes, self.generator), 0
        own = self.buffer.sample(self.own_batch, self.generator)
        demos = self.demos.sample(cfg.demo_batch, self.generator)
        labelled = cfg.batch_episodes if cfg.demo_relabel else cfg.demo_batch
        return type(own).cat([demos, own]), labelled

    def demo_weight(self) -> float:
        """The demonstration loss weight now: constant, or annealed to 0 over episodes."""
        cfg = self.config
        if not cfg.demo_anneal_episodes:
            return cfg.demo_weight
        return cfg.demo_weight * max(
            0.0, 1.0 - self.counters["episodes"] / cfg.demo_anneal_episodes
        )

    @property
    def updates_per_target_copy(self) -> int:
        """The main loop's cadence of target copies, counted in updates."""
        cfg = self.config
        copies = cfg.target_update_episodes / cfg.num_envs
        return max(1, round(copies * cfg.updates_per_collection))

    def pretrain(self, log, writer) -> None:
        """Updates on the demonstrations alone (DQfD's pre-training phase)."""
        cfg = self.config
        for i in tqdm(range(cfg.demo_pretrain_updates), desc="pretrain", disable=None):
            batch = self.demos.sample(cfg.batch_episodes, self.generator)
            info = self.learner.train_step(batch.to(cfg.device), demo_rows=cfg.batch_episodes)
            if (i + 1) % self.updates_per_target_copy == 0:
                self.learner.update_targets()
            if (i + 1) % 50 == 0 or i + 1 == cfg.demo_pretrain_updates:
                writer.add_scalar("losses/demo_agreement", info["demo_agreement"], i + 1)
                log.writerow({"episodes": 0, "slots": 0, "updates": i + 1, "loss": info["loss"]})
        self.learner.update_targets()

    def evaluate(self) -> float:
        """Greedy distributed execution on the fixed evaluation seeds; mean Gamma_f (Gbit)."""
        run_episodes(self.eval_env, self.team, seed=EVAL_SEED)
        return float(self.eval_env.fairness_weighted.mean()) / 1e9

    def finished(self, start: float) -> bool:
        cfg = self.config
        if self.stop_requested:
            return True
        if cfg.episodes is not None and self.counters["episodes"] >= cfg.episodes:
            return True
        elapsed = self.counters["wall_s"] + time.perf_counter() - start
        return cfg.minutes is not None and elapsed >= cfg.minutes * 60

    def run(self) -> dict[str, Any]:
        cfg = self.config
        run_dir = Path(cfg.run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        if cfg.resume:
            self.load_state_dict(load_checkpoint(self.checkpoint_path))
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"))
        csv_path = run_dir / "metrics.csv"
        new_csv = not csv_path.exists() or not cfg.resume
        csv_file = open(csv_path, "w" if new_csv else "a", newline="")
        log = csv.DictWriter(csv_file, CSV_FIELDS)
        if new_csv:
            log.writeheader()
        previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def request_stop(signum, frame):
            self.stop_requested = True

        for s in previous:
            signal.signal(s, request_stop)
        start = time.perf_counter()
        last_save = start
        bar = tqdm(total=cfg.episodes, initial=self.counters["episodes"], unit="ep", disable=None)
        last_eval = self.evaluations[-1][1] if self.evaluations else math.nan
        try:
            if self.demos is not None:
                demo_value = self.collect_demonstrations()
                bar.write(f"{self.demos.size} demonstrations, mean {demo_value:.1f} Gbit")
                if self.learner.updates == 0 and cfg.demo_pretrain_updates:
                    self.pretrain(log, writer)
                    last_eval = self.evaluate()
                    self.evaluations.append([0, last_eval])
                    writer.add_scalar("charts/eval_gamma_f_gbit", last_eval, 0)
                    log.writerow({"episodes": 0, "eval_gamma_f_gbit": round(last_eval, 4)})
                    bar.write(f"after pretraining: evaluation {last_eval:.1f} Gbit")
            while not self.finished(start):
                train_value = self.collect()
                info = {"loss": math.nan}
                if self.buffer.size >= self.own_batch:
                    for _ in range(cfg.updates_per_collection):
                        batch, demo_rows = self.sample()
                        batch = batch.to(cfg.device)
                        # MADDPG (never given demonstrations) takes the batch alone.
                        step = self.learner.train_step
                        if demo_rows:
                            info = step(batch, demo_rows, self.demo_weight())
                        else:
                            info = step(batch)
                episodes = self.counters["episodes"]
                if episodes - self.counters["last_target_episode"] >= cfg.target_update_episodes:
                    self.learner.update_targets()
                    self.counters["last_target_episode"] = episodes
                evaluated = episodes - self.counters["last_eval_episode"] >= cfg.eval_every_episodes
                evaluated = evaluated or self.finished(start)
                if evaluated:
                    last_eval = self.evaluate()
                    self.evaluations.append([episodes, last_eval])
                    self.counters["last_eval_episode"] = episodes
                    writer.add_scalar("charts/eval_gamma_f_gbit", last_eval, episodes)
                wall = self.counters["wall_s"] + time.perf_counter() - start
                eps = self.epsilon(self.counters["slots"])
                writer.add_scalar("charts/train_gamma_f_gbit", train_value, episodes)
                writer.add_scalar("charts/epsilon", eps, episodes)
                if not math.isnan(info["loss"]):
                    writer.add_scalar("losses/td_loss", info["loss"], episodes)
                    writer.add_scalar("losses/grad_norm", info["grad_norm"], episodes)
                    writer.add_scalar("losses/q_taken_mean", info["q_taken_mean"], episodes)
                    if "demo_agreement" in info:
                        writer.add_scalar("losses/demo_agreement", info["demo_agreement"], episodes)
                        writer.add_scalar("charts/demo_weight", self.demo_weight(), episodes)
                log.writerow(
                    {
                        "episodes": episodes,
                        "slots": self.counters["slots"],
                        "updates": self.learner.updates,
                        "epsilon": round(eps, 4),
                        "loss": info["loss"],
                        "train_gamma_f_gbit": round(train_value, 4),
                        "eval_gamma_f_gbit": round(last_eval, 4) if evaluated else "",
                        "wall_s": round(wall, 2),
                    }
                )
                csv_file.flush()
                bar.update(cfg.num_envs)
                bar.set_postfix(
                    eps=f"{eps:.2f}", eval=f"{last_eval:.1f}", train=f"{train_value:.1f}"
                )
                if time.perf_counter() - last_save >= cfg.checkpoint_minutes * 60:
                    self.counters["wall_s"] += time.perf_counter() - start
                    start = last_save = time.perf_counter()
                    self.save()
        finally:
            self.counters["wall_s"] += time.perf_counter() - start
            self.save()
            bar.close()
            writer.close()
            csv_file.close()
            for s, handler in previous.items():
                signal.signal(s, handler)
        return {
            "episodes": self.counters["episodes"],
            "updates": self.learner.updates,
            "wall_s": self.counters["wall_s"],
            "eval_gamma_f_gbit": last_eval,
            "interrupted": self.stop_requested,
        }


def _field_help() -> dict[str, str]:
    """The docstring under each TrainConfig field, for --help."""
    tree = ast.parse(inspect.getsource(TrainConfig))
    body = tree.body[0].body
    out = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr):
            if isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
                out[node.target.id] = nxt.value.value
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="python -m marl.train", description=__doc__.split("\n\n")[0])
    helps = _field_help()
    for field in dataclasses.fields(TrainConfig):
        flag = "--" + field.name.replace("_", "-")
        default = field.default
        if isinstance(default, bool):
            parser.add_argument(
                flag,
                action=argparse.BooleanOptionalAction,
                default=default,
                help=helps.get(field.name),
            )
            continue
        kind = {"episodes": int, "minutes": float}.get(field.name, type(default))
        parser.add_argument(flag, type=kind, default=default, help=helps.get(field.name))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    config = TrainConfig(**vars(args))
    if config.episodes is None and config.minutes is None:
        raise ValueError("give a budget: --episodes N or --minutes M")
    if config.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device: {config.device!r} requested but CUDA is not available")
    summary = Trainer(config).run()
    print(
        ("interrupted: " if summary["interrupted"] else "")
        + f"trained {summary['episodes']} episodes, {summary['updates']} updates in "
        f"{summary['wall_s']:.0f} s; last evaluation {summary['eval_gamma_f_gbit']:.2f} Gbit; "
        f"checkpoint {Path(config.run_dir) / 'checkpoint.pt'}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
