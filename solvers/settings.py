"""The solver's settings: light to import, so the command line can parse and answer --help
before loading the solver."""

from __future__ import annotations

import dataclasses

from env.schemes import Scheme

# Association heuristics (`solvers.association`) and surrogates (`solvers.power`).
ASSOCIATIONS = ("visit", "pf", "nearest")
SCHEMES = Scheme.names()
SURROGATES = ("pf", "maxmin", "alpha2")
# Where the plan lives: the relaxation (any step up to V tau, any power in [0, Pmax]) or the
# agents' own actions (compass moves of V tau, the b power levels; solvers.agent_space).
ACTION_SPACES = ("relaxed", "agents")
# What a plan maximizes: Gamma_f (eq. (9)), or the total throughput (the sum rate: eq. (9)
# without the Jain weights, how close a plan comes to the certified bound's sum-rate side).
OBJECTIVES = ("gamma_f", "sum_rate")


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """BCD/SCA options; the defaults are the best measured on the paper scenario
    (docs/solver.md). `python -m solvers.bcd_sca` takes each field as a flag."""

    association: str = "nearest"
    """how each round matches GUs to UAVs (solvers.association: nearest, pf or visit)"""
    surrogate: str = "pf"
    """the fairness surrogate the convex blocks maximize: pf (proportional fairness), maxmin
    or alpha2 (alpha-fair, alpha = 2)"""
    max_rounds: int = 4
    """BCD rounds at most"""
    tol: float = 1e-3
    """stop when the surrogate improves by less than this, relatively"""
    refine_rounds: int = 8
    """rounds of refinement on Gamma_f itself after BCD (exact per-slot scheduling and a
    projected gradient, solvers.refine); 0 = BCD/SCA alone"""
    scheme: str = "tapc"
    """plan under this scheme's restrictions (docs/model.md, "Schemes")"""
    time_limit: float | None = None
    """seconds after which no new round starts; the best plan so far is kept"""
    restarts: int = 4
    """extra starts refined beside BCD's best plan: one roaming UAV per start while the others
    hover over a GU each, then BCD's candidate initial trajectories, then random partitions of
    the GUs among the UAVs; the best refined plan wins"""
    workers: int = 2
    """processes refining the starts at once (1 = in this process)"""
    prune_rounds: int = 1
    """refinement rounds every start gets; after them only the best `survivors` go on
    (0 = every start refined to the end)"""
    survivors: int = 2
    """starts refined past `prune_rounds`: the best by Gamma_f"""
    objective: str = "gamma_f"
    """gamma_f (eq. (9)) or sum_rate (the total throughput, Jain's index left out: how close a
    plan comes to the certified bound's sum-rate side)"""
    action_space: str = "relaxed"
    """relaxed (any step up to V tau, any power) or agents (the relaxed plan projected onto
    the agents' compass moves of V tau and b power levels, then refined there:
    solvers.agent_space)"""

    @property
    def processes(self) -> int:
        """Processes a solve keeps busy at once: the starts (BCD's plan and the restarts) are
        refined in a pool of `workers` when there are several."""
        return self.workers if self.restarts >= 1 and self.refine_rounds else 1

    def __post_init__(self) -> None:
        for flag, value, allowed in (
            ("--association", self.association, ASSOCIATIONS),
            ("--objective", self.objective, OBJECTIVES),
            ("--action-space", self.action_space, ACTION_SPACES),
            ("--surrogate", self.surrogate, SURROGATES),
            ("--scheme", self.scheme, SCHEMES),
        ):
            if value not in allowed:
                raise ValueError(f"{flag}: unknown value {value!r}; allowed: {', '.join(allowed)}")
        if self.max_rounds < 0:
            raise ValueError(f"--max-rounds: must be >= 0, got {self.max_rounds}")
        if not self.tol >= 0:
            raise ValueError(f"--tol: must be >= 0, got {self.tol}")
        if self.scheme in ("tpc", "tc") and self.association != "nearest":
            raise ValueError(
                f"--association {self.association}: under --scheme {self.scheme} every GU asks "
                "its largest-gain UAV; only nearest applies"
            )
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(f"--time-limit: must be > 0 seconds, got {self.time_limit}")
        if self.restarts < 0 or self.workers < 1:
            raise ValueError(
                f"--restarts must be >= 0 and --workers >= 1, got {self.restarts} and "
                f"{self.workers}"
            )
        if self.prune_rounds < 0 or self.survivors < 1:
            raise ValueError(
                f"--prune-rounds must be >= 0 and --survivors >= 1, got {self.prune_rounds} "
                f"and {self.survivors}"
            )
        if self.refine_rounds < 0:
            raise ValueError(f"--refine-rounds: must be >= 0, got {self.refine_rounds}")
