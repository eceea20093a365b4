"""Policy distillation: one network per agent type that acts like a seed ensemble.

    python -m marl.distill --teacher E.pt --student S.pt --out D.pt [--rounds R]
        [--episodes N] [--updates U] [--temperature TAU] [--overwrite]

A seed ensemble (`marl.ensemble`) decides better than any of its members but carries K
networks and K GRU states on every agent. Distillation (Rusu et al. 2016, "Policy
distillation"; DAgger, Ross et al. 2011, for the data) trains one local Q-network per type
to give the teacher's choices: per agent and slot, the loss is the KL divergence between the
teacher's and the student's softmax over the available actions of Q / TAU
(`distillation_loss`). The first round plays the teacher on training layouts; every later
round plays the student (epsilon-greedy) and asks the teacher what it would have done there,
so the student learns on the states it reaches itself. Every round ends with the student scored on
the validation layouts; the best-scoring student is written. The student starts from the
weights another checkpoint deploys (the shipped policy, say) and keeps its settings; the
mixer is that checkpoint's and is not trained (execution never uses it). Nothing the agents
see changes: the student is an ordinary checkpoint that `marl.evaluate` and the comparison
play, deciding as fast as one training's policy.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cli import ArgumentParser, add_fields, csv_text, run_cli, write_atomic
from marl.config import at_least_one, flag_name

# torch-backed modules are imported where they are used, so that --help answers at once.


@dataclasses.dataclass
class DistillConfig:
    """The settings of `python -m marl.distill` (policy distillation)."""

    teacher: str
    """the policy to imitate: an ensemble of marl.ensemble (or any policy checkpoint)"""
    student: str
    """the checkpoint the student starts from: its settings, weights and mixer"""
    out: str
    """where the distilled checkpoint goes"""
    rounds: int = 10
    """rounds of data collection, each followed by `updates` updates and a validation"""
    episodes: int = 256
    """training episodes played per round (the first round's by the teacher, later ones' by
    the student)"""
    updates: int = 200
    """student updates per round, each on `batch_episodes` whole stored episodes"""
    batch_episodes: int = 16
    """episodes in one update (whole episodes: the GRU runs from each one's start)"""
    buffer_episodes: int = 2000
    """the most recent episodes kept for training (older rounds' episodes drop out)"""
    temperature: float = 0.01
    """TAU of the softmax over Q / TAU: about the teacher's median gap between its best and
    second-best Q-value (0.009 for GUs, 0.024 for UAVs in the shipped ensemble)"""
    lr: float = 1e-4
    """Adam learning rate"""
    grad_clip: float = 10.0
    """the gradient's largest norm"""
    epsilon: float = 0.05
    """exploration of the student's rounds (states just off its own path)"""
    num_envs: int = 32
    """episodes collected at once"""
    validation_episodes: int = 100
    """validation layouts (seeds 0.. of the validation stream) scored after every round"""
    seed: int = 0
    """seeds torch and the stream of training layouts (seed x 2^32 + episode)"""
    threads: int = 0
    """torch CPU threads (0 = torch's default)"""
    overwrite: bool = False
    """replace --out if it exists"""

    def validate(self) -> None:
        counts = ("rounds", "episodes", "updates", "batch_episodes", "num_envs")
        at_least_one(self, (*counts, "validation_episodes"))
        if self.buffer_episodes < self.batch_episodes:
            raise ValueError(
                f"--buffer-episodes: must be >= --batch-episodes ({self.batch_episodes}), "
                f"got {self.buffer_episodes}"
            )
        for name in ("temperature", "lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{flag_name(name)}: must be > 0, got {getattr(self, name)}")
        if not 0 <= self.epsilon <= 1:
            raise ValueError(f"--epsilon: must be in [0, 1], got {self.epsilon}")
        if not 0 <= self.seed < 2**31:
            raise ValueError(f"--seed: must be in [0, 2^31), got {self.seed}")
        if os.path.exists(self.out) and not self.overwrite:
            raise ValueError(f"--out: {self.out} exists (pass --overwrite to replace it)")


def distillation_loss(student_q, teacher_q, avail, temperature: float):
    """KL(softmax(teacher Q / TAU) || softmax(student Q / TAU)) over each agent's available
    actions, averaged over agents and slots (Rusu et al. 2016, eq. (3)); q [..., A], avail
    [..., A] boolean."""
    import torch

    def log_policy(q):
        return torch.log_softmax(q.masked_fill(~avail, -torch.inf) / temperature, -1)

    teacher, student = log_policy(teacher_q), log_policy(student_q)
    # Unavailable actions have probability 0 under both; their terms are 0, not nan.
    kl = torch.where(avail, teacher.exp() * (teacher - student), torch.zeros_like(teacher))
    return kl.sum(-1).mean()


def chose_alike(student_q, teacher_q, avail):
    """Per decision, whether the student's greedy action is the teacher's; q [..., A]."""
    from marl.policy import greedy

    return greedy(student_q, avail) == greedy(teacher_q, avail)


def team_q_values(team, obs):
    """The Q-values a team acts on [B, L, N, A] per type over whole sequences obs [B, L, N, D]:
    the members' mean for an ensemble (`marl.policy.EnsembleTeam`)."""
    import torch

    from marl.learner import agent_q_values
    from marl.policy import member_input, members_of

    qs = [
        agent_q_values(member, {k: member_input(x, read[k]) for k, x in obs.items()})
        for member, read in zip(*members_of(team), strict=True)
    ]
    return {k: torch.stack([q[k] for q in qs]).mean(0) for k in team.kinds}


class Distiller:
    """The teacher, the student and its optimizer, the stored episodes with the teacher's
    Q-values on them."""

    def __init__(self, config: DistillConfig) -> None:
        import torch

        from marl.checkpoint import check_alike, load_checkpoint, observes_and_acts, reading
        from marl.execution import load_policy, policy_from
        from marl.policy import Team

        config.validate()
        self.config = config
        self.teacher = load_policy(config.teacher)
        data = load_checkpoint(config.student)
        if "members" in data:
            raise ValueError(f"--student: {config.student} is an ensemble; give one training")
        student = policy_from(data, config.student)
        mine = observes_and_acts(student.config, student.trained_on)
        if mine["algo"] == "maddpg":
            raise ValueError(f"--student: {config.student}: MADDPG's actors have no Q-values")
        # How the teacher observes and acts (for an ensemble, every input any member takes).
        teacher = observes_and_acts(self.teacher.config, self.teacher.trained_on)
        why = "the student must observe and act as its teacher"
        check_alike(teacher, mine, (config.teacher, config.student), why)
        with reading(f"{config.student}: not a usable policy checkpoint"):
            self.mixer = data["mixer"]  # kept as it is: execution never uses it
        self.agents = student.team.agents.train()
        self.student = Team(self.agents, student.team.inputs)
        self.config_dict, self.scenario_dict = data["config"], data["scenario"]
        self.scenario = student.trained_on
        self.train_env = student.make_env(self.scenario, config.num_envs)
        self.val_env = student.make_env(self.scenario, config.validation_episodes)
        self.optimizer = torch.optim.Adam(self.agents.parameters(), lr=config.lr)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.layout_base = config.seed * 2**32
        self.episodes_played = 0
        self.stored: dict[str, dict[str, Any]] = {}  # obs, avail, teacher Q [E, T, N, .]

    def collect(self, actor, epsilon: float) -> float:
        """Play `episodes` training episodes with `actor`, store them with the teacher's
        Q-values; their mean Gamma_f (Gbit)."""
        import torch

        from env import Split
        from marl.rollout import run_episodes

        scores = []
        for _ in range(-(-self.config.episodes // self.config.num_envs)):
            batch = run_episodes(
                self.train_env,
                actor,
                seed=self.layout_base + self.episodes_played,
                split=Split.TRAIN,
                epsilon=lambda t: epsilon,
                generator=self.generator,
            )
            self.episodes_played += self.config.num_envs
            scores.append(float(self.train_env.fairness_weighted.mean()) / 1e9)
            # The final observation has no decision; the teacher labels the others.
            obs = {k: v[:, :-1] for k, v in batch.obs.items()}
            with torch.no_grad():
                teacher_q = team_q_values(self.teacher.team, obs)
            avail = {k: v[:, :-1] for k, v in batch.avail.items()}
            self.store({"obs": obs, "avail": avail, "q": teacher_q})
        return sum(scores) / len(scores)

    def store(self, episodes: dict[str, dict[str, Any]]) -> None:
        """Add episodes (obs, avail, teacher Q per type), keeping the last buffer_episodes."""
        import torch

        keep = self.config.buffer_episodes
        for field, per_kind in episodes.items():
            held = self.stored.setdefault(field, {})
            for kind, value in per_kind.items():
                joined = value if kind not in held else torch.cat([held[kind], value])
                held[kind] = joined[-keep:]

    def update(self) -> tuple[float, float]:
        """One Adam step on `batch_episodes` stored episodes; (the loss, the share of decisions
        in which the student, before the step, chose as the teacher)."""
        import torch

        from marl.learner import agent_q_values

        size = self.stored["q"]["uav"].shape[0]
        rows = torch.randint(size, (self.config.batch_episodes,), generator=self.generator)

        def gather(field: str, kind: str):
            return self.stored[field][kind][rows]

        kinds = self.student.kinds
        student_q = agent_q_values(self.agents, {k: gather("obs", k) for k in kinds})
        loss, agree = 0.0, []
        for k in kinds:
            teacher_q, avail = gather("q", k), gather("avail", k)
            loss = loss + distillation_loss(student_q[k], teacher_q, avail, self.config.temperature)
            agree.append(chose_alike(student_q[k].detach(), teacher_q, avail))
        self.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.agents.parameters(), self.config.grad_clip)
        self.optimizer.step()
        # The share of agent decisions in the batch where the student picks the teacher's.
        return float(loss.detach()), float(torch.cat([a.flatten() for a in agree]).float().mean())

    def validate(self, team) -> float:
        """Greedy distributed execution on the validation layouts; mean Gamma_f (Gbit)."""
        from env import Split
        from marl.rollout import run_episodes

        run_episodes(self.val_env, team, seed=0, split=Split.VALIDATION)
        return float(self.val_env.fairness_weighted.mean()) / 1e9


def distill(config: DistillConfig, log=print) -> dict[str, Any]:
    """Run the rounds; write the best-validated student to `out` and return its payload."""
    import copy

    import torch

    from marl.checkpoint import save_checkpoint
    from marl.policy import members_of

    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    start = time.perf_counter()
    d = Distiller(config)
    teacher_score = d.validate(d.teacher.team)
    best_score = d.validate(d.student)
    best, best_round = copy.deepcopy(d.agents.state_dict()), 0  # round 0: the start
    log(
        f"validation ({config.validation_episodes} layouts): teacher {teacher_score:.1f} Gbit, "
        f"student before distilling {best_score:.1f}"
    )
    # The log (also written as OUT's .metrics.csv): the start, then every round.
    history = [{"round": 0, "episodes": 0, "validation_gbit": best_score}]
    for r in range(config.rounds):
        actor, eps = (d.teacher.team, 0.0) if r == 0 else (d.student, config.epsilon)
        played = d.collect(actor, eps)
        losses, agreed = zip(*(d.update() for _ in range(config.updates)), strict=True)
        score = d.validate(d.student)
        if score > best_score:
            best_score, best = score, copy.deepcopy(d.agents.state_dict())
            best_round = r + 1
        history.append(
            {
                "round": r + 1,
                "episodes": d.episodes_played,
                "played_gbit": played,
                "loss": sum(losses) / len(losses),
                "agreement": sum(agreed) / len(agreed),
                "validation_gbit": score,
            }
        )
        done = history[-1]
        log(
            f"round {r + 1}/{config.rounds}: played {played:.1f} Gbit "
            f"({'teacher' if r == 0 else 'student'}), loss {done['loss']:.4f}, "
            f"agreement {done['agreement']:.3f}, "
            f"validation {score:.1f} Gbit (best {best_score:.1f})"
        )
    wall = time.perf_counter() - start
    # The training budget behind the policy: the teacher's trainings and the distillation.
    counters = {k: float(v) for k, v in d.teacher.counters.items()}
    counters["episodes"] = counters.get("episodes", 0.0) + d.episodes_played
    counters["wall_s"] = counters.get("wall_s", 0.0) + wall
    payload = {
        "config": d.config_dict,
        "scenario": d.scenario_dict,
        "agents": best,
        "mixer": d.mixer,
        "counters": counters,
        "distillation": {
            "teacher": config.teacher,
            "teacher_members": len(members_of(d.teacher.team)[0]),
            "student": config.student,
            "settings": dataclasses.asdict(config),
            "episodes": d.episodes_played,
            "wall_s": wall,
            "teacher_validation_gbit": teacher_score,
            "validation_gbit": best_score,
            "best_round": best_round,
            "rounds": history,
        },
    }
    write_atomic(Path(config.out).with_suffix(".metrics.csv"), csv_text(history))
    save_checkpoint(config.out, payload)
    return payload


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m marl.distill", description=__doc__.split("\n\n")[0])
    add_fields(parser, DistillConfig)
    args = parser.parse_args(argv)
    payload = distill(DistillConfig(**vars(args)))
    info = payload["distillation"]
    kept = f"round {info['best_round']}'s" if info["best_round"] else "the starting"
    print(
        f"wrote {args.out} ({kept} weights, the best validated): validation "
        f"{info['validation_gbit']:.1f} Gbit (teacher {info['teacher_validation_gbit']:.1f}) "
        f"after {info['episodes']} episodes and {info['wall_s'] / 60:.1f} minutes"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
