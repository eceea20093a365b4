"""Training settings in three groups: the run, the learner, the agents' inputs.

The paper's Section 6.1 where it speaks, PyMARL's defaults where it does not; every departure
found useful on this machine is a named field with its default documented. Each algorithm
validates what it uses: a learner option the chosen algorithm ignores is an error that names
it. On the command line every field is a flag (`--hidden`, `--td-lambda`; the inputs'
fields carry the prefix `--input-`).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

ALGOS = ("hc_qmix", "qmix", "vdn", "idqn", "maddpg")
SCHEMES = ("tapc", "tpc", "tc", "fdma_tac")
# How agent inputs scale relative positions: by the area (the observation's own) or by the
# sensing range.
RELATIVE_SCALES = ("area", "sense")
# The local Q-network: the paper's FC -> GRU -> FC, or an entity encoder before the GRU.
AGENTS = ("fc", "entity")
# The entity agent's GU head: one FC over all GU actions, or per UAV from its token.
GU_HEADS = ("flat", "per_uav")
# The entity agent's UAV head: one FC over the moves, or that plus a weight per target (token
# or unsensed spot) times how far each move heads toward it.
UAV_HEADS = ("flat", "toward")
# The schemes whose GU actions name a UAV (the per-UAV head needs one).
ASSOCIATING_SCHEMES = ("tapc", "fdma_tac")


def _flag(name: str, group: str = "") -> str:
    return "--" + ("input-" if group == "inputs" else "") + name.replace("_", "-")


@dataclasses.dataclass
class RunConfig:
    scenario: str = "scenarios/paper.yaml"
    """scenario YAML; every episode is played on a fresh training layout of it (Section 6.1)"""
    algo: str = "hc_qmix"
    """hc_qmix (one mixer over all agents), qmix (one per group), vdn, idqn, maddpg"""
    scheme: str = "tapc"
    """tapc, tpc, tc, fdma_tac (docs/model.md, "Schemes")"""
    episodes: int | None = None
    """stop after this many training episodes (or use `minutes`)"""
    minutes: float | None = None
    """stop after this much wall time, summed over resumed sessions"""
    num_envs: int = 8
    """K episodes collected at once from the batched UplinkEnv"""
    seed: int = 0
    """seeds torch, numpy and the run's stream of training layouts"""
    device: str = "cpu"
    """torch device for the networks and updates: cpu, cuda or cuda:N"""
    threads: int = 0
    """torch CPU threads (0 = torch's default)"""
    eval_every_episodes: int = 400
    """score the greedy policy on the validation layouts every this many episodes"""
    eval_episodes: int = 20
    """validation layouts (seeds 0.. of the validation stream, disjoint from evaluation's)"""
    checkpoint_minutes: float = 1.0
    """write the checkpoint at least this often (also after the first collection and at
    every evaluation)"""
    run_dir: str = "runs/hc_qmix"
    """where the checkpoint, metrics.csv and TensorBoard logs go (one run per directory)"""
    resume: bool = False
    """continue the run in run_dir (or a copy of it) from its checkpoint: same settings; only
    the run length and, before averaging has begun, --average-from-slots may change"""
    overwrite: bool = False
    """replace a run already in run_dir (without it, an existing run is refused)"""
    init_from: str = ""
    """start a new run from the weights another run deploys (its agents, the averaged ones
    where it kept an average, as online and target networks, and its mixer): fine-tuning;
    the optimizer, counters, replay buffer and schedules start afresh. Its agents must
    observe and act as this run's and have the same network settings"""

    def validate(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"--algo: unknown value {self.algo!r}; allowed: {', '.join(ALGOS)}")
        if self.scheme not in SCHEMES:
            raise ValueError(
                f"--scheme: unknown value {self.scheme!r}; allowed: {', '.join(SCHEMES)}"
            )
        _at_least_one(self, ("num_envs", "eval_episodes", "eval_every_episodes"))
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"--episodes: must be >= 1, got {self.episodes}")
        if self.minutes is not None and not self.minutes > 0:
            raise ValueError(f"--minutes: must be > 0, got {self.minutes}")
        if self.resume and self.overwrite:
            raise ValueError("--resume and --overwrite: give one or the other")
        if not self.checkpoint_minutes > 0:
            raise ValueError(f"--checkpoint-minutes: must be > 0, got {self.checkpoint_minutes}")
        if not 0 <= self.seed < 2**31:
            raise ValueError(f"--seed: must be in [0, 2^31), got {self.seed}")
        if self.init_from and self.algo == "maddpg":
            raise ValueError("--init-from: for the value-decomposition family, not maddpg")


