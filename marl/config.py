"""Training settings in three groups: the run, the learner, the agents' inputs.

The defaults are the paper's Section 6.1 where it speaks and PyMARL's where it does not; a
recipe (`configs/*.yaml`, `load_recipe`) names the settings it changes, grouped the same way.
Each algorithm validates what it uses: a learner option the chosen algorithm ignores is an
error that names it. On the command line every field is a flag (`--hidden`, `--td-lambda`;
the inputs' fields carry the prefix `--input-`), and a flag overrides the recipe.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from env.schemes import Scheme

ALGOS = ("hc_qmix", "qmix", "vdn", "idqn", "maddpg")
SCHEMES = Scheme.names()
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


def flag_name(name: str, group: str = "") -> str:
    """The command-line flag of setting `name` of `group` (`--hidden`, `--input-time`)."""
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

    def validate(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"--algo: unknown value {self.algo!r}; allowed: {', '.join(ALGOS)}")
        if self.scheme not in SCHEMES:
            raise ValueError(
                f"--scheme: unknown value {self.scheme!r}; allowed: {', '.join(SCHEMES)}"
            )
        at_least_one(self, ("num_envs", "eval_episodes", "eval_every_episodes"))
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"--episodes: must be >= 1, got {self.episodes}")
        if self.minutes is not None and not self.minutes > 0:
            raise ValueError(f"--minutes: must be > 0, got {self.minutes}")
        if not self.checkpoint_minutes > 0:
            raise ValueError(f"--checkpoint-minutes: must be > 0, got {self.checkpoint_minutes}")
        if not 0 <= self.seed < 2**31:
            raise ValueError(f"--seed: must be in [0, 2^31), got {self.seed}")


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
    # Departures from the paper, off by default (docs/marl.md gives each one's reason).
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
        at_least_one(self, ("hidden", "buffer_episodes", "batch_episodes"))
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
        at_least_one(self, ("updates_per_collection", "mixer_embed", "hypernet_embed"))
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
            flags = ", ".join(flag_name(n) for n in changed)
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
    own_service: bool = False
    """append a GU's own service: its average throughput (normalized as the UAVs see it) and
    whether it was served in the last slot, which a GU knows on board from what it sent"""
    relative_scale: str = "area"
    """divide relative positions by the area (the observation's own scale) or by the sense
    range (in [-1, 1])"""

    def validate(self) -> None:
        if self.forecast and not self.memory:
            raise ValueError("--input-forecast: needs --input-memory")
        if self.relative_scale not in RELATIVE_SCALES:
            raise ValueError(
                f"--input-relative-scale: unknown value {self.relative_scale!r}; "
                f"allowed: {', '.join(RELATIVE_SCALES)}"
            )


GROUPS = {"run": RunConfig, "learner": LearnerConfig, "inputs": InputConfig}
# Settings a resumed run may change: how long it runs, on what hardware and in which directory
# (a run copied to a new one continues there, the original untouched), not what it learns.
RESUME_MAY_CHANGE = ("run_dir", "episodes", "minutes", "threads", "device", "checkpoint_minutes")


@dataclasses.dataclass
class TrainConfig:
    run: RunConfig = dataclasses.field(default_factory=RunConfig)
    learner: LearnerConfig = dataclasses.field(default_factory=LearnerConfig)
    inputs: InputConfig = dataclasses.field(default_factory=InputConfig)

    def __post_init__(self) -> None:
        self.run.validate()
        self.learner.validate(self.run.algo)
        self.inputs.validate()
        if self.learner.gu_head == "per_uav" and not Scheme(self.run.scheme).gu_names_uav:
            allowed = ", ".join(s.value for s in Scheme if s.gu_names_uav)
            raise ValueError(
                f"--gu-head per_uav: the GU actions of --scheme {self.run.scheme} name no UAV; "
                f"allowed with: {allowed}"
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
            if not isinstance(values, dict):
                raise ValueError(f"config: {group} must be a mapping of settings, got {values!r}")
            known = {f.name for f in dataclasses.fields(GROUPS[group])}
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


def read_recipe_file(path: Path) -> Any:
    """The YAML a `--config` file holds (None read as {}); a missing file or bad YAML is an
    error naming the file."""
    if not path.is_file():
        raise ValueError(f"--config: {str(path)!r} does not exist")
    try:
        return yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0]
        raise ValueError(f"--config: {path} is not valid YAML ({first})") from None


def load_recipe(path: str | Path, _within: tuple[Path, ...] = ()) -> dict[str, dict[str, Any]]:
    """A recipe file (`configs/*.yaml`): the settings it changes from the defaults, grouped as
    run / learner / inputs, over those of the recipe named by its `base:` (a path relative to
    the file) where it has one. Checked by building the config it gives: an unknown group or
    setting, or a value out of range, is an error naming it and the file."""
    path = Path(path)
    if path.resolve() in _within:
        raise ValueError(f"--config: {path} is its own base")
    data = read_recipe_file(path)
    if not isinstance(data, dict):
        raise ValueError(f"--config: {path} must map run / learner / inputs to settings")
    recipe: dict[str, dict[str, Any]] = {}
    if "base" in data:
        recipe = load_recipe(path.parent / str(data.pop("base")), (*_within, path.resolve()))
    for group, values in data.items():
        if not isinstance(values, dict):
            raise ValueError(f"--config {path}: {group} must be a mapping of settings")
        recipe[group] = {**recipe.get(group, {}), **values}
    try:
        TrainConfig.from_dict(recipe)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"--config {path}: {exc}") from None
    return recipe


def flat_settings(groups: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Grouped settings (a recipe, `TrainConfig.to_dict()`) as flat field names, as the
    command line and `TrainConfig.flat` take them."""
    return {name: value for values in groups.values() for name, value in values.items()}


def field_group(name: str) -> str:
    """The group that holds setting `name`."""
    for group, kind in GROUPS.items():
        if name in {f.name for f in dataclasses.fields(kind)}:
            return group
    raise ValueError(f"unknown training setting {name!r}")


def at_least_one(settings: Any, names: tuple[str, ...]) -> None:
    """Each of the integer settings `names` must be >= 1 (named by its flag)."""
    for name in names:
        if getattr(settings, name) < 1:
            raise ValueError(f"{flag_name(name)}: must be >= 1, got {getattr(settings, name)}")
