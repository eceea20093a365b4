"""BenchMARL's algorithms on the paper's system: train one, export its policy, score it.

    python -m experiments.benchmarl --algorithm mappo|ippo|qmix|vdn|iql [--scenario S]
        [--scheme tapc] [--config R.yaml] [--minutes M | --frames N] [--seed K] [--out DIR]

BenchMARL (the `benchmarl` extra) trains on `env.torchrl_env.UplinkTorchRLEnv` (train layouts)
through `UplinkTask`, with its published defaults (its YAML configs: MLP agents of 256 x 256
cells, its learning rates and batch sizes) or the settings a recipe (`--config`,
`load_library_recipe`) changes, and the team reward: BenchMARL gives every agent the shared
reward, and its reward-sum transform reads the env's one `reward`. BenchMARL's QMIX
mixes within each agent group (UAVs, GUs), not over every agent as HC-QMIX does; a recipe's
`model.gru` makes the agents recurrent (BenchMARL's `Gru`). The trained
agents' networks are exported to `DIR/policy.pt` (`marl.onboard.MlpPolicy`, numpy, no torch
needed on board; MAPPO's and IPPO's agents draw from their actors' softmax, as trained, the
Q-learners' are greedy: `--decide`), which every command plays like any policy:

    python -m marl.evaluate --policy mappo=DIR/policy.pt --episodes 100 --seed 1000
    ./run.sh main --policy mappo=DIR/policy.pt

BenchMARL's own logs (CSV) go to `DIR/benchmarl/`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cli import ArgumentParser, add_fields, run_cli

ALGORITHMS = ("mappo", "ippo", "qmix", "vdn", "iql")
# The actor-critic algorithms, whose trained policy is the stochastic one (the others learn
# Q-values and act greedily on them).
POLICY_GRADIENT = ("mappo", "ippo")
# Experiment fields the runner sets itself (its flags, its logging and export).
RUNNER_SETTINGS = (
    "loggers", "create_json", "render", "save_folder", "checkpoint_at_end", "max_n_frames",
    "max_n_iters", "restore_file", "sampling_device", "train_device", "buffer_device",
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class BenchmarlRun:
    """One BenchMARL training on the paper's system."""

    algorithm: str
    """BenchMARL's algorithm: mappo, ippo (on-policy), qmix, vdn, iql (off-policy)"""
    scenario: str = "scenarios/paper.yaml"
    """scenario YAML"""
    scheme: str = "tapc"
    """communication scheme (docs/model.md, "Schemes")"""
    seed: int = 0
    """BenchMARL's seed, and the first training layout"""
    minutes: float | None = None
    """stop after this many minutes of wall time (after the batch then collected)"""
    frames: int | None = None
    """stop after this many agent-team slots (BenchMARL's max_n_frames); default 3,000,000"""
    out: str = "runs/benchmarl"
    """folder for policy.pt and BenchMARL's logs"""
    config: str | None = None
    """recipe YAML: settings changed from BenchMARL's defaults (load_library_recipe)"""
    decide: str | None = None
    """the exported agents' decisions: sample (from the actor's softmax; the default for
    mappo, ippo) or greedy (the default for the Q-learners)"""
    envs: int | None = None
    """episodes collected at once (default: as many as BenchMARL's frames per batch hold)"""
    eval_every_frames: int | None = None
    """BenchMARL's evaluation interval in slots (default: its own)"""
    threads: int = 1
    """torch CPU threads (1, as marl.train's recipes, so that runs side by side do not contend)"""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"--algorithm: unknown value {self.algorithm!r}; allowed: {', '.join(ALGORITHMS)}"
            )
        if self.minutes is not None and not self.minutes > 0:
            raise ValueError(f"--minutes: must be > 0, got {self.minutes}")
        for name in ("frames", "envs", "eval_every_frames", "threads"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"--{name.replace('_', '-')}: must be >= 1, got {value}")
        from marl.onboard import DECISIONS  # here: it imports torch, which --help need not

        if self.decide is not None and self.decide not in DECISIONS:
            raise ValueError(
                f"--decide: unknown value {self.decide!r}; allowed: {', '.join(DECISIONS)}"
            )
        self.recipe  # noqa: B018 (read and checked before any training)

    @functools.cached_property
    def recipe(self) -> dict[str, dict[str, Any]]:
        """The recipe's settings by group ({} without `config`), read once."""
        return load_library_recipe(self.config, self.algorithm) if self.config else {}

    @property
    def decision(self) -> str:
        """How the exported agents decide (`decide`, or the algorithm's own way)."""
        return self.decide or ("sample" if self.algorithm in POLICY_GRADIENT else "greedy")


