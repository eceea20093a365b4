"""Figures 6-8 (Section 6.4): sweeps over U, M or Pmax, optimizer and MARL side by side.

    python -m experiments.sweep --figure 6|7|8 [--schemes tapc,tpc,tc,fdma_tac]
        [--methods solver,hover,rule,marl] [--seeds N] [--train-seeds K]
        [--budget-minutes M | --budget-episodes E] [--backend local|ray] [--address ADDR]
        [--workers K] [--values V1,V2,..] [--scenario scenarios/paper.yaml]
        [--out results/sweep/figN]

Every (swept value, scheme, method, seed) is one task, scored by the one evaluator on the same
evaluation layouts 0..N-1 of each point. Each finished task is stored at once under
OUT/tasks/ (one JSON, written atomically); the same command again skips every stored result,
so a killed sweep goes on where it stopped. A failed task is retried once, then recorded with
its error; the summary names it and the exit status is 1. The table, CSVs, JSON and figure
cover every result stored in OUT, so sweeps of other schemes or methods into the same folder
add up. OUT keeps its scenario and MARL budget: another budget needs another folder.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cli import ArgumentParser, run_cli, training_budget
from experiments.sweep_grid import (
    BACKENDS,
    FIGURES,
    METHODS,
    SCHEMES,
    Figure,
    build_tasks,
    parse_list,
    parse_values,
)

METRICS = ("fairness_weighted_gbit", "total_gbit", "final_jain")
MANIFEST = "sweep.json"


# ------------------------------------------------------------------------ aggregation
def summarize(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (value, scheme, method) of the stored results: mean and standard deviation
    over layouts (MARL: over every layout of every training seed), the solver's bound, and
    each method's gap to the solver on the layouts both have."""
    groups: dict[tuple, list[dict]] = {}
    for r in results.values():
        if r["status"] == "ok":
            groups.setdefault((r["value"], r["scheme"], r["method"]), []).append(r)
    rows = []
    for (value, scheme, method), tasks in sorted(groups.items(), key=lambda kv: kv[0]):
        layouts = [row for t in tasks for row in t["layouts"]]
        row: dict[str, Any] = {
            "value": value,
            "scheme": scheme,
            "method": method,
            "layouts": len(layouts),
            "tasks": len(tasks),
        }
        for metric in METRICS:
            values = [x[metric] for x in layouts]
            row[f"{metric}_mean"] = statistics.mean(values)
            row[f"{metric}_std"] = statistics.pstdev(values)
        # Plans with a violation (e.g. a MARL collision) are scored all the same, and counted.
        row["infeasible"] = sum(x["violations"] > 0 for x in layouts)
        bounded = [t for t in tasks if t.get("bound_gbit") is not None]
        bounds = [t["bound_gbit"] for t in bounded]
        row["bound_gbit_mean"] = statistics.mean(bounds) if bounds else None
        row["bound_kind"] = ",".join(sorted({t["bound_kind"] for t in bounded})) or None
        row["certified_gap"] = (
            1.0 - row["fairness_weighted_gbit_mean"] / row["bound_gbit_mean"] if bounds else None
        )
        row["gap_to_solver"] = _gap(layouts, groups.get((value, scheme, "solver"), []))
        if method == "marl":
            row["training_minutes"] = statistics.mean(t["training"]["minutes"] for t in tasks)
            row["training_episodes"] = statistics.mean(t["training"]["episodes"] for t in tasks)
        rows.append(row)
    return rows


def _gap(layouts: list[dict], solver_tasks: list[dict]) -> float | None:
    """1 - mean Gamma_f / the solver's mean Gamma_f, over the layouts both were scored on."""
    solver = {x["seed"]: x["fairness_weighted_gbit"] for t in solver_tasks for x in t["layouts"]}
    mine = [x for x in layouts if x["seed"] in solver]
    if not mine:
        return None
    reference = statistics.mean(solver[x["seed"]] for x in mine)
    return 1.0 - statistics.mean(x["fairness_weighted_gbit"] for x in mine) / reference


