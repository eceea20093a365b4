"""Centralized training (Algorithm 1):

    python -m marl.train --config configs/NAME.yaml [--seed S] [--minutes M] [--run-dir DIR]
        [--any-setting VALUE ...] [--overwrite]
    python -m marl.train --resume RUN_DIR [--minutes M | --episodes N]

A recipe file (`configs/*.yaml`) names the settings it changes from the defaults; a flag
overrides the file, and every field of `marl.config.TrainConfig` is a flag. `--resume` reads
every setting back from the run's checkpoint: only the budget, the hardware and the
checkpoint interval may be given again (and --average-from-slots before averaging has begun).

Episodes are played on layouts of the training stream (`env.layouts`), snapshots scored on
the validation stream, so no layout any evaluation names is ever trained on. Writes
`checkpoint.pt` (atomically, every few minutes, at the end and on SIGINT/SIGTERM), `best.pt`
(the snapshot with the best validation score so far), TensorBoard scalars (`charts/`,
`losses/`) and `metrics.csv` into the run directory. Each checkpoint holds the resolved
settings and the recipe file and flags they came from. The replay buffer is not
checkpointed: a resumed run refills it before updating again.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cli import ArgumentParser, add_fields, run_cli
from marl.config import (
    GROUPS,
    RESUME_MAY_CHANGE,
    TrainConfig,
    field_group,
    flag_name,
    flat_settings,
    load_recipe,
)

# What a resumed run may be given again (its directory is the one it resumes in).
RESUME_FLAGS = tuple(name for name in RESUME_MAY_CHANGE if name != "run_dir")


def build_parser() -> argparse.ArgumentParser:
    """Every setting as a flag; a flag not given is absent from the parsed namespace, so the
    recipe (or the resumed run) supplies it."""
    parser = ArgumentParser(
        prog="python -m marl.train",
        description=__doc__.split("\n\n")[0],
        argument_default=argparse.SUPPRESS,
    )
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="a recipe (configs/*.yaml): its settings replace the defaults below",
    )
    parser.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR (or a copy of it) with the settings it was started "
        f"with; only {', '.join(flag_name(n) for n in RESUME_FLAGS)} and, before averaging has "
        "begun, --average-from-slots may be given",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace a run already in --run-dir"
    )
    for group, kind in GROUPS.items():
        prefix = "input-" if group == "inputs" else ""
        types = {"episodes": int, "minutes": float}
        add_fields(parser.add_argument_group(group), kind, prefix, types, defaults_in_help=True)
    return parser


def resumed_settings(run_dir: str, given: dict[str, Any]) -> dict[str, Any]:
    """The flat settings of the run in `run_dir`, with the flags a resume may change."""
    from marl.checkpoint import load_checkpoint, settings_of

    fixed = [n for n in given if n not in (*RESUME_FLAGS, "average_from_slots")]
    if fixed:
        flags = ", ".join(flag_name(n, field_group(n)) for n in fixed)
        raise ValueError(
            f"--resume: {flags} cannot change in a resumed run (it keeps its own settings); "
            "start a new --run-dir to change them"
        )
    path = Path(run_dir) / "checkpoint.pt"
    if not path.is_file():
        raise ValueError(f"--resume: {run_dir!r} holds no checkpoint.pt to resume")
    data = load_checkpoint(path)
    saved = settings_of(data["config"]).to_dict()
    settings = {**flat_settings(saved), **given, "run_dir": run_dir}
    done, spent = data.get("counters", {}), []
    episodes, minutes = settings["episodes"], settings["minutes"]
    if episodes is not None and done.get("episodes", 0) >= episodes:
        spent.append(f"{done['episodes']:,} of --episodes {episodes:,}")
    if minutes is not None and done.get("wall_s", 0) >= 60 * minutes:
        spent.append(f"{done['wall_s'] / 60:.1f} of --minutes {minutes}")
    if spent:
        raise ValueError(
            f"--resume: the run in {run_dir!r} has spent its budget ({'; '.join(spent)}); "
            "give a larger --minutes or --episodes"
        )
    return settings


def main(argv: Sequence[str] | None = None) -> int:
    given = vars(build_parser().parse_args(argv))
    recipe_file, resume = given.pop("config", None), given.pop("resume", None)
    overwrite = given.pop("overwrite", False)
    if resume and (recipe_file or overwrite):
        raise ValueError("--resume: give it alone (the run keeps its own settings and files)")
    if resume:
        settings = resumed_settings(resume, given)
    else:
        recipe = load_recipe(recipe_file) if recipe_file else {}
        settings = flat_settings(recipe) | given
    config = TrainConfig.flat(**settings)
    run = config.run
    if run.episodes is None and run.minutes is None:
        raise ValueError("give a budget: --episodes N or --minutes M (or a recipe that has one)")
    # Imported after parsing: --help and argument errors answer without loading torch.
    import torch

    from marl.trainer import Trainer

    if run.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device: {run.device!r} requested but CUDA is not available")
    flags = list(sys.argv[1:] if argv is None else argv)
    trainer = Trainer(
        config, bool(resume), overwrite, recipe={"file": recipe_file or "", "flags": flags}
    )
    summary = trainer.run()
    print(
        ("interrupted: " if summary["interrupted"] else "")
        + f"trained {summary['episodes']} episodes, {summary['updates']} updates in "
        f"{summary['wall_s']:.0f} s; last evaluation {summary['eval_gamma_f_gbit']:.2f} Gbit; "
        f"checkpoint {Path(run.run_dir) / 'checkpoint.pt'}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
