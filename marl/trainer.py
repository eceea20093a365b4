"""The trainer behind `python -m marl.train` (Algorithm 1): collect episodes with
epsilon-greedy local policies on training layouts, learn from the episode buffer, score
snapshots on validation layouts, checkpoint and log into the run directory (`marl.run_dir`).
"""

from __future__ import annotations

import contextlib
import csv
import math
import random
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from env import Split, UplinkEnv, load_scenario
from env.scenario import to_dict
from marl.buffer import EpisodeBuffer, check_window
from marl.checkpoint import (
    CheckpointError,
    load_checkpoint,
    reading,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from marl.config import TrainConfig
from marl.inputs import AgentInputs, effective_inputs
from marl.learner import ValueDecompositionLearner, build_agents, build_mixer
from marl.maddpg import MADDPGLearner
from marl.policy import Team
from marl.rollout import run_episodes
from marl.run_dir import RunLock, check_fresh, check_resumable, truncate_log

# How often a run logged to a file (no progress bar) prints where it stands.
PROGRESS_SECONDS = 30.0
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


def build_learner(config: TrainConfig, env: UplinkEnv, inputs: AgentInputs):
    """The algorithm's learner: the value-decomposition family with its mixer, or MADDPG."""
    agents = build_agents(inputs, env.layout, config.learner)
    if config.run.algo == "maddpg":
        counts = {"uav": env.num_uavs, "user": env.num_user_agents}
        return MADDPGLearner(
            agents, inputs.state_dim, {k: counts[k] for k in agents}, config.learner
        )
    groups = [env.num_uavs, env.num_user_agents]
    mixer = build_mixer(config.run.algo, groups, inputs.state_dim, config.learner)
    return ValueDecompositionLearner(agents, mixer, config.learner)


def linear(start: float, end: float, slots: int, over: int) -> float:
    """A schedule by collected slots: from start to end linearly over `over` slots, then end."""
    frac = min(slots / max(over, 1), 1.0)
    return start + frac * (end - start)


class Trainer:
    """Collects episodes with epsilon-greedy local policies, learns from the episode buffer.

    `resume` continues the run in `config.run.run_dir` from its checkpoint; `overwrite`
    replaces a run there; `recipe` records where the settings came from (the recipe file and
    the flags over it), kept in every checkpoint."""

    def __init__(
        self,
        config: TrainConfig,
        resume: bool = False,
        overwrite: bool = False,
        recipe: dict[str, Any] | None = None,
    ) -> None:
        if resume and overwrite:
            raise ValueError("--resume and --overwrite: give one or the other")
        self.config, self.resume, self.overwrite = config, resume, overwrite
        self.recipe = dict(recipe or {})
        run, learn = config.run, config.learner
        if run.threads:
            torch.set_num_threads(run.threads)
        self.scenario = load_scenario(run.scenario)
        check_window(learn.chunk_slots, learn.burn_in_slots, self.scenario.horizon)
        random.seed(run.seed)
        np.random.seed(run.seed)
        torch.manual_seed(run.seed)
        self.env = UplinkEnv(self.scenario, run.num_envs, run.scheme, device=run.device)
        self.eval_env = UplinkEnv(self.scenario, run.eval_episodes, run.scheme, device=run.device)
        inputs = AgentInputs(self.env, effective_inputs(config))
        # Networks, mixer and optimizer are made where they run (no copy from the CPU after).
        with torch.device(run.device):
            self.learner = build_learner(config, self.env, inputs)
        self.team = Team(self.learner.agents, inputs.inputs)
        averaged = getattr(self.learner, "average_agents", None)  # MADDPG keeps none
        self.average_team = None if averaged is None else Team(averaged, inputs.inputs)
        layout = self.env.layout
        shapes = {"uav": (self.env.num_uavs, inputs.uav_dim, layout.num_uav_actions)}
        if self.env.num_user_agents:
            shapes["user"] = (self.env.num_user_agents, inputs.user_dim, layout.num_user_actions)
        self.buffer = EpisodeBuffer(
            learn.buffer_episodes, self.scenario.horizon, shapes, inputs.state_dim, run.device
        )
        # The run's training layouts: seeds seed * 2^32 + episode of the training stream.
        self.layout_base = run.seed * 2**32
        # Exploration and sampling draw on the run's device: on a GPU a stream of its own.
        self.generator = torch.Generator(device=run.device).manual_seed(run.seed)
        self.counters = {
            "episodes": 0,
            "slots": 0,
            "collections": 0,
            "last_target_episode": 0,
            "last_eval_episode": 0,
            "wall_s": 0.0,
        }
        self.evaluations: list[list[float]] = []  # [episodes, validation Gamma_f]
        self.stop_requested = False
        self.stopwatch = Stopwatch()

    # ----------------------------------------------------------------- schedule
    def epsilon(self, slots: int) -> float:
        learn = self.config.learner
        return linear(learn.epsilon_start, learn.epsilon_end, slots, learn.epsilon_anneal_slots)

    def learning_rate(self, slots: int) -> float:
        """The Adam step size after `slots` collected slots (--lr-anneal-slots > 0)."""
        learn = self.config.learner
        return linear(learn.lr, learn.lr_end, slots, learn.lr_anneal_slots)

    # ----------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        return {
            "config": self.config.to_dict(),
            "recipe": self.recipe,
            "scenario": to_dict(self.scenario),
            **self.learner.state_dict(),
            "counters": dict(self.counters),
            "evaluations": self.evaluations,
            "rng": rng_state(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, data: dict[str, Any]) -> None:
        missing = [k for k in ("counters", "evaluations", "rng", "generator") if k not in data]
        if missing:
            raise CheckpointError(f"checkpoint: cannot resume, it lacks {missing}")
        with reading("checkpoint: cannot resume"):
            self.learner.load_state_dict(data)
            set_rng_state(data["rng"])
            saved_on = torch.device(data["config"]["run"].get("device", "cpu"))
            if saved_on.type == self.generator.device.type:
                self.generator.set_state(data["generator"])
            else:
                # A resume on another kind of device cannot continue the saved stream (each
                # kind has its own generator): a new one, seeded by where the run stands.
                episodes = int(data["counters"]["episodes"])
                self.generator.manual_seed(self.config.run.seed * 2**32 + episodes)
        self.counters.update(data["counters"])
        self.evaluations = [list(e) for e in data["evaluations"]]

    @property
    def checkpoint_path(self) -> Path:
        return Path(self.config.run.run_dir) / "checkpoint.pt"

    def save(self) -> None:
        save_checkpoint(self.checkpoint_path, self.state_dict())

    # ----------------------------------------------------------------- steps
    def sample(self):
        """One update's batch: whole episodes, or windows with burn-in (`--chunk-slots`)."""
        learn = self.config.learner
        if learn.chunk_slots:
            return self.buffer.sample_windows(
                learn.batch_episodes, learn.chunk_slots, learn.burn_in_slots, self.generator
            )
        return self.buffer.sample(learn.batch_episodes, self.generator)

    def collect(self) -> float:
        """Play num_envs episodes, store them; returns their mean Gamma_f (Gbit)."""
        k = self.config.run.num_envs
        base_slots = self.counters["slots"]
        batch = run_episodes(
            self.env,
            self.team,
            seed=self.layout_base + self.counters["episodes"],
            split=Split.TRAIN,
            epsilon=lambda t: self.epsilon(base_slots + t * k),
            generator=self.generator,
        )
        self.buffer.add(batch)
        self.counters["collections"] += 1
        self.counters["episodes"] += k
        self.counters["slots"] += k * self.scenario.horizon
        return float(self.env.fairness_weighted.mean()) / 1e9

    def progress_line(self, wall: float, eps: float, last_eval: float) -> str:
        """Where the run stands, with an estimate of what is left (for logs without a bar)."""
        run, episodes = self.config.run, self.counters["episodes"]
        left = []
        if run.episodes:
            left.append(wall / max(episodes, 1) * max(run.episodes - episodes, 0))
        if run.minutes:
            left.append(max(run.minutes * 60 - wall, 0.0))
        eta = f", about {min(left) / 60:.1f} min left" if left else ""
        total = f"/{run.episodes:,}" if run.episodes else ""
        return (
            f"episode {episodes:,}{total}, {self.learner.updates:,} updates, epsilon {eps:.2f}, "
            f"last evaluation {last_eval:.1f} Gbit, {wall / 60:.1f} min{eta}"
        )

    @property
    def policy(self) -> Team:
        """The policy that is validated and shipped: the online team, or with
        --average-from-slots the averaged agents once they hold an update."""
        averaging = self.average_team is not None and self.learner.averaged
        return self.average_team if averaging else self.team

    def evaluate(self, team: Team | None = None) -> float:
        """Greedy distributed execution of the policy (or `team`) on the validation layouts;
        mean Gamma_f (Gbit)."""
        run_episodes(self.eval_env, team or self.policy, seed=0, split=Split.VALIDATION)
        return float(self.eval_env.fairness_weighted.mean()) / 1e9

    def finished(self, start: float) -> bool:
        run = self.config.run
        if self.stop_requested:
            return True
        if run.episodes is not None and self.counters["episodes"] >= run.episodes:
            return True
        elapsed = self.counters["wall_s"] + time.perf_counter() - start
        return run.minutes is not None and elapsed >= run.minutes * 60

    def run(self) -> dict[str, Any]:
        """Train until the budget is spent or a signal asks to stop; a summary."""
        run_dir = Path(self.config.run.run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        lock = RunLock(run_dir)
        try:
            return self._run(run_dir)
        finally:
            lock.release()

    def _resume(self, csv_path: Path) -> None:
        data = load_checkpoint(self.checkpoint_path)
        check_resumable(data, self.config, to_dict(self.scenario))
        self.load_state_dict(data)
        # The recipe the run began with, and the flags of each resume since.
        begun = dict(data.get("recipe", {}))
        resumes = [*begun.get("resumes", []), self.recipe.get("flags", [])]
        self.recipe = {**begun, "resumes": resumes}
        dropped = truncate_log(csv_path, self.counters["episodes"])
        print(
            f"resumed {self.checkpoint_path} at episode {self.counters['episodes']:,} "
            f"({self.learner.updates:,} updates); "
            + (f"dropped {dropped} log rows written after that checkpoint; " if dropped else "")
            + "the replay buffer is not checkpointed: updates start again once it holds "
            f"{self.config.learner.batch_episodes} episodes",
            file=sys.stderr,
            flush=True,
        )

    # ----------------------------------------------------------------- the run loop
    def learn(self) -> dict[str, float]:
        """The updates after one collection (none until the buffer holds a batch), at the
        scheduled learning rate, each added to the weight average once it has begun."""
        learn = self.config.learner
        info = {"loss": math.nan}
        if self.buffer.size < learn.batch_episodes:
            return info
        if learn.lr_anneal_slots:
            self.learner.set_learning_rate(self.learning_rate(self.counters["slots"]))
        averaging = learn.average_from_slots and self.counters["slots"] >= learn.average_from_slots
        for _ in range(learn.updates_per_collection):
            with self.stopwatch("sample"):
                batch = self.sample()
            with self.stopwatch("update"):
                info = self.learner.train_step(batch)
            if averaging:
                with self.stopwatch("average"):
                    self.learner.add_to_average()
        return info

    def follow_targets(self) -> None:
        """Copy the online networks to the targets every --target-update-episodes."""
        episodes = self.counters["episodes"]
        if (
            episodes - self.counters["last_target_episode"]
            >= self.config.learner.target_update_episodes
        ):
            self.learner.update_targets()
            self.counters["last_target_episode"] = episodes

    def validate(self, start: float, run_dir: Path) -> float | None:
        """Every --eval-every-episodes and at the end: the policy's validation score (Gbit),
        recorded, with `best.pt` rewritten when it is the best so far; else None."""
        episodes = self.counters["episodes"]
        due = episodes - self.counters["last_eval_episode"] >= self.config.run.eval_every_episodes
        if not (due or self.finished(start)):
            return None
        score = self.evaluate()
        best = max((e[1] for e in self.evaluations), default=-math.inf)
        self.evaluations.append([episodes, score])
        self.counters["last_eval_episode"] = episodes
        if score > best:
            # Snapshots of one run swing by several Gbit: keep the best validated one.
            save_checkpoint(run_dir / "best.pt", self.state_dict())
        return score

    def _run(self, run_dir: Path) -> dict[str, Any]:
        run = self.config.run
        check_fresh(run_dir, self.resume, self.overwrite)
        csv_path = run_dir / "metrics.csv"
        if self.resume:
            self._resume(csv_path)
        elif self.overwrite:
            shutil.rmtree(run_dir / "tb", ignore_errors=True)
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"))
        log = RunLog(csv_path, append=self.resume)
        previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def request_stop(signum, frame):
            self.stop_requested = True

        for s in previous:
            signal.signal(s, request_stop)
        start = time.perf_counter()
        last_save = last_line = start
        bar = tqdm(total=run.episodes, initial=self.counters["episodes"], unit="ep", disable=None)
        last_eval = self.evaluations[-1][1] if self.evaluations else math.nan
        try:
            while not self.finished(start):
                with self.stopwatch("collect"):
                    train_value = self.collect()
                info = self.learn()
                self.follow_targets()
                with self.stopwatch("validate"):
                    score = self.validate(start, run_dir)
                episodes = self.counters["episodes"]
                if score is not None:
                    last_eval = score
                    writer.add_scalar("charts/eval_gamma_f_gbit", score, episodes)
                wall = self.counters["wall_s"] + time.perf_counter() - start
                eps = self.epsilon(self.counters["slots"])
                writer.add_scalar("charts/train_gamma_f_gbit", train_value, episodes)
                writer.add_scalar("charts/epsilon", eps, episodes)
                if not math.isnan(info["loss"]):
                    writer.add_scalar("losses/td_loss", info["loss"], episodes)
                    writer.add_scalar("losses/grad_norm", info["grad_norm"], episodes)
                    writer.add_scalar("losses/q_taken_mean", info["q_taken_mean"], episodes)
                log.write(
                    {
                        "episodes": episodes,
                        "slots": self.counters["slots"],
                        "updates": self.learner.updates,
                        "epsilon": round(eps, 4),
                        "loss": info["loss"],
                        "train_gamma_f_gbit": round(train_value, 4),
                        "eval_gamma_f_gbit": "" if score is None else round(score, 4),
                        "wall_s": round(wall, 2),
                    }
                )
                bar.update(run.num_envs)
                bar.set_postfix(
                    eps=f"{eps:.2f}", eval=f"{last_eval:.1f}", train=f"{train_value:.1f}"
                )
                now = time.perf_counter()
                if bar.disable and now - last_line >= PROGRESS_SECONDS:
                    # Logged to a file or a pipe: a plain line instead of the bar.
                    last_line = now
                    print(self.progress_line(wall, eps, last_eval), file=sys.stderr, flush=True)
                first = self.counters["collections"] == 1
                if first or score is not None or now - last_save >= run.checkpoint_minutes * 60:
                    self.counters["wall_s"] += now - start
                    start = last_save = now
                    self.save()
        finally:
            self.counters["wall_s"] += time.perf_counter() - start
            self.save()
            bar.close()
            writer.close()
            log.close()
            for s, handler in previous.items():
                signal.signal(s, handler)
        return {
            "episodes": self.counters["episodes"],
            "updates": self.learner.updates,
            "wall_s": self.counters["wall_s"],
            "eval_gamma_f_gbit": last_eval,
            "interrupted": self.stop_requested,
        }


class Stopwatch:
    """Wall seconds spent in each part of the training loop (collect, sample, update, average,
    validate); what is left of a run's time is logging and checkpoints."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, part: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[part] = self.seconds.get(part, 0.0) + time.perf_counter() - start


class RunLog:
    """metrics.csv, one row per collection, flushed as it goes. A resumed run appends under
    the columns the log was begun with."""

    def __init__(self, path: Path, append: bool) -> None:
        fields = CSV_FIELDS
        if append and path.exists():
            with open(path, newline="") as f:
                fields = tuple(next(csv.reader(f), CSV_FIELDS))
        new = not (append and path.exists())
        self.file = open(path, "w" if new else "a", newline="")
        self.writer = csv.DictWriter(self.file, fields, restval="", extrasaction="ignore")
        if new:
            self.writer.writeheader()

    def write(self, row: dict[str, Any]) -> None:
        self.writer.writerow(row)
        self.file.flush()

    def close(self) -> None:
        self.file.close()
