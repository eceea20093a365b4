"""Training settings: the paper's Section 6.1 where it speaks, PyMARL's defaults where it does not.

Every departure found useful on this machine is a named field with its default documented.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from env.uplink_env import RELATIVE_SCALES

ALGOS = ("hc_qmix", "qmix", "vdn", "idqn", "maddpg")
SCHEMES = ("tapc", "tpc", "tc", "fdma_tac")


@dataclasses.dataclass
class TrainConfig:
    scenario: str = "scenarios/paper.yaml"
    """scenario YAML; every episode draws a fresh layout from it (Section 6.1)"""
    algo: str = "hc_qmix"
    """hc_qmix (one mixer over all agents), qmix (one per group), vdn, idqn, maddpg"""
    scheme: str = "tapc"
    """tapc, tpc, tc, fdma_tac (SPEC.md "Schemes")"""
    episodes: int | None = None
    """stop after this many training episodes (or use `minutes`)"""
    minutes: float | None = None
    """stop after this much wall time"""
    num_envs: int = 8
    """K episodes collected at once from the batched UplinkEnv"""
    seed: int = 0
    device: str = "cpu"
    threads: int = 0
    """torch CPU threads (0 = torch's default)"""

    # The paper's Section 6.1.
    hidden: int = 128
    """FC embedding and GRU hidden size of the local Q-networks"""
    lr: float = 5e-4
    """Adam learning rate"""
    gamma: float = 0.99
    buffer_episodes: int = 2000
    batch_episodes: int = 32
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    epsilon_anneal_slots: int = 200_000
    """epsilon falls linearly over this many collected slots (summed over parallel envs)"""

    # PyMARL's defaults where the paper is silent.
    mixer_embed: int = 32
    hypernet_embed: int = 64
    double_q: bool = True
    target_update_episodes: int = 200
    """copy the online networks to the targets every this many collected episodes"""
    grad_clip: float = 10.0

    # Named departures, measured on this machine (checkpoints/README.md says which helped).
    td_lambda: float = 0.0
    """0 = one-step targets as in eq. (26); > 0 = TD(lambda) targets (PyMARL's q_lambda)"""
    updates_per_collection: int = 1
    """gradient updates after each collection of num_envs episodes"""
    obs_agent_id: bool = False
    """append a one-hot agent id to each observation (SPEC.md: opt-in)"""
    obs_time: bool = False
    """append t/T to observations and state (SPEC.md: opt-in)"""
    obs_last_action: bool = False
    """append each UAV's last move (one-hot) to its observation, as PyMARL does by default
    (a GU's observation holds its last association and power already)"""
    obs_advice: bool = False
    """append the action the local greedy rule (env.local_rule) suggests from the agent's own
    observations (a UAV's memory of them included), one-hot: residual learning on top of a
    hand-written rule"""
    obs_relative_scale: str = "area"
    """divide relative positions in observations by the area (SPEC.md) or by the sense range"""

    demo_episodes: int = 0
    """episodes of the local greedy teacher (marl.teacher) kept for the whole run as
    demonstrations, DQfD-style (Hester et al. 2018); 0 = pure HC-QMIX as in the paper"""
    demo_pretrain_updates: int = 0
    """updates on the demonstrations alone before the first collection"""
    demo_batch: int = 8
    """episodes of each batch of `batch_episodes` drawn from the demonstrations"""
    demo_margin: float = 0.8
    """large margin l of the demonstration loss max_a [Q_i(o, a) + l (a != a_E)] - Q_i(o, a_E)"""
    demo_weight: float = 1.0
    """weight of the demonstration loss beside the TD loss"""
    demo_relabel: bool = False
    """also label the agents' own episodes with the teacher's actions and apply the
    demonstration loss to them (DAgger, Ross et al. 2011): imitation on the states the
    learner itself reaches"""
    demo_anneal_episodes: int = 0
    """the demonstration loss weight falls linearly to 0 over this many collected episodes,
    leaving the TD loss alone (0 = constant weight)"""

    # Bookkeeping.
    eval_every_episodes: int = 400
    eval_episodes: int = 20
    checkpoint_minutes: float = 5.0
    run_dir: str = "runs/hc_qmix"
    resume: bool = False

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"--algo: unknown value {self.algo!r}; allowed: {', '.join(ALGOS)}")
        if self.scheme not in SCHEMES:
            raise ValueError(
                f"--scheme: unknown value {self.scheme!r}; allowed: {', '.join(SCHEMES)}"
            )
        for name in ("num_envs", "hidden", "buffer_episodes", "batch_episodes", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(
                    f"--{name.replace('_', '-')}: must be >= 1, got {getattr(self, name)}"
                )
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"--episodes: must be >= 1, got {self.episodes}")
        if self.minutes is not None and not self.minutes > 0:
            raise ValueError(f"--minutes: must be > 0, got {self.minutes}")
        if not 0.0 <= self.td_lambda <= 1.0:
            raise ValueError(f"--td-lambda: must be in [0, 1], got {self.td_lambda}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"--gamma: must be in (0, 1], got {self.gamma}")
        if self.obs_relative_scale not in RELATIVE_SCALES:
            raise ValueError(
                f"--obs-relative-scale: unknown value {self.obs_relative_scale!r}; "
                f"allowed: {', '.join(RELATIVE_SCALES)}"
            )
        if self.demo_episodes < 0 or self.demo_pretrain_updates < 0:
            raise ValueError("--demo-episodes and --demo-pretrain-updates: must be >= 0")
        if self.demo_anneal_episodes < 0:
            raise ValueError(
                f"--demo-anneal-episodes: must be >= 0, got {self.demo_anneal_episodes}"
            )
        if self.demo_relabel and not self.demo_episodes:
            raise ValueError("--demo-relabel: needs --demo-episodes (the teacher's own episodes)")
        if self.demo_episodes:
            if self.algo == "maddpg":
                raise ValueError("--demo-episodes: only for the value-decomposition algorithms")
            if not 1 <= self.demo_batch < self.batch_episodes:
                raise ValueError(
                    f"--demo-batch: must be in [1, {self.batch_episodes - 1}] "
                    f"(below --batch-episodes), got {self.demo_batch}"
                )
            if self.demo_episodes < self.batch_episodes:
                raise ValueError(
                    f"--demo-episodes: must be 0 or >= --batch-episodes "
                    f"({self.batch_episodes}), got {self.demo_episodes}"
                )
            if self.demo_margin < 0 or self.demo_weight < 0:
                raise ValueError("--demo-margin and --demo-weight: must be >= 0")
        if self.batch_episodes > self.buffer_episodes:
            raise ValueError("--batch-episodes: must not exceed --buffer-episodes")

    @property
    def agent_ids(self) -> bool:
        """MADDPG's actors are shared within a type and take the agent id as input."""
        return self.obs_agent_id or self.algo == "maddpg"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})
