"""The grids of the paper's Figures 6-8 (Section 6.4) and the tasks of a sweep over one.

A task is one (swept value, scheme, method, seed): for the solver, the hover plan and the local
rule the seed is the evaluation layout it plans for; for MARL it is the training seed, and the
trained policy is scored on every evaluation layout of the sweep (the same layouts as the
other methods, never trained on). This module is light: the command line validates and lists
tasks without loading torch.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from env.schemes import Scheme

SCHEMES = Scheme.names()
METHODS = ("solver", "hover", "rule", "marl")
BACKENDS = ("local", "ray")


@dataclasses.dataclass(frozen=True)
class Figure:
    number: str
    parameter: str  # the scenario key swept
    values: tuple[float, ...]
    fixed: dict[str, Any]  # the keys the paper holds fixed for this figure
    xlabel: str
    note: str = ""

    def point(self, value: float) -> dict[str, Any]:
        """The scenario keys of one point (power levels scale with Pmax by construction:
        the b levels are {0, Pmax/(b-1), ..., Pmax})."""
        value = int(value) if self.parameter in ("num_uavs", "num_users") else float(value)
        return {**self.fixed, self.parameter: value}

    def schemes_at(self, value: float, schemes: tuple[str, ...]) -> tuple[str, ...]:
        """The schemes that mean something at this point: with one UAV there is neither
        interference nor a choice of UAV, so the paper shows TC alone (Section 6.4)."""
        if self.parameter == "num_uavs" and int(value) == 1:
            return tuple(s for s in schemes if s == "tc")
        return schemes


FIGURES = {
    "6": Figure(
        "6",
        "num_uavs",
        (1, 2, 3, 4, 5),
        {"num_users": 5},
        "number of UAVs U (M = 5 GUs)",
        "with one UAV only TC is shown, as in the paper",
    ),
    "7": Figure(
        "7",
        "num_users",
        (2, 4, 6, 8, 10),
        {"num_uavs": 2},
        "number of GUs M (U = 2 UAVs)",
        "the paper's text does not give its grid of M; this one is ours",
    ),
    "8": Figure(
        "8",
        "p_max",
        (0.1, 0.2, 0.3, 0.4, 0.5),
        {"num_uavs": 4, "num_users": 5},
        "maximum transmit power Pmax (W) (U = 4, M = 5)",
    ),
}


@dataclasses.dataclass(frozen=True)
class Task:
    figure: str
    parameter: str
    value: float
    scheme: str
    method: str
    seed: int

    @property
    def key(self) -> str:
        """A name unique within a sweep folder, usable as a file name."""
        return f"{self.parameter}={self.value:g}__{self.scheme}__{self.method}__seed{self.seed}"


def parse_list(flag: str, text: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    unknown = [x for x in items if x not in allowed]
    if unknown or not items:
        raise ValueError(
            f"{flag}: unknown value {', '.join(unknown) or repr(text)}; "
            f"allowed: {', '.join(allowed)} (comma-separated)"
        )
    return tuple(dict.fromkeys(items))


def parse_values(figure: Figure, text: str | None) -> tuple[float, ...]:
    """The swept values: the figure's grid, or the user's (`--values 1,2`)."""
    if text is None:
        return figure.values
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"--values: expected numbers such as '1,2,3', got {text!r}") from None
    if not values:
        raise ValueError(f"--values: expected numbers such as '1,2,3', got {text!r}")
    if figure.parameter != "p_max" and any(v != int(v) for v in values):
        raise ValueError(f"--values: {figure.parameter} takes integers, got {text!r}")
    return tuple(dict.fromkeys(values))


def build_tasks(
    figure: Figure,
    values: tuple[float, ...],
    schemes: tuple[str, ...],
    methods: tuple[str, ...],
    layouts: int,
    train_seeds: int,
) -> list[Task]:
    """Every task of the sweep, MARL's first: they are the longest, so a pool that starts them
    first finishes sooner."""
    tasks = []
    for method in sorted(methods, key=lambda m: m != "marl"):
        seeds = range(train_seeds if method == "marl" else layouts)
        for value in values:
            for scheme in figure.schemes_at(value, schemes):
                for seed in seeds:
                    tasks.append(Task(figure.number, figure.parameter, value, scheme, method, seed))
    return tasks
