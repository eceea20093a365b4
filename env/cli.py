"""Command-line plumbing shared by every entry point: one clear line and exit 2 on bad input."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from env.plan import PlanError
from env.scenario import ScenarioError

# Errors that mean "the user's input is wrong", reported as one line, never a traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (ScenarioError, PlanError, ValueError, OSError)


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reports a bad argument as a single line on stderr (exit status 2)."""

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
