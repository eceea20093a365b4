"""One sweep task, run anywhere (a pool worker or a Ray worker), and the folder of results.

`run_task` is a pure function of (task, context) that returns its result as a JSON-ready
dict; it writes nothing but MARL's own run directory. The driver stores each result with
`write_result`, atomically (a temporary file renamed over the name), so a result on disk is
always whole and a killed sweep loses only the tasks that were running.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
import os
import socket
import statistics
import time
from pathlib import Path
from typing import Any

import yaml

from cli import write_atomic
from experiments.sweep_grid import FIGURES, Task

TASKS_DIR = "tasks"
RUNS_DIR = "runs"


@dataclasses.dataclass(frozen=True)
class SweepContext:
    """What every task needs besides itself (picklable, so it travels to any worker)."""

    scenario: dict[str, Any]  # the base scenario's keys; each point overrides a few
    layouts: tuple[int, ...]  # the evaluation layouts (seeds of the eval stream)
    budget_minutes: float | None  # MARL's training budget (one of the two)
    budget_episodes: int | None
    out: str  # the sweep folder; MARL's run directories go under it

    def budget(self) -> dict[str, Any]:
        return {"budget_minutes": self.budget_minutes, "budget_episodes": self.budget_episodes}


def point_scenario(task: Task, context: SweepContext):
    from env.scenario import from_dict

    return from_dict({**context.scenario, **FIGURES[task.figure].point(task.value)})


def _layout_row(seed: int, metrics) -> dict[str, Any]:
    return {
        "seed": seed,
        "fairness_weighted_gbit": metrics.fairness_weighted_gbit,
        "total_gbit": metrics.total_gbit,
        "final_jain": metrics.final_jain,
        "violations": len(metrics.violations),
    }


def _solver(task: Task, scenario) -> dict[str, Any]:
    from solvers.bcd import solve_scenario
    from solvers.bound import certified_bound
    from solvers.schemes import rules_of
    from solvers.settings import SolverSettings

    sc = scenario.replace(seed=task.seed)
    # The solver's defaults, its restarts refined in this process: a task has one CPU.
    settings = SolverSettings(scheme=task.scheme, workers=1)
    result = solve_scenario(sc, settings)
    bound = certified_bound(sc, rules_of(task.scheme).spectrum, certifies=result.metrics)
    return {
        "layouts": [_layout_row(task.seed, result.metrics)],
        "solver_settings": dataclasses.asdict(settings),
        "bound_gbit": bound.gbit,
        "bound_kind": bound.kind,
        # The solver's powers are continuous in [0, Pmax], a relaxation of the b levels.
        "power": "continuous",
    }


def _hover(task: Task, scenario) -> dict[str, Any]:
    from env import evaluate_plan
    from policies.reference import hover_at_centres_plan
    from solvers.schemes import rules_of

    sc = scenario.replace(seed=task.seed)
    # Nearest (= largest-gain) association at Pmax obeys every scheme's rules; FDMA-TAC only
    # changes the spectrum.
    plan = dataclasses.replace(hover_at_centres_plan(sc), spectrum=rules_of(task.scheme).spectrum)
    return {"layouts": [_layout_row(task.seed, evaluate_plan(sc, plan))]}


def _rule(task: Task, scenario) -> dict[str, Any]:
    from marl.execution import local_rule_plans

    ((_, _, metrics),) = local_rule_plans(scenario, [task.seed], scheme=task.scheme)
    return {"layouts": [_layout_row(task.seed, metrics)]}


def _marl(task: Task, scenario, context: SweepContext) -> dict[str, Any]:
    """Train HC-QMIX (the paper's method, as `experiments.curves`) at this point for
    the budget, from scratch, then score it by distributed execution on the sweep's layouts."""
    from env.scenario import to_dict
    from experiments.curves import PAPER_METHOD, train_args
    from marl import train
    from marl.execution import load_policy, rollout_plans

    run_dir = Path(context.out) / RUNS_DIR / task.key
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario_path = run_dir / "scenario.yaml"
    scenario_path.write_text(yaml.safe_dump(to_dict(scenario), sort_keys=False))
    budget = (
        ["--minutes", str(context.budget_minutes)]
        if context.budget_minutes is not None
        else ["--episodes", str(context.budget_episodes)]
    )
    argv = train_args(
        PAPER_METHOD, "hc_qmix", task.scheme, "--scenario", str(scenario_path),
        "--seed", str(task.seed), "--run-dir", str(run_dir), "--overwrite", *budget,
    )  # fmt: skip
    # A task killed mid-training starts again from scratch (--overwrite): its result then
    # depends only on its settings, as an uninterrupted sweep's would.
    with (
        open(run_dir / "train.log", "w") as log,
        contextlib.redirect_stdout(log),
        contextlib.redirect_stderr(log),
    ):
        train.main(argv)
    policy = load_policy(run_dir / "checkpoint.pt")
    results = rollout_plans(policy, scenario, list(context.layouts))
    return {
        "layouts": [_layout_row(sc.seed, m) for sc, _, m in results],
        "training": {
            "episodes": int(policy.counters.get("episodes", 0)),
            "minutes": policy.counters.get("wall_s", 0.0) / 60,
            "checkpoint": str(run_dir / "checkpoint.pt"),
        },
    }


def run_task(task: Task, context: SweepContext) -> dict[str, Any]:
    """Run one task and return its result (raises on failure; the backend records it)."""
    start = time.perf_counter()
    scenario = point_scenario(task, context)
    if task.method == "solver":
        body = _solver(task, scenario)
    elif task.method == "hover":
        body = _hover(task, scenario)
    elif task.method == "rule":
        body = _rule(task, scenario)
    else:
        body = _marl(task, scenario, context)
    return {
        **dataclasses.asdict(task),
        "key": task.key,
        "status": "ok",
        **body,
        "wall_s": time.perf_counter() - start,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "finished_at": datetime.datetime.now(datetime.timezone.utc).isoformat(),
    }


def failed_result(task: Task, error: str, attempts: int) -> dict[str, Any]:
    return {
        **dataclasses.asdict(task),
        "key": task.key,
        "status": "failed",
        "error": error,
        "attempts": attempts,
        "finished_at": datetime.datetime.now(datetime.timezone.utc).isoformat(),
    }


def mean_of(result: dict[str, Any], metric: str) -> float:
    return statistics.mean(row[metric] for row in result["layouts"])


# ------------------------------------------------------------------------ the results folder
def write_result(out: str | Path, result: dict[str, Any]) -> Path:
    """Store one result under OUT/tasks/, atomically."""
    path = Path(out) / TASKS_DIR / f"{result['key']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(result, indent=1))
    return path


def load_results(out: str | Path) -> dict[str, dict[str, Any]]:
    """Every stored result of the folder by task key (half-written temporaries are ignored)."""
    folder = Path(out) / TASKS_DIR
    results = {}
    for path in sorted(folder.glob("*.json")) if folder.exists() else []:
        data = json.loads(path.read_text())
        results[data["key"]] = data
    return results