def load_library_recipe(path: str | Path, algorithm: str) -> dict[str, dict[str, Any]]:
    """A BenchMARL recipe (`configs/benchmarl/*.yaml`): the settings it changes from
    BenchMARL's published defaults, in groups `algorithm` (fields of the algorithm's config,
    e.g. MappoConfig), `experiment` (ExperimentConfig: lr, gamma, batch sizes, epochs, ...;
    not those the runner sets), `model` (num_cells, activation: the agents' and the critic's
    MLP) and `task` (reward_scale: the team reward times this, as BenchMARL learns it; the
    scores are the evaluator's, unscaled). An unknown group or setting, or a value of the
    wrong type, is an error naming it, the file and what is allowed."""
    from benchmarl.experiment import ExperimentConfig

    from marl.config import read_recipe_file

    path = Path(path)
    data = read_recipe_file(path)
    groups = {
        "algorithm": _fields(_algorithm_config(algorithm)),
        "experiment": {
            name: kind
            for name, kind in _fields(ExperimentConfig).items()
            if name not in RUNNER_SETTINGS
        },
        # The agents' and the critic's MLP (widths, activation by its torch.nn name), and the
        # agents' GRU before their MLP (its hidden size; 0: none).
        "model": {"num_cells": list, "activation": str, "gru": int},
        "task": {"reward_scale": float},
    }
    if not isinstance(data, dict) or set(data) - set(groups):
        extra = sorted(set(data) - set(groups)) if isinstance(data, dict) else [type(data).__name__]
        raise ValueError(
            f"--config {path}: unknown group {extra[0]!r}; allowed: {', '.join(groups)}"
        )
    for group, values in data.items():
        if not isinstance(values, dict):
            raise ValueError(f"--config {path}: {group} must be a mapping of settings")
        for name, value in values.items():
            if name not in groups[group]:
                allowed = ", ".join(sorted(groups[group]))
                raise ValueError(
                    f"--config {path}: {group}.{name} is not a setting; allowed: {allowed}"
                )
            kind = groups[group][name]
            accepted = (int, float) if kind is float else kind  # YAML writes 1.0 as 1 too
            if not isinstance(value, accepted) or (isinstance(value, bool) and kind is not bool):
                raise ValueError(
                    f"--config {path}: {group}.{name} must be {kind.__name__}, got {value!r}"
                )
    model = data.get("model", {})
    if "num_cells" in model and not all(isinstance(n, int) and n >= 1 for n in model["num_cells"]):
        raise ValueError(f"--config {path}: model.num_cells must be positive integers")
    if "activation" in model:
        _activation(model["activation"], path)
    if model.get("gru", 0) < 0:
        raise ValueError(f"--config {path}: model.gru must be >= 0, got {model['gru']}")
    scale = data.get("task", {}).get("reward_scale")
    if scale is not None and not scale > 0:
        raise ValueError(f"--config {path}: task.reward_scale must be > 0, got {scale}")
    return data


def _algorithm_config(algorithm: str):
    from benchmarl import algorithms

    return {
        "mappo": algorithms.MappoConfig,
        "ippo": algorithms.IppoConfig,
        "qmix": algorithms.QmixConfig,
        "vdn": algorithms.VdnConfig,
        "iql": algorithms.IqlConfig,
    }[algorithm]


