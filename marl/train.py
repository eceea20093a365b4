"""Centralized training (Algorithm 1): `python -m marl.train --scenario scenarios/paper.yaml
--algo hc_qmix --scheme tapc [--episodes N | --minutes M] [--num-envs K] [--seed S]
[--run-dir runs/NAME] [--resume] [--device cpu|cuda]` and every field of `TrainConfig`.

Episodes are played on layouts of the training stream (`env.layouts`), snapshots scored on
the validation stream, so no layout any evaluation names is ever trained on. Writes
`checkpoint.pt` (atomically, every few minutes, at the end and on SIGINT/SIGTERM), `best.pt`
(the snapshot with the best validation score so far), TensorBoard scalars (`charts/`,
`losses/`) and `metrics.csv` into the run directory. The replay buffer is not checkpointed:
a resumed run refills it before updating again.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from cli import ArgumentParser, field_help, run_cli
from marl.config import GROUPS, TrainConfig


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="python -m marl.train", description=__doc__.split("\n\n")[0])
    for group, kind in GROUPS.items():
        section = parser.add_argument_group(group)
        helps = field_help(kind)
        prefix = "input-" if group == "inputs" else ""
        for field in dataclasses.fields(kind):
            flag = "--" + prefix + field.name.replace("_", "-")
            default = field.default
            if isinstance(default, bool):
                section.add_argument(
                    flag,
                    dest=field.name,
                    action=argparse.BooleanOptionalAction,
                    default=default,
                    help=helps.get(field.name),
                )
                continue
            kind_of = {"episodes": int, "minutes": float}.get(field.name, type(default))
            section.add_argument(
                flag, dest=field.name, type=kind_of, default=default, help=helps.get(field.name)
            )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    config = TrainConfig.flat(**vars(args))
    run = config.run
    if run.episodes is None and run.minutes is None:
        raise ValueError("give a budget: --episodes N or --minutes M")
    # Imported after parsing: --help and argument errors answer without loading torch.
    import torch

    from marl.trainer import Trainer

    if run.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device: {run.device!r} requested but CUDA is not available")
    summary = Trainer(config).run()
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
