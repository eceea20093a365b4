"""Command-line plumbing shared by every entry point (`python -m env.evaluate`, `marl.train`,
`solvers.bcd_sca`, ...): one clear line and exit 2 on bad input, seed lists, metric reports.
The model packages themselves never need it."""

from __future__ import annotations

import argparse
import csv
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

    tree = ast.parse(inspect.getsource(kind))
    body = tree.body[0].body
    out = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr):
            if isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
                out[node.target.id] = " ".join(nxt.value.value.split())
    return out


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