def _fields(config) -> dict[str, type]:
    """A BenchMARL config dataclass's settings and the Python type a recipe gives each (its
    default's type, or for a default of None the type its annotation makes optional: the
    dataclasses annotate them as strings such as 'Optional[int]')."""
    defaults = dataclasses.asdict(config.get_from_yaml())
    kinds = {"bool": bool, "int": int, "float": float, "str": str}
    fields = {}
    for f in dataclasses.fields(config):
        kind = type(defaults[f.name])
        if defaults[f.name] is None:
            kind = kinds.get(str(f.type).removeprefix("Optional[").removesuffix("]"))
        if kind in kinds.values():
            fields[f.name] = kind
    return fields


def _activation(name: str, path):
    import torch

    kind = getattr(torch.nn, name, None)
    if not (isinstance(kind, type) and issubclass(kind, torch.nn.Module)):
        raise ValueError(f"--config {path}: model.activation {name!r} is not a torch.nn module")
    return kind


def train(run: BenchmarlRun, log=print):
    """Train `run.algorithm` with BenchMARL's defaults and export its policy to
    `out/policy.pt`; (that path, BenchMARL's experiment)."""
    import benchmarl
    import torch
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.gru import GruConfig
    from benchmarl.models.mlp import MlpConfig

    from env import load_scenario
    from experiments.benchmarl_task import Deadline, TimeUp, UplinkTask

    scenario = load_scenario(run.scenario)  # checked before BenchMARL builds anything
    torch.set_num_threads(run.threads)
    out = Path(run.out)
    (out / "benchmarl").mkdir(parents=True, exist_ok=True)
    recipe = run.recipe
    algorithm = dataclasses.replace(
        _algorithm_config(run.algorithm).get_from_yaml(), **recipe.get("algorithm", {})
    )
    config = dataclasses.replace(ExperimentConfig.get_from_yaml(), **recipe.get("experiment", {}))
    mlp = dict(recipe.get("model", {}))
    gru = mlp.pop("gru", 0)
    if "activation" in mlp:
        mlp["activation_class"] = _activation(mlp.pop("activation"), run.config)
    critic = dataclasses.replace(MlpConfig.get_from_yaml(), **mlp)
    model = critic
    if gru:
        # Each agent's observation into a GRU, its output through the MLP (BenchMARL's `Gru`
        # model); the critic stays an MLP (MAPPO's sees the global state, which holds it all).
        model = dataclasses.replace(
            GruConfig.get_from_yaml(),
            hidden_size=gru,
            mlp_num_cells=critic.num_cells,
            mlp_activation_class=critic.activation_class,
        )
    config.loggers, config.create_json, config.render = ["csv"], False, False
    config.save_folder = str((out / "benchmarl").resolve())
    config.checkpoint_at_end = False
    if run.minutes and run.frames is None:
        # BenchMARL anneals exploration over a third of max_n_frames, which a run bounded by
        # minutes sets out of reach (it would explore as at the start throughout): a third of
        # its default budget anneals where BenchMARL's defaults do.
        if config.exploration_anneal_frames is None:
            config.exploration_anneal_frames = config.get_exploration_anneal_frames(False)
        config.max_n_frames = 10**12
    # Batches of whole episodes, as close to BenchMARL's frames per batch as whole episodes
    # come: every collection then ends at a slot T.
    horizon = scenario.horizon
    for kind in ("on_policy", "off_policy"):
        frames = getattr(config, f"{kind}_collected_frames_per_batch")
        envs = run.envs or max(1, frames // horizon)
        setattr(config, f"{kind}_n_envs_per_worker", envs)
        setattr(config, f"{kind}_collected_frames_per_batch", envs * horizon)
    per_batch = config.collected_frames_per_batch(algorithm.on_policy())
    config.on_policy_minibatch_size = min(config.on_policy_minibatch_size, per_batch)
    every = run.eval_every_frames or config.evaluation_interval
    config.evaluation_interval = max(per_batch, every // per_batch * per_batch)
    if run.frames is not None:
        config.max_n_frames = max(per_batch, run.frames // per_batch * per_batch)

    start = time.perf_counter()
    deadline = Deadline(None if run.minutes is None else start + 60 * run.minutes)
    experiment = Experiment(
        task=UplinkTask(
            Path(run.scenario).stem,
            {"scenario": run.scenario, "scheme": run.scheme, **recipe.get("task", {})},
        ),
        algorithm_config=algorithm,
        model_config=model,
        critic_model_config=critic,
        seed=run.seed,
        config=config,
        callbacks=[deadline],
    )
    try:
        experiment.run()
    except TimeUp:
        log(f"{run.minutes:g} minutes spent; the policy of the last update is exported")
    wall = time.perf_counter() - start
    training = {
        "library": f"benchmarl {benchmarl.__version__}",
        "algorithm": run.algorithm,
        "model": f"gru {gru} + mlp" if gru else "mlp",
        "seed": run.seed,
        "threads": run.threads,
        "frames": int(experiment.total_frames),
        "recipe": recipe,
        "wall_s": wall,
        "command": "python -m experiments.benchmarl " + " ".join(sys.argv[1:]),
    }
    path = out / "policy.pt"
    export_mlp_policy(experiment, scenario, run.scheme, training, path, run.decision)
    log(f"{run.algorithm}: {experiment.total_frames:,} slots in {wall / 60:.1f} min -> {path}")
    return path, experiment


def export_mlp_policy(
    experiment, scenario, scheme: str, training: dict, path: Path, decide: str
) -> None:
    """Each group's trained agents (BenchMARL's `Mlp`, or its `Gru` with the MLP after it: one
    network shared in the group, or one per agent) as `marl.onboard.MlpPolicy`'s numpy
    layers, deciding by `decide` on its outputs (logits or Q-values)."""
    from benchmarl.models.gru import Gru
    from benchmarl.models.mlp import Mlp

    from marl.onboard import save_mlp_policy

    config = experiment.model_config
    activation = getattr(config, "mlp_activation_class", None) or config.activation_class
    groups = {}
    for group in experiment.group_map:
        actor = experiment.algorithm.get_policy_for_loss(group)
        (model,) = [m for m in actor.modules() if isinstance(m, (Mlp, Gru))]
        mlp = model.mlp
        groups[group] = {"layers": _layers(mlp.params), "shared": bool(mlp.share_params)}
        if isinstance(model, Gru):
            cell = model.gru.params["grus", "0"].detach().cpu()
            groups[group]["gru"] = [
                cell[k].numpy() for k in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")
            ]
    save_mlp_policy(path, scenario, scheme, groups, activation.__name__.lower(), training, decide)


def _layers(params) -> list:
    """[(W, b)] of a torchrl multi-agent MLP's parameters, in layer order."""
    params = params.detach().cpu()
    names = sorted({key[0] for key in params.keys(True, True)}, key=int)
    return [(params[n, "weight"].numpy(), params[n, "bias"].numpy()) for n in names]


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.benchmarl", description=__doc__.split("\n\n")[0]
    )
    add_fields(
        parser,
        BenchmarlRun,
        types={
            "minutes": float,
            "frames": int,
            "envs": int,
            "eval_every_frames": int,
            "config": str,
            "decide": str,
        },
        choices={"algorithm": ALGORITHMS},
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")
    args = parser.parse_args(argv)
    run = BenchmarlRun(**{f.name: getattr(args, f.name) for f in dataclasses.fields(BenchmarlRun)})
    try:
        import benchmarl  # noqa: F401
    except ImportError:
        raise ValueError(
            "BenchMARL is not installed: pip install -e '.[benchmarl]' (./run.sh setup does)"
        ) from None
    path, _ = train(run, log=lambda line: print(line, file=sys.stderr, flush=True))
    if args.json:
        print(json.dumps({"policy": str(path)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
