"""Block coordinate descent over SCA power and trajectory blocks with a heuristic
association, scored by the env's evaluator (`python -m solvers.bcd_sca` is its command line).

Each round re-derives the association from the current trajectory, takes one SCA step on the
powers (`solvers.power`) and one on the trajectory (`solvers.trajectory`), and scores the plan
with `env.evaluate_plan`. The plan kept is the best one by the evaluator's Gamma_f, never by
the surrogate.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np
import torch

from env import Metrics, Plan, Scenario, evaluate_plan
from policies.reference import cluster_users
from solvers.agent_space import agent_space_plan
from solvers.association import candidate_trajectories, matching, roaming_trajectories
from solvers.convex import BlockStats
from solvers.links import LinkPlan, link_rates, project_feasible
from solvers.power import power_step, true_objective
from solvers.refine import exact_value, refine
from solvers.schemes import rules_of
from solvers.settings import SolverSettings
from solvers.trajectory import trajectory_step

# The largest problem one solve takes on (horizon x num_uavs trajectory points, each with its
# links): about 13x the paper's 600, and 13x the largest benchmark scenario's (u5m10) 1500.
MAX_UAV_SLOTS = 20_000


class SolverInputError(ValueError):
    """A scenario the solver cannot plan (too large, or no feasible start)."""


@dataclasses.dataclass
class RoundLog:
    round: int
    surrogate: float  # the surrogate's objective on the true rates of the round's iterate
    fairness_weighted_gbit: float  # the evaluator's Gamma_f (its total under sum_rate)
    seconds: float
    # bcd (a power and a trajectory step), refine (solvers.refine) or agents (a round in the
    # agents' action space, solvers.agent_space)
    block: str = "bcd"
    start: int = 0  # the start a refinement round refined: 0 BCD's plan, then the restarts


@dataclasses.dataclass
class SolverResult:
    plan: Plan
    metrics: Metrics
    links: LinkPlan  # the plan as the solver holds it (trajectory, matching, powers)
    initial_name: str
    initial_metrics: Metrics
    rounds: list[RoundLog]
    blocks: dict[str, BlockStats]
    wall_s: float
    # With --action-space agents, the relaxed plan the agents' one was made from.
    relaxed_plan: Plan | None = None
    relaxed_metrics: Metrics | None = None

    def stats(self) -> dict:
        compile_s = sum(b.compile_s for b in self.blocks.values())
        solve_s = sum(b.solve_s for b in self.blocks.values())
        return {
            "rounds": len(self.rounds),
            "wall_s": self.wall_s,
            "compile_s": compile_s,
            "clarabel_s": solve_s,
            "initial": self.initial_name,
            "initial_fairness_weighted_gbit": self.initial_metrics.fairness_weighted_gbit,
            "blocks": {name: b.to_dict() for name, b in self.blocks.items()},
            "recoveries": sum(b.recoveries for b in self.blocks.values()),
            "failures": sum(b.failures for b in self.blocks.values()),
            "history": [dataclasses.asdict(r) for r in self.rounds],
            **(
                {"relaxed_fairness_weighted_gbit": self.relaxed_metrics.fairness_weighted_gbit}
                if self.relaxed_metrics
                else {}
            ),
        }


def surrogate_value(scenario: Scenario, links: LinkPlan, users: np.ndarray, kind: str) -> float:
    """The surrogate objective on true rates; Phi_m = GU m's nats/Hz summed over slots."""
    nats = link_rates(scenario, links, users) / scenario.bandwidth * np.log(2.0)
    per_user = nats.sum(0)
    has_link = ((links.served >= 0) & (links.power > 0)).any()
    return true_objective(per_user[per_user > 0], kind) if has_link else -np.inf


def _rematch(kind: str, scenario: Scenario, links: LinkPlan, users, owner) -> LinkPlan:
    """Re-derive the matching on the current trajectory; links that change start at Pmax."""
    return links.with_matching(matching(kind, scenario, links.uav_xy, users, owner))


def restart_plans(
    scenario: Scenario,
    settings: SolverSettings,
    rules,
    initial: dict[str, np.ndarray],
    uav_start: np.ndarray,
    users: np.ndarray,
    owner: np.ndarray,
) -> list[LinkPlan]:
    """`settings.restarts` diverse starts: one roaming UAV per start while the others hover
    over a GU each (`roaming_trajectories`), then BCD's candidate initial trajectories
    `initial`, then cycles over random partitions of the GUs among the UAVs (seeded by the
    layout seed)."""
    starts: list[LinkPlan] = []
    rng = np.random.default_rng(scenario.seed)
    candidates = [*roaming_trajectories(scenario, uav_start, users), *initial.values()]
    while len(starts) < settings.restarts:
        if candidates:
            xy = candidates.pop(0)
        else:
            partition = rng.integers(0, scenario.num_uavs, scenario.num_users)
            xy = candidate_trajectories(scenario, uav_start, users, partition)["cycle-10"]
        served = matching(settings.association, scenario, xy, users, owner)
        starts.append(
            rules.rematch(scenario, LinkPlan(xy, served, np.where(served >= 0, 1.0, 0.0)), users)
        )
    return starts


