"""Command-line plumbing shared by every entry point (`python -m env.evaluate`, `marl.train`,
`solvers.bcd_sca`, ...): one clear line and exit 2 on bad input, seed lists, metric reports.
The model packages themselves never need it."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # this module stays light: --help must answer without loading torch
    from env.plan import Metrics

# Errors that mean "the user's input is wrong", reported as one line, never a traceback
# (ScenarioError, PlanError, CheckpointError and RunDirError are ValueErrors).
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError)


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default where it has one worth showing."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.required or action.default in (None, False, argparse.SUPPRESS):
            return action.help or ""
        return super()._get_help_string(action) or ""


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reports a bad argument as a single line on stderr (exit status 2) and
    shows each option's default in --help."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def run_cli(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None) -> int:
    """Run `main`, turning a user error into `prog: error: ...` on stderr and exit status 2."""
    try:
        return main(argv)
    except USER_ERRORS as exc:
        prog = sys.argv[0].rsplit("/", 1)[-1] if sys.argv and sys.argv[0] else "uav-uplink"
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def training_budget(
    minutes: float | None, episodes: int | None, default_minutes: float
) -> tuple[float | None, int | None]:
    """The (--budget-minutes, --budget-episodes) pair of a command that trains, checked:
    minutes by default, each one > 0 (`experiments.curves`, `experiments.sweep`)."""
    if minutes is None and episodes is None:
        minutes = default_minutes
    if minutes is not None and not minutes > 0:
        raise ValueError(f"--budget-minutes: must be > 0, got {minutes}")
    if episodes is not None and episodes < 1:
        raise ValueError(f"--budget-episodes: must be >= 1, got {episodes}")
    return minutes, episodes


def parse_seeds(text: str) -> list[int]:
    """'0-9' -> [0..9], '1,4,7' -> [1,4,7], '3' -> [3]."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part.strip()[1:]:
                low, high = part.split("-", 1)
                seeds.extend(range(int(low), int(high) + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(f"--seeds: expected e.g. '0-9' or '1,4,7', got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds: expected non-negative seeds, got {text!r}")
    return seeds


def add_policy_and_layouts(parser: argparse.ArgumentParser) -> None:
    """The options of a command that plays policies on evaluation layouts: --checkpoint C,
    --local-rule or --policy [NAME=]TARGET ..., --scenario, --episodes N and --seed K
    (layouts K..K+N-1), --json."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--checkpoint",
        help="a checkpoint of marl.train (checkpoints/*.pt), marl.ensemble or marl.distill",
    )
    source.add_argument(
        "--local-rule",
        action="store_true",
        help="play the local rule (policies.local_rule, TAPC) instead of a checkpoint",
    )
    source.add_argument(
        "--policy",
        action="append",
        metavar="[NAME=]TARGET",
        help="a distributed policy (repeatable): 'rule', a checkpoint .pt, or MODULE:FACTORY "
        "with MODULE a module or a .py file and FACTORY(scenario) -> policy (docs/usage.md); "
        "NAME names its row",
    )
    parser.add_argument(
        "--scenario", default="scenarios/paper.yaml", help="scenario YAML (physics and scoring)"
    )
    parser.add_argument("--episodes", type=int, default=20, help="layouts to play, one each")
    parser.add_argument("--seed", type=int, default=1000, help="first layout seed (eval stream)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def layout_seeds(args: argparse.Namespace) -> list[int]:
    """The evaluation layouts of `add_policy_and_layouts`' options, checked."""
    if args.episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    return list(range(args.seed, args.seed + args.episodes))


def format_metrics(metrics: Metrics) -> str:
    """A short human-readable report of one plan's metrics."""
    lines = [
        f"fairness-weighted throughput  {metrics.fairness_weighted_gbit:10.3f} Gbit",
        f"total throughput              {metrics.total_gbit:10.3f} Gbit",
        f"Jain index (last slot, mean)  {metrics.final_jain:10.4f} {metrics.mean_jain:8.4f}",
        "per-GU throughput (Gbit)      "
        + " ".join(f"{g:.2f}" for g in metrics.user_throughput_gbit),
        f"collisions                    {metrics.collisions:10d}",
    ]
    if metrics.violations:
        lines.append(f"violations ({len(metrics.violations)}):")
        lines += [f"  - {v}" for v in metrics.violations]
    else:
        lines.append("violations                          none")
    return "\n".join(lines)


def field_help(kind: type) -> dict[str, str]:
    """The docstring under each field of a config dataclass, for --help."""
    import ast
    import inspect

    try:
        path = inspect.getsourcefile(kind)
    except (TypeError, OSError):
        # A class of a module run as __main__ under runpy: its methods still name the file.
        path = next(v.__code__.co_filename for v in vars(kind).values() if inspect.isfunction(v))
    tree = ast.parse(Path(path).read_text())
    node = next(
        n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == kind.__name__
    )
    out = {}
    for field, doc in zip(node.body, node.body[1:], strict=False):
        if isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr):
            if isinstance(doc.value, ast.Constant) and isinstance(doc.value.value, str):
                out[field.target.id] = " ".join(doc.value.value.split())
    return out


def add_fields(
    section: argparse._ActionsContainer,
    kind: type,
    prefix: str = "",
    types: dict[str, type] | None = None,
    choices: dict[str, Sequence[str]] | None = None,
    defaults_in_help: bool = False,
    exclude: Sequence[str] = (),
) -> None:
    """One flag per field of the config dataclass `kind` (`--prefix-field-name`), its help the
    field's docstring; a bool is `--x/--no-x`. `types` gives the type of a field whose default
    is None, and a field without a default is a required flag. With `defaults_in_help` no
    default is set (a flag not given is absent from the parsed namespace, as under
    `argument_default=SUPPRESS`) and the help states it instead."""
    helps = field_help(kind)
    for field in dataclasses.fields(kind):
        if field.name in exclude:
            continue
        default = field.default
        options: dict = {"dest": field.name, "help": helps.get(field.name, "")}
        if default is dataclasses.MISSING:
            options.update(required=True, type=(types or {}).get(field.name, str))
        elif defaults_in_help:
            options["help"] += f" (default: {default})"
        else:
            options["default"] = default
        if isinstance(default, bool):
            options["action"] = argparse.BooleanOptionalAction
        elif default is not dataclasses.MISSING:
            options["type"] = (types or {}).get(field.name, type(default))
            if field.name in (choices or {}):
                options["choices"] = choices[field.name]
        section.add_argument("--" + prefix + field.name.replace("_", "-"), **options)


def write_atomic(path: str | Path, text: str) -> None:
    """Write `text` whole or not at all, whatever kills the process."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def csv_text(rows: list[dict]) -> str:
    """Rows as CSV text, the columns the union of the rows' keys in the order first met."""
    buffer = io.StringIO()
    writer = csv.DictWriter(
        buffer, list(dict.fromkeys(k for row in rows for k in row)), lineterminator="\n"
    )
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()