@dataclasses.dataclass
class LearnerConfig:
    # The paper's Section 6.1.
    hidden: int = 128
    """FC embedding and GRU hidden size of the local Q-networks (MADDPG: actors and critic)"""
    agent: str = "fc"
    """local network: fc (the paper's FC -> GRU -> FC) or entity (other UAVs, GUs and
    remembered GUs as tokens pooled by attention, then the GRU and FC head)"""
    gu_head: str = "flat"
    """entity agent: flat (one FC head over a GU's actions) or per_uav (the Q-values of
    associating with UAV u from the GRU output and UAV u's token, by weights shared across
    the UAVs; TAPC and FDMA-TAC)"""
    uav_head: str = "flat"
    """entity agent: flat (one FC head over a UAV's moves) or toward (plus, per GU, other
    UAV, remembered entity and the nearest unsensed spot, a weight from the GRU output and
    its token times how far each move heads toward it)"""
    token_relations: bool = False
    """entity agent: each GU token of a UAV (seen or remembered) also holds how much nearer
    to that GU the nearest other UAV in sight is than the UAV itself"""
    lr: float = 5e-4
    """Adam learning rate"""
    gamma: float = 0.99
    """discount factor of the TD targets"""
    buffer_episodes: int = 2000
    """replay buffer capacity in whole episodes (the oldest are overwritten)"""
    batch_episodes: int = 32
    """episodes per gradient update"""
    epsilon_start: float = 1.0
    """exploration rate at the first slot"""
    epsilon_end: float = 0.05
    """exploration rate after the anneal"""
    epsilon_anneal_slots: int = 200_000
    """epsilon falls linearly over this many collected slots (summed over parallel envs)"""
    # PyMARL's defaults where the paper is silent.
    mixer_embed: int = 32
    """QMIX mixing-network width (hc_qmix, qmix)"""
    hypernet_embed: int = 64
    """QMIX hypernetwork width (hc_qmix, qmix)"""
    double_q: bool = True
    """double-Q targets (value-decomposition family)"""
    target_update_episodes: int = 200
    """copy the online networks to the targets every this many collected episodes
    (value-decomposition family; MADDPG's targets follow by soft updates)"""
    grad_clip: float = 10.0
    """clip the gradient's global norm to this"""
    # Named departures, measured on this machine (docs/results.md says which helped).
    td_lambda: float = 0.0
    """0 = one-step targets as in eq. (26); > 0 = TD(lambda) targets (PyMARL's q_lambda;
    value-decomposition family)"""
    updates_per_collection: int = 1
    """gradient updates after each collection of num_envs episodes"""
    chunk_slots: int = 0
    """0 = each update takes whole episodes; > 0 = windows of this many slots (truncated
    backpropagation through time, value-decomposition family)"""
    burn_in_slots: int = 0
    """slots before each window that only rebuild the GRU state (with --chunk-slots)"""
    target_tau: float = 0.0
    """0 = copy the online networks to the targets every --target-update-episodes; > 0 =
    Polyak-average them by this much after every update (value-decomposition family)"""
    lr_anneal_slots: int = 0
    """0 = a constant --lr; > 0 = the learning rate falls linearly from --lr to --lr-end over
    this many collected slots, then stays there (value-decomposition family)"""
    lr_end: float = 1e-4
    """the learning rate after --lr-anneal-slots"""
    average_from_slots: int = 0
    """0 = the policy is the online agent networks; > 0 = from this many collected slots on,
    the policy that is validated, kept in best.pt, evaluated and deployed is the mean of the
    online agents' weights after every update since (stochastic weight averaging; collection
    still uses the online networks; value-decomposition family)"""

    def validate(self, algo: str) -> None:
        _at_least_one(self, ("hidden", "buffer_episodes", "batch_episodes"))
        if self.agent not in AGENTS:
            raise ValueError(f"--agent: unknown value {self.agent!r}; allowed: {', '.join(AGENTS)}")
        if self.gu_head not in GU_HEADS:
            raise ValueError(
                f"--gu-head: unknown value {self.gu_head!r}; allowed: {', '.join(GU_HEADS)}"
            )
        if self.uav_head not in UAV_HEADS:
            raise ValueError(
                f"--uav-head: unknown value {self.uav_head!r}; allowed: {', '.join(UAV_HEADS)}"
            )
        heads = self.gu_head != "flat" or self.uav_head != "flat"
        if self.agent != "entity" and (heads or self.token_relations):
            raise ValueError("--gu-head, --uav-head and --token-relations: need --agent entity")
        _at_least_one(self, ("updates_per_collection", "mixer_embed", "hypernet_embed"))
        if self.batch_episodes > self.buffer_episodes:
            raise ValueError("--batch-episodes: must not exceed --buffer-episodes")
        if not 0.0 <= self.td_lambda <= 1.0:
            raise ValueError(f"--td-lambda: must be in [0, 1], got {self.td_lambda}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"--gamma: must be in (0, 1], got {self.gamma}")
        if not (0.0 <= self.epsilon_end <= 1.0 and 0.0 <= self.epsilon_start <= 1.0):
            raise ValueError("--epsilon-start and --epsilon-end: must be in [0, 1]")
        if not self.lr > 0 or not self.grad_clip > 0:
            raise ValueError("--lr and --grad-clip: must be > 0")
        if self.chunk_slots < 0 or self.burn_in_slots < 0:
            raise ValueError("--chunk-slots and --burn-in-slots: must be >= 0")
        if self.burn_in_slots and not self.chunk_slots:
            raise ValueError("--burn-in-slots: needs --chunk-slots > 0")
        if self.lr_anneal_slots < 0:
            raise ValueError(f"--lr-anneal-slots: must be >= 0, got {self.lr_anneal_slots}")
        if self.lr_anneal_slots and not 0 < self.lr_end <= self.lr:
            raise ValueError(f"--lr-end: must be in (0, --lr = {self.lr}], got {self.lr_end}")
        if not 0.0 <= self.target_tau <= 1.0:
            raise ValueError(f"--target-tau: must be in [0, 1], got {self.target_tau}")
        if self.average_from_slots < 0:
            raise ValueError(f"--average-from-slots: must be >= 0, got {self.average_from_slots}")
        ignored = {
            "maddpg": (
                "mixer_embed",
                "hypernet_embed",
                "double_q",
                "target_update_episodes",
                "chunk_slots",
                "burn_in_slots",
                "target_tau",
                "lr_anneal_slots",
                "lr_end",
                "average_from_slots",
            ),
            "vdn": ("mixer_embed", "hypernet_embed"),
            "idqn": ("mixer_embed", "hypernet_embed"),
        }.get(algo, ())
        ignored += ("td_lambda",) if algo == "maddpg" else ()
        defaults = LearnerConfig()
        changed = [n for n in ignored if getattr(self, n) != getattr(defaults, n)]
        if changed:
            flags = ", ".join(_flag(n) for n in changed)
            raise ValueError(f"{flags}: not used by --algo {algo}; leave at the default")


@dataclasses.dataclass
class InputConfig:
    """What an agent adds to its own observation before its network sees it (`marl.inputs`);
    all off by default, as the paper's agents see only their observation."""

    agent_id: bool = False
    """append a one-hot agent id (within its type); MADDPG's shared actors always take it"""
    time: bool = False
    """append t/T to each observation and to the mixer's state"""
    last_action: bool = False
    """append a UAV's last move, one-hot, as PyMARL's agents see by default (a GU's
    observation holds its last association and power already)"""
    memory: bool = False
    """append each UAV's memory of the GUs it has seen (per GU: seen once, last-seen position
    relative to its own now, slots since / T, average at that sight): what it saw before and
    now cannot see, held on board like its GRU state"""
    forecast: bool = False
    """with --input-memory, append per GU the average it would have now had nobody served it
    since the last sight (the average then x the slot then / the slot now)"""
    uav_memory: bool = False
    """append each UAV's memory of the other UAVs (per other UAV: met once, last-seen position
    relative to its own now, slots since / T): where the others were serving"""
    coverage: bool = False
    """append each UAV's coverage of the area (the share of the cells of a 20 x 20 map it has
    never had in sensing range, the relative position of the nearest one): where it has
    looked before"""
    unseen: bool = False
    """with --input-memory and --input-uav-memory, append each UAV's share of the GUs it has
    never seen and of the other UAVs it has never met (its memory's tokens hold only those
    seen, so attention over them cannot count the rest)"""
    own_service: bool = False
    """append a GU's own service: its average throughput (normalized as the UAVs see it) and
    whether it was served in the last slot, which a GU knows on board from what it sent"""
    relative_scale: str = "area"
    """divide relative positions by the area (the observation's own scale) or by the sense
    range (in [-1, 1])"""

    def validate(self) -> None:
        if self.forecast and not self.memory:
            raise ValueError("--input-forecast: needs --input-memory")
        if self.unseen and not (self.memory and self.uav_memory):
            raise ValueError("--input-unseen: needs --input-memory and --input-uav-memory")
        if self.relative_scale not in RELATIVE_SCALES:
            raise ValueError(
                f"--input-relative-scale: unknown value {self.relative_scale!r}; "
                f"allowed: {', '.join(RELATIVE_SCALES)}"
            )


GROUPS = {"run": RunConfig, "learner": LearnerConfig, "inputs": InputConfig}
# Settings that were removed, with the value that behaves as without them: a config that
# holds that value still loads (e.g. a checkpoint written before), any other is an error.
# The local rule's advice as an input was removed because the advised policy scored the rule
# within noise (docs/results.md, "Learned HC-QMIX").
REMOVED = {("inputs", "rule_advice"): False}


@dataclasses.dataclass
class TrainConfig:
    run: RunConfig = dataclasses.field(default_factory=RunConfig)
    learner: LearnerConfig = dataclasses.field(default_factory=LearnerConfig)
    inputs: InputConfig = dataclasses.field(default_factory=InputConfig)

    def __post_init__(self) -> None:
        self.run.validate()
        self.learner.validate(self.run.algo)
        self.inputs.validate()
        if self.learner.gu_head == "per_uav" and self.run.scheme not in ASSOCIATING_SCHEMES:
            raise ValueError(
                f"--gu-head per_uav: the GU actions of --scheme {self.run.scheme} name no UAV; "
                f"allowed with: {', '.join(ASSOCIATING_SCHEMES)}"
            )

    @property
    def agent_ids(self) -> bool:
        """MADDPG's actors are shared within a type and take the agent id as input."""
        return self.inputs.agent_id or self.run.algo == "maddpg"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """The inverse of `to_dict`; an unknown group or key is an error naming it."""
        groups = {}
        for group, values in data.items():
            if group not in GROUPS:
                raise ValueError(f"config: unknown group {group!r}; groups: {', '.join(GROUPS)}")
            known = {f.name for f in dataclasses.fields(GROUPS[group])}
            values = dict(values)
            for (g, name), neutral in REMOVED.items():
                if g == group and name in values:
                    if values.pop(name) != neutral:
                        raise ValueError(
                            f"config: {_flag(name, group)} was removed; this config uses it"
                        )
            unknown = sorted(set(values) - known)
            if unknown:
                raise ValueError(f"config: unknown {group} settings {unknown}")
            groups[group] = GROUPS[group](**values)
        return cls(**groups)

    @classmethod
    def flat(cls, **settings: Any) -> TrainConfig:
        """A config from flat field names (as on the command line, without prefixes)."""
        groups: dict[str, dict[str, Any]] = {group: {} for group in GROUPS}
        for name, value in settings.items():
            group = field_group(name)
            groups[group][name] = value
        return cls(**{g: GROUPS[g](**v) for g, v in groups.items()})


def field_group(name: str) -> str:
    """The group that holds setting `name`."""
    for group, kind in GROUPS.items():
        if name in {f.name for f in dataclasses.fields(kind)}:
            return group
    raise ValueError(f"unknown training setting {name!r}")


def _at_least_one(settings: Any, names: tuple[str, ...]) -> None:
    for name in names:
        if getattr(settings, name) < 1:
            raise ValueError(f"{_flag(name)}: must be >= 1, got {getattr(settings, name)}")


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
        _at_least_one(self, (*counts, "validation_episodes"))
        if self.buffer_episodes < self.batch_episodes:
            raise ValueError(
                f"--buffer-episodes: must be >= --batch-episodes ({self.batch_episodes}), "
                f"got {self.buffer_episodes}"
            )
        for name in ("temperature", "lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{_flag(name)}: must be > 0, got {getattr(self, name)}")
        if not 0 <= self.epsilon <= 1:
            raise ValueError(f"--epsilon: must be in [0, 1], got {self.epsilon}")
        if not 0 <= self.seed < 2**31:
            raise ValueError(f"--seed: must be in [0, 2^31), got {self.seed}")
        if os.path.exists(self.out) and not self.overwrite:
            raise ValueError(f"--out: {self.out} exists (pass --overwrite to replace it)")