def _refine_job(job: tuple) -> tuple[LinkPlan, bool, list[tuple[float, float]]]:
    """Refine one start: (its plan, converged, each round's (Gamma_f in Gbit, seconds))."""
    rounds: list[tuple[float, float]] = []
    links, converged = refine(*job[:6], lambda k, value, s: rounds.append((value, s)), job[6])
    return links, converged, rounds


def _one_thread() -> None:
    torch.set_num_threads(1)  # one core per worker


class StartRefiner:
    """Refines a solve's starts (BCD's plan and the restarts) on Gamma_f: every start for
    `prune_rounds` rounds, then only the best `survivors` of them (by Gamma_f) on to
    `refine_rounds` (with prune_rounds = 0 every start goes to the end); a start refined
    further is refined exactly as if it had never paused. The work runs in a process pool of
    `workers` when there are several starts, else here; the restarts' first rounds are handed
    to the pool as soon as they are known (`begin`), so that they run beside BCD."""

    def __init__(self, scenario, uav_start, users, rules, settings: SolverSettings, deadline):
        self.scenario, self.uav_start, self.users, self.rules = scenario, uav_start, users, rules
        self.deadline, self.settings, total = deadline, settings, settings.refine_rounds
        self.first = min(settings.prune_rounds, total) if settings.prune_rounds else total
        self.pool = None

    def __enter__(self) -> StartRefiner:
        return self

    def __exit__(self, kind, *exc) -> None:
        if self.pool is not None:
            # On an error, no waiting for the rounds still running in the workers.
            self.pool.shutdown(wait=kind is None, cancel_futures=True)

    def _job(self, links: LinkPlan, rounds: int) -> tuple:
        return (self.scenario, links, self.uav_start, self.users, rounds, self.rules, self.deadline)

    def _submit(self, jobs: list[tuple]) -> Callable[[], list]:
        """Start refining `jobs`; a function returning their results in order."""
        if self.pool is None:
            return lambda: [_refine_job(job) for job in jobs]
        futures = [self.pool.submit(_refine_job, job) for job in jobs]
        return lambda: [f.result() for f in futures]

    def begin(self, restarts: list[LinkPlan]) -> None:
        """Set the restarts' first rounds going."""
        if self.settings.workers > 1 and restarts:
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(self.settings.workers, initializer=_one_thread)
        self.early = self._submit([self._job(start, self.first) for start in restarts])

    def finish(
        self, bcd_plan: LinkPlan, report: Callable[[int, int, list[tuple[float, float]]], None]
    ) -> list[LinkPlan]:
        """Every start's last plan, BCD's first; `report(start, its first round, [(Gamma_f,
        seconds)] of its rounds)` as they come back. The survivors go on one round at a time,
        side by side in the pool, so that each round is reported when it ends."""
        total = self.settings.refine_rounds
        results = self._submit([self._job(bcd_plan, self.first)])() + self.early()
        plans = [links for links, _, _ in results]
        for i, (_, _, rounds) in enumerate(results):
            report(i, 1, rounds)
        value = [
            exact_value(self.scenario, p, self.uav_start, self.users, self.rules)[0] for p in plans
        ]
        best = sorted(range(len(plans)), key=lambda i: -value[i])[: self.settings.survivors]
        going = [i for i in best if not results[i][1]]  # those not converged yet
        for k in range(self.first + 1, total + 1):
            if not going:
                break
            more = self._submit([self._job(plans[i], 1) for i in going])()
            still = []
            for i, (links, converged, rounds) in zip(going, more, strict=True):
                plans[i] = links
                report(i, k, rounds)
                if rounds and not converged:  # no round: the deadline has passed
                    still.append(i)
            going = still
        return plans