def format_table(figure: Figure, rows: list[dict]) -> str:
    head = (
        f"{figure.parameter:>9s} {'scheme':9s} {'method':7s} {'Gamma_f Gbit':>17s} "
        f"{'total Gbit':>11s} {'Jain':>6s} {'gap solver':>11s} {'bound':>7s} {'n':>3s} "
        f"{'infeasible':>10s}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        gap = f"{100 * r['gap_to_solver']:10.1f}%" if r["gap_to_solver"] is not None else "-"
        bound = f"{r['bound_gbit_mean']:7.1f}" if r["bound_gbit_mean"] is not None else "-"
        lines.append(
            f"{r['value']:9g} {r['scheme']:9s} {r['method']:7s} "
            f"{r['fairness_weighted_gbit_mean']:8.1f} +- {r['fairness_weighted_gbit_std']:5.1f} "
            f"{r['total_gbit_mean']:11.1f} {r['final_jain_mean']:6.3f} {gap:>11s} {bound:>7s} "
            f"{r['layouts']:3d} {r['infeasible']:10d}"
        )
    return "\n".join(lines)


def write_outputs(
    out: Path, figure: Figure, manifest: dict, results: dict[str, dict], rows: list[dict]
) -> dict[str, Path]:
    """summary.csv, layouts.csv, summary.json and figN.png in `out` (each written whole)."""
    from cli import csv_text, write_atomic
    from experiments import figures

    files = {"summary_csv": out / "summary.csv", "layouts_csv": out / "layouts.csv"}
    per_layout = [
        {
            "value": r["value"],
            "scheme": r["scheme"],
            "method": r["method"],
            "task_seed": r["seed"],
            "layout": x["seed"],
            **{m: x[m] for m in METRICS},
            "violations": x["violations"],
            "bound_gbit": r.get("bound_gbit"),
            "wall_s": r["wall_s"],
        }
        for r in sorted(results.values(), key=lambda r: r["key"])
        if r["status"] == "ok"
        for x in r["layouts"]
    ]
    failures = {k: r["error"] for k, r in results.items() if r["status"] != "ok"}
    if rows:
        write_atomic(files["summary_csv"], csv_text(rows))
        write_atomic(files["layouts_csv"], csv_text(per_layout))
    files["json"] = out / "summary.json"
    summary = {**manifest, "parameter": figure.parameter, "rows": rows, "failures": failures}
    write_atomic(files["json"], json.dumps(summary, indent=1))
    if rows:
        files["figure"] = figures.plot_sweep(
            rows, figure.xlabel, out / f"fig{figure.number}.png", sweep_title(figure, manifest)
        )
    return files


def sweep_title(figure: Figure, manifest: dict) -> str:
    budget = manifest["budget"]
    marl = (
        f"{budget['budget_minutes']:g} min"
        if budget["budget_minutes"] is not None
        else f"{budget['budget_episodes']} episodes"
    )
    note = f"; {figure.note}" if figure.note else ""
    return f"Figure {figure.number}: MARL trained {marl} per point{note}"


# ------------------------------------------------------------------------ the folder
def check_manifest(out: Path, manifest: dict) -> None:
    """A folder holds one sweep: the same figure, base scenario and MARL budget."""
    path = out / MANIFEST
    if not path.exists():
        return
    stored = json.loads(path.read_text())
    differences = [
        f"{key} {stored.get(key)!r} there, {manifest[key]!r} here"
        for key in ("figure", "scenario", "budget")
        if stored.get(key) != manifest[key]
    ]
    if differences:
        raise ValueError(
            f"--out {out}: holds another sweep ({'; '.join(differences)}); use another --out"
        )


class Progress:
    """Tasks done out of the total with an estimate of the time left: a bar on a terminal,
    one line a task otherwise (logs)."""

    def __init__(self, total: int) -> None:
        self.total, self.done, self.start = total, 0, time.monotonic()
        self.bar = None
        if sys.stderr.isatty() and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="task", file=sys.stderr)

    def update(self, result: dict) -> None:
        self.done += 1
        if result["status"] == "ok":
            from experiments.sweep_tasks import mean_of

            what = f"Gamma_f {mean_of(result, 'fairness_weighted_gbit'):.1f} Gbit"
            what += f" in {result['wall_s']:.1f} s"
        else:
            what = f"FAILED after {result['attempts']} attempts: {result['error']}"
        if self.bar is not None:
            self.bar.set_postfix_str(result["key"][:40])
            self.bar.update()
            return
        elapsed = time.monotonic() - self.start
        left = elapsed / self.done * (self.total - self.done)
        print(
            f"[{self.done}/{self.total}] {result['key']}: {what}; {elapsed / 60:.1f} min so far, "
            f"about {left / 60:.1f} min left",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ------------------------------------------------------------------------ command line
def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="python -m experiments.sweep", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--figure",
        required=True,
        choices=sorted(FIGURES),
        help="6: U = 1..5 (M = 5); 7: M = 2..10 (U = 2); 8: Pmax = 0.1..0.5 W (U = 4, M = 5)",
    )
    parser.add_argument("--schemes", default=",".join(SCHEMES), help="comma-separated schemes")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods")
    parser.add_argument("--seeds", type=int, default=3, help="evaluation layouts 0..N-1 per point")
    parser.add_argument(
        "--train-seeds", type=int, default=1, help="MARL trainings per (point, scheme)"
    )
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument(
        "--budget-minutes", type=float, default=None, help="MARL training minutes (default 5)"
    )
    budget.add_argument("--budget-episodes", type=int, default=None, help="MARL training episodes")
    parser.add_argument("--backend", choices=BACKENDS, default="local")
    parser.add_argument(
        "--address",
        default=None,
        help="Ray cluster to run on (HOST:PORT from `ray start --head`, or auto); without it "
        "--backend ray starts a local Ray of --workers CPUs",
    )
    parser.add_argument("--workers", type=int, default=2, help="tasks at a time (one CPU each)")
    parser.add_argument("--values", default=None, help="swept values instead of the figure's")
    parser.add_argument(
        "--scenario", default="scenarios/paper.yaml", help="base scenario; each point overrides it"
    )
    parser.add_argument("--out", default=None, help="sweep folder (default results/sweep/figN)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    figure = FIGURES[args.figure]
    schemes = parse_list("--schemes", args.schemes, SCHEMES)
    methods = parse_list("--methods", args.methods, METHODS)
    values = parse_values(figure, args.values)
    args.budget_minutes, args.budget_episodes = training_budget(
        args.budget_minutes, args.budget_episodes, default_minutes=5.0
    )
    for flag, value in (
        ("--seeds", args.seeds),
        ("--train-seeds", args.train_seeds),
        ("--workers", args.workers),
    ):
        if value < 1:
            raise ValueError(f"{flag}: must be >= 1, got {value}")
    if args.address and args.backend != "ray":
        raise ValueError("--address: only with --backend ray")

    from cli import write_atomic
    from env.scenario import load_scenario, to_dict
    from experiments.sweep_backends import check_address
    from experiments.sweep_tasks import SweepContext, load_results, write_result

    base = load_scenario(args.scenario)
    for value in values:  # a point the model refuses is one line now, before any task
        try:
            base.replace(**figure.point(value))
        except ValueError as exc:
            raise ValueError(f"--values {value:g}: {exc}") from None
    if args.address:
        check_address(args.address)
    out = Path(args.out or f"results/sweep/fig{figure.number}")
    context = SweepContext(
        to_dict(base), tuple(range(args.seeds)), args.budget_minutes, args.budget_episodes, str(out)
    )
    manifest = {"figure": figure.number, "scenario": context.scenario, "budget": context.budget()}
    check_manifest(out, manifest)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / MANIFEST, json.dumps(manifest, indent=1))

    tasks = build_tasks(figure, values, schemes, methods, args.seeds, args.train_seeds)
    stored = load_results(out)
    todo = [t for t in tasks if stored.get(t.key, {}).get("status") != "ok"]
    where = args.backend + (f" at {args.address}" if args.address else "")
    print(
        f"figure {figure.number}: {len(tasks)} tasks, {len(tasks) - len(todo)} already done, "
        f"{len(todo)} to run on {where} with {args.workers} workers; results in {out}",
        file=sys.stderr,
        flush=True,
    )
    progress = Progress(len(todo))

    def on_done(result: dict) -> None:
        write_result(out, result)
        progress.update(result)

    try:
        if todo and args.backend == "ray":
            from experiments.sweep_backends import run_ray

            run_ray(todo, context, args.workers, args.address, on_done)
        elif todo:
            from experiments.sweep_backends import run_local

            run_local(todo, context, args.workers, on_done)
    finally:
        progress.close()

    results = {k: r for k, r in load_results(out).items() if r["figure"] == figure.number}
    rows = summarize(results)
    files = write_outputs(out, figure, manifest, results, rows)
    if rows:
        print(format_table(figure, rows))
    failed = [t.key for t in tasks if results.get(t.key, {}).get("status") == "failed"]
    for key in failed:
        print(f"failed: {key}: {results[key]['error']}", file=sys.stderr)
    print("written: " + ", ".join(str(p) for p in files.values()), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
