"""Learning curves of Figure 3: every algorithm (3a) or every scheme (3b), same budget.

    python -m experiments.curves --figure 3a|3b [--budget-minutes M | --budget-episodes N]
        [--seeds N] [--jobs J] [--out results/curves] [--scenario scenarios/paper.yaml]

Each (method, seed) is one `python -m marl.train` process (J at a time, one thread each) with
the shipped policy's settings; the curves are the evaluation Gamma_f against training
episodes, mean and band over seeds, as PNG, with the numbers as CSV and a JSON summary.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cli import ArgumentParser, run_cli
from experiments import figures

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
# The settings of the paper-method HC-QMIX policies (checkpoints/README.md: `_no_advice` and the
# other schemes), used for every method: the curves compare the algorithms, without advice.
# MADDPG has no TD(lambda) targets: it gets the rest.
TRAIN_OPTIONS = [
    "--num-envs", "8", "--hidden", "64", "--input-time", "--updates-per-collection", "4",
    "--threads", "1",
]  # fmt: skip
VALUE_OPTIONS = ["--td-lambda", "0.6"]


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


def main(argv: Sequence[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.curves", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--figure", required=True, choices=sorted(FIGURES))
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--budget-minutes", type=float, default=None)
    budget.add_argument("--budget-episodes", type=int, default=None)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2, help="training processes at a time")
    parser.add_argument("--out", default="results/curves")
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--eval-every-episodes", type=int, default=400)
    args = parser.parse_args(argv)
    if args.budget_minutes is None and args.budget_episodes is None:
        args.budget_minutes = 10.0
    if args.seeds < 1 or args.jobs < 1:
        raise ValueError("--seeds and --jobs: must be >= 1")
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
            command = [
                sys.executable, "-m", "marl.train", "--scenario", args.scenario, "--algo", algo,
                "--scheme", scheme, "--seed", str(seed), "--run-dir", str(run_dir),
                "--eval-every-episodes", str(args.eval_every_episodes), *budget, *TRAIN_OPTIONS,
                *([] if algo == "maddpg" else VALUE_OPTIONS),
            ]  # fmt: skip
            runs.append((name, seed, run_dir, command))
    pending, active = list(runs), []
    while pending or active:
        while pending and len(active) < args.jobs:
            name, seed, run_dir, command = pending.pop(0)
            run_dir.mkdir(parents=True, exist_ok=True)
            log = open(run_dir / "train.log", "w")
            active.append((name, seed, subprocess.Popen(command, stdout=log, stderr=log), log))
            print(f"started {name} seed {seed}", file=sys.stderr, flush=True)
        for item in list(active):
            name, seed, proc, log = item
            if proc.poll() is not None:
                log.close()
                active.remove(item)
                status = "done" if proc.returncode == 0 else f"FAILED ({proc.returncode})"
                print(f"{status}: {name} seed {seed}", file=sys.stderr, flush=True)
                if proc.returncode != 0:
                    raise RuntimeError(f"training {name} seed {seed} failed; see its train.log")
        time.sleep(0.5)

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