def solve_scenario(
    scenario: Scenario,
    settings: SolverSettings | None = None,
    progress: Callable[[RoundLog], None] | None = None,
) -> SolverResult:
    """Plan the whole episode of `scenario` (its layout known in advance) under the settings'
    scheme: BCD over SCA blocks, then refinement on Gamma_f (`solvers.refine`); the best plan
    by the evaluator, never one with a violation. No round starts after `time_limit`."""
    settings = settings or SolverSettings()
    size = scenario.horizon * scenario.num_uavs
    if size > MAX_UAV_SLOTS:
        raise SolverInputError(
            f"the solver plans at most {MAX_UAV_SLOTS:,} UAV-slots (horizon x num_uavs) per "
            f"solve; this scenario has {scenario.horizon} x {scenario.num_uavs} = {size:,}"
        )
    wall = time.perf_counter()
    uav_start, users = scenario.layout()
    owner = cluster_users(scenario, uav_start, users)
    blocks = {"power": BlockStats(), "trajectory": BlockStats()}
    rules = rules_of(settings.scheme, settings.objective)

    def score(links: LinkPlan) -> tuple[Plan, Metrics]:
        plan = rules.plan(scenario, links, uav_start, users)
        return plan, evaluate_plan(scenario, plan)

    # The start decides much of the result: try each candidate trajectory with the heuristic.
    best: tuple[float, str, LinkPlan, Plan, Metrics] | None = None
    initial = candidate_trajectories(scenario, uav_start, users, owner)
    for name, xy in initial.items():
        served = matching(settings.association, scenario, xy, users, owner)
        links = LinkPlan(xy, served, np.where(served >= 0, 1.0, 0.0))
        plan, metrics = score(links)
        if metrics.violations:
            continue
        if best is None or rules.score(metrics) > best[0]:
            best = (rules.score(metrics), name, links, plan, metrics)
    if best is None:
        raise SolverInputError(
            "no feasible initial trajectory: every candidate (hover at centres, cycles over "
            f"the GUs) brings two UAVs closer than min_distance = {scenario.min_distance:g} m"
        )
    _, initial_name, links, best_plan, best_metrics = best
    best_links, initial_metrics = links, best_metrics
    deadline = wall + settings.time_limit if settings.time_limit else math.inf
    with StartRefiner(scenario, uav_start, users, rules, settings, deadline) as refiner:
        if settings.refine_rounds:
            # The restarts do not depend on BCD: their first rounds run beside it.
            refiner.begin(
                restart_plans(scenario, settings, rules, initial, uav_start, users, owner)
            )
        rounds: list[RoundLog] = []
        previous = surrogate_value(scenario, links, users, settings.surrogate)
        # The SCA blocks model one shared band: FDMA-TAC is planned by the refinement alone.
        bcd_rounds = settings.max_rounds if rules.spectrum == "shared" else 0
        for k in range(1, bcd_rounds + 1):
            start = time.perf_counter()
            if start >= deadline:
                break
            if k > 1:
                links = _rematch(settings.association, scenario, links, users, owner)
            if rules.free_power:
                links = power_step(scenario, links, users, settings.surrogate, blocks["power"])
            links = trajectory_step(
                scenario, links, users, uav_start, settings.surrogate, blocks["trajectory"]
            )
            links.uav_xy = project_feasible(scenario, links.uav_xy, uav_start)
            links = rules.rematch(scenario, links, users)
            plan, metrics = score(links)
            value = surrogate_value(scenario, links, users, settings.surrogate)
            log = RoundLog(k, value, rules.score(metrics), time.perf_counter() - start)
            rounds.append(log)
            if progress:
                progress(log)
            if not metrics.violations and rules.score(metrics) > rules.score(best_metrics):
                best_links, best_plan, best_metrics = links.copy(), plan, metrics
            scale = max(abs(previous), 1e-12) if np.isfinite(previous) else 1.0
            if np.isfinite(previous) and (value - previous) / scale < settings.tol:
                break
            previous = value
        if settings.time_limit and not rounds and bcd_rounds:
            raise SolverInputError(
                f"--time-limit {settings.time_limit:g} s: over before the first round could start "
                f"(the initial plan took {time.perf_counter() - wall:.2f} s); give more time"
            )
        if settings.refine_rounds:
            base = len(rounds)

            def refined(start: int, first: int, logs: list[tuple[float, float]]) -> None:
                for k, (value, seconds) in enumerate(logs, first):
                    log = RoundLog(base + k, math.nan, value, seconds, "refine", start)
                    rounds.append(log)
                    if progress:
                        progress(log)

            for links in refiner.finish(best_links, refined):
                plan, metrics = score(links)
                if not metrics.violations and rules.score(metrics) > rules.score(best_metrics):
                    best_links, best_plan, best_metrics = links, plan, metrics
    result = SolverResult(
        best_plan,
        best_metrics,
        best_links,
        initial_name,
        initial_metrics,
        rounds,
        blocks,
        time.perf_counter() - wall,
    )
    if settings.action_space == "agents":
        base = len(rounds)

        def agents_round(k: int, value: float, seconds: float) -> None:
            log = RoundLog(base + k, math.nan, value, seconds, "agents")
            rounds.append(log)
            if progress:
                progress(log)

        links = agent_space_plan(scenario, best_links, rules, agents_round, deadline)
        plan, metrics = score(links)
        if metrics.violations:
            raise SolverInputError(
                "--action-space agents: no plan in the agents' action space was found without "
                "a violation: " + "; ".join(metrics.violations)
            )
        result = dataclasses.replace(
            result,
            plan=plan,
            metrics=metrics,
            links=links,
            relaxed_plan=best_plan,
            relaxed_metrics=best_metrics,
            wall_s=time.perf_counter() - wall,
        )
    return result
