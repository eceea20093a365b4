"""The solver's settings: light to import, so the command line can parse and answer --help
before loading the solver."""

from __future__ import annotations

import dataclasses

# Association heuristics (`solvers.association`) and surrogates (`solvers.power`).
ASSOCIATIONS = ("visit", "pf", "nearest")
SURROGATES = ("pf", "maxmin", "alpha2")


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """BCD/SCA options; the defaults are the best measured on the paper scenario."""

    # nearest was best on seeds 0-9 of the paper scenario (benchmarks/solver_runtime.py).
    association: str = "nearest"  # nearest | pf | visit
    surrogate: str = "pf"  # pf (proportional fairness) | maxmin | alpha2 (alpha-fair, alpha=2)
    max_rounds: int = 4
    tol: float = 1e-3  # stop when the surrogate improves by less than this, relatively
    # Rounds of refinement on Gamma_f itself after BCD (solvers.refine: exact scheduling and a
    # projected gradient); 0 = BCD/SCA alone, the solver before refinement.
    refine_rounds: int = 8

    def __post_init__(self) -> None:
        if self.association not in ASSOCIATIONS:
            raise ValueError(
                f"--association: unknown value {self.association!r}; "
                f"allowed: {', '.join(ASSOCIATIONS)}"
            )
        if self.surrogate not in SURROGATES:
            raise ValueError(
                f"--surrogate: unknown value {self.surrogate!r}; allowed: {', '.join(SURROGATES)}"
            )
        if self.max_rounds < 0:
            raise ValueError(f"--max-rounds: must be >= 0, got {self.max_rounds}")
        if not self.tol >= 0:
            raise ValueError(f"--tol: must be >= 0, got {self.tol}")
        if self.refine_rounds < 0:
            raise ValueError(f"--refine-rounds: must be >= 0, got {self.refine_rounds}")
