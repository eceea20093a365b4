"""Learning curves of Figure 3: every algorithm (3a) or every scheme (3b), same budget.

    python -m experiments.curves --figure 3a|3b [--budget-minutes M | --budget-episodes N]
        [--seeds N] [--jobs J] [--out results/curves] [--scenario scenarios/paper.yaml]
        [--config configs/hc_qmix_tapc_paper_fc.yaml]

Each (method, seed) is one `python -m marl.train --config FILE` process (J at a time) with the
algorithm and scheme set over the recipe (by default the paper's method: the FC agent, hidden
64, t/T); the curves are the evaluation Gamma_f against training episodes, mean and band over
seeds, as PNG, with the numbers as CSV and a JSON summary.
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cli import ArgumentParser, run_cli, training_budget

FIGURES = {
    "3a": [
        ("hc_qmix", "tapc"),
        ("qmix", "tapc"),
        ("vdn", "tapc"),
        ("idqn", "tapc"),
        ("maddpg", "tapc"),
    ],
    "3b": [("hc_qmix", "tapc"), ("hc_qmix", "tpc"), ("hc_qmix", "tc"), ("hc_qmix", "fdma_tac")],
}
# The paper's method (checkpoints/README.md: the `_fc` policies), for every algorithm: the
# curves compare the algorithms on the paper's agent.
# (By the checkout's path, so that a sweep's workers find it from any directory.)
PAPER_METHOD = str(Path(__file__).resolve().parents[1] / "configs/hc_qmix_tapc_paper_fc.yaml")


def train_args(config: str, algo: str, scheme: str, *options: str) -> list[str]:
    """The `marl.train` arguments of one run: the recipe with this algorithm and scheme
    (MADDPG has no TD(lambda) targets, so the recipe's are switched off for it)."""
    no_lambda = ["--td-lambda", "0"] if algo == "maddpg" else []
    return ["--config", config, "--algo", algo, "--scheme", scheme, *no_lambda, *options]


def read_curve(csv_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(episodes, evaluation Gamma_f) rows of one run's metrics.csv."""
    episodes, values = [], []
    with open(csv_path) as f:
        for row in csv.DictReader(f):
            if row["eval_gamma_f_gbit"]:
                episodes.append(float(row["episodes"]))
                values.append(float(row["eval_gamma_f_gbit"]))
    return np.array(episodes), np.array(values)


def aggregate(curves: list[tuple[np.ndarray, np.ndarray]], points: int = 40):
    """Mean and spread over seeds on a common episode grid (up to the shortest run)."""
    curves = [c for c in curves if len(c[0])]
    end = min(c[0][-1] for c in curves)
    start = max(c[0][0] for c in curves)
    grid = np.linspace(start, end, points) if end > start else np.array([end])
    values = np.stack([np.interp(grid, e, v) for e, v in curves])
    return grid, values.mean(0), values.std(0)


def last_line(path: Path) -> str:
    lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1].strip() if lines else "(no output)"


def train_all(runs: list, jobs: int, minutes: float | None) -> None:
    """Run the `marl.train` commands, `jobs` at a time, with a line per start and end, the
    runs done out of the total and an estimate of the time left. SIGTERM or Ctrl-C ends every
    child; a failed run stops the rest and names its own error."""
    pending, active, done = list(runs), [], 0
    start = time.monotonic()
    stop = []
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    try:
        while pending or active:
            if stop:
                raise KeyboardInterrupt
            while pending and len(active) < jobs:
                name, seed, run_dir, command = pending.pop(0)
                run_dir.mkdir(parents=True, exist_ok=True)
                log = open(run_dir / "train.log", "w")
                proc = subprocess.Popen(command + ["--overwrite"], stdout=log, stderr=log)
                active.append((name, seed, run_dir, proc, log))
                print(f"started {name} seed {seed}", file=sys.stderr, flush=True)
            for item in list(active):
                name, seed, run_dir, proc, log = item
                if proc.poll() is None:
                    continue
                log.close()
                active.remove(item)
                if proc.returncode != 0:
                    raise RuntimeError(
                        f"training {name} seed {seed} failed: {last_line(run_dir / 'train.log')}"
                    )
                done += 1
                elapsed = time.monotonic() - start
                rounds_left = -(-(len(runs) - done) // jobs)
                per_round = minutes * 60 if minutes else elapsed / max(done / jobs, 1e-9)
                print(
                    f"done {done}/{len(runs)}: {name} seed {seed}; {elapsed / 60:.1f} min so "
                    f"far, about {rounds_left * per_round / 60:.1f} min left",
                    file=sys.stderr,
                    flush=True,
                )
            time.sleep(0.5)
    finally:
        signal.signal(signal.SIGTERM, previous)
        for _, _, _, proc, _ in active:
            proc.terminate()
        for _, _, _, proc, log in active:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
            log.close()


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.curves", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--figure", required=True, choices=sorted(FIGURES), help="3a: algorithms, 3b: schemes"
    )
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument(
        "--budget-minutes", type=float, default=None, help="training minutes per run (default 10)"
    )
    budget.add_argument("--budget-episodes", type=int, default=None, help="episodes per run")
    parser.add_argument("--seeds", type=int, default=3, help="training seeds per method")
    parser.add_argument("--jobs", type=int, default=2, help="training processes at a time")
    parser.add_argument("--out", default="results/curves", help="folder for runs and figures")
    parser.add_argument("--scenario", default="scenarios/paper.yaml", help="scenario YAML")
    parser.add_argument(
        "--eval-every-episodes", type=int, default=400, help="a validation point every N episodes"
    )
    parser.add_argument(
        "--config", default=PAPER_METHOD, help="the recipe every method trains with"
    )
    args = parser.parse_args(argv)
    args.budget_minutes, args.budget_episodes = training_budget(
        args.budget_minutes, args.budget_episodes, default_minutes=10.0
    )
    if args.seeds < 1 or args.jobs < 1 or args.eval_every_episodes < 1:
        raise ValueError("--seeds, --jobs and --eval-every-episodes: must be >= 1")
    from env.scenario import load_scenario
    from marl.config import load_recipe

    # A bad scenario or recipe is one line here, not one in every train.log.
    load_scenario(args.scenario)
    load_recipe(args.config)
    out = Path(args.out) / f"figure{args.figure}"
    out.mkdir(parents=True, exist_ok=True)
    budget = (
        ["--minutes", str(args.budget_minutes)]
        if args.budget_minutes is not None
        else ["--episodes", str(args.budget_episodes)]
    )
    runs = []
    for algo, scheme in FIGURES[args.figure]:
        for seed in range(args.seeds):
            name = f"{algo}_{scheme}"
            run_dir = out / "runs" / f"{name}_seed{seed}"
            command = [sys.executable, "-m", "marl.train"] + train_args(
                args.config, algo, scheme, "--scenario", args.scenario, "--seed", str(seed),
                "--run-dir", str(run_dir), "--eval-every-episodes",
                str(args.eval_every_episodes), *budget,
            )  # fmt: skip
            runs.append((name, seed, run_dir, command))
    train_all(runs, args.jobs, args.budget_minutes)

    curves, summary = {}, {}
    with open(out / "curves.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["method", "episodes", "eval_gamma_f_mean", "eval_gamma_f_std", "seeds"])
        for algo, scheme in FIGURES[args.figure]:
            name = f"{algo}_{scheme}"
            per_seed = [read_curve(d / "metrics.csv") for n, _, d, _ in runs if n == name]
            grid, mean, std = aggregate(per_seed)
            curves[name] = (grid, mean, std)
            for e, m, s in zip(grid, mean, std, strict=True):
                writer.writerow(
                    [name, int(e), round(float(m), 4), round(float(s), 4), len(per_seed)]
                )
            finals = [float(v[-1]) for _, v in per_seed if len(v)]
            summary[name] = {
                "final_eval_gamma_f_mean": float(np.mean(finals)),
                "final_eval_gamma_f_std": float(np.std(finals)),
                "episodes_mean": float(np.mean([e[-1] for e, _ in per_seed if len(e)])),
                "seeds": len(finals),
            }
    from experiments import figures

    title = {"3a": "Figure 3(a): algorithms (TAPC)", "3b": "Figure 3(b): schemes (HC-QMIX)"}
    figures.plot_curves(curves, out / "curves.png", title[args.figure])
    summary_path = out / "summary.json"
    summary_path.write_text(json.dumps({"budget": budget, "methods": summary}, indent=2))
    for name, s in summary.items():
        print(
            f"{name:20s} final eval Gamma_f {s['final_eval_gamma_f_mean']:7.1f} "
            f"+- {s['final_eval_gamma_f_std']:5.1f} Gbit after {s['episodes_mean']:.0f} episodes"
        )
    print(f"written: {out / 'curves.png'}, {out / 'curves.csv'}, {summary_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
