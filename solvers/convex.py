"""Solving one convex block with Clarabel: timing, statuses and recovery from failures.

On a `SolverError` or a non-optimal status the block is retried with safer Clarabel settings;
if that fails too the caller keeps its previous iterate. Every attempt is recorded.
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import cvxpy as cp

# Clarabel stopped with InsufficientProgress in some rounds when powers went near zero in a
# prototype; a shorter interior-point step removed it, so it is the first setting we use.
DEFAULT_SETTINGS = {"max_step_fraction": 0.9}
SAFE_SETTINGS = {
    "max_step_fraction": 0.8,
    "tol_gap_abs": 1e-7,
    "tol_gap_rel": 1e-7,
    "max_iter": 400,
}
_OK = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


@dataclasses.dataclass
class BlockStats:
    """What happened to the solves of one kind of block over a run."""

    solves: int = 0
    recoveries: int = 0  # a failed attempt followed by a successful retry
    failures: int = 0  # both attempts failed: the previous iterate was kept
    compile_s: float = 0.0  # cvxpy canonicalization (wall time of solve() minus Clarabel)
    solve_s: float = 0.0  # Clarabel's own time
    wall_s: float = 0.0  # building the problem + compile + solve
    statuses: dict[str, int] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def solve(problem: cp.Problem, stats: BlockStats, built_at: float) -> bool:
    """Solve with Clarabel; retry once with safer settings. True when a solution is usable."""
    stats.solves += 1
    ok = False
    for attempt, settings in enumerate((DEFAULT_SETTINGS, SAFE_SETTINGS)):
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                # An inaccurate solution is recorded in the statuses rather than warned about.
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=cp.CLARABEL, **settings)
            status = problem.status
        except cp.error.SolverError:
            status = "solver_error"
        elapsed = time.perf_counter() - start
        solver_time = (problem.solver_stats.solve_time or 0.0) if problem.solver_stats else 0.0
        stats.solve_s += solver_time
        stats.compile_s += max(elapsed - solver_time, 0.0)
        stats.statuses[status] = stats.statuses.get(status, 0) + 1
        if status in _OK and problem.value is not None:
            ok = True
            stats.recoveries += attempt
            break
    if not ok:
        stats.failures += 1
    stats.wall_s += time.perf_counter() - built_at
    return ok
