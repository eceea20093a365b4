"""Time to quality of training recipes, side by side in one run: each recipe trained for
`--minutes` of wall time on each seed (`--jobs` runs at a time, one torch thread each), the
best validation Gamma_f reached by each minute mark (the runs' metrics.csv), and each run's best
validated snapshot (best.pt) scored on evaluation layouts 1000-1099. Prints one JSON object.

    python benchmarks/time_to_quality.py --configs configs/hc_qmix_tapc_paper.yaml
        configs/hc_qmix_tapc_30min.yaml [--seeds 1,2,3] [--minutes 30] [--jobs 2]
        [--marks 5,10,15,20,25,30] [--out runs/time_to_quality]

Run K of recipe R lives in OUT/R_sK; a run already trained to the budget there is scored, not
trained again, and one cut short is resumed to it (`marl.train --resume`).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

EVAL_SEED, EVAL_EPISODES = 1000, 100


def trained_minutes(run: Path) -> float:
    """Wall minutes the run in `run` has trained (0 if it holds none)."""
    path = run / "checkpoint.pt"
    if not path.exists():
        return 0.0
    data = torch.load(path, map_location="cpu", weights_only=False)
    return float(data["counters"]["wall_s"]) / 60


def train_command(config: str, seed: int, minutes: float, run: Path) -> list[str] | None:
    """The `marl.train` command that brings the run to `minutes`, None if it is there."""
    done = trained_minutes(run)
    if done >= minutes - 0.05:
        return None
    base = [sys.executable, "-m", "marl.train", "--minutes", str(minutes), "--threads", "1"]
    if done > 0:
        return [*base, "--resume", str(run)]
    return [*base, "--config", config, "--seed", str(seed), "--run-dir", str(run)]


def run_all(commands: list[tuple[list[str], Path]], jobs: int) -> None:
    """Each command with its log in the run's folder, `jobs` at a time."""
    waiting, running = list(commands), []
    while waiting or running:
        while waiting and len(running) < jobs:
            command, run = waiting.pop(0)
            run.parent.mkdir(parents=True, exist_ok=True)
            log = open(run.with_suffix(".log"), "a")  # beside the run: marl.train owns the folder
            running.append((subprocess.Popen(command, stdout=log, stderr=log), log, command))
        time.sleep(5)
        for entry in list(running):
            proc, log, command = entry
            if proc.poll() is not None:
                log.close()
                running.remove(entry)
                if proc.returncode != 0:
                    raise RuntimeError(f"training failed ({proc.returncode}): {' '.join(command)}")


def best_by_marks(run: Path, marks: list[float], budget: float) -> list[float | None]:
    """The best validation Gamma_f reached by each minute mark (None before the first); the
    run's last validation, at its end, counts at the budget."""
    rows = []
    with open(run / "metrics.csv") as f:
        for row in csv.DictReader(f):
            if row["eval_gamma_f_gbit"]:
                minute = min(float(row["wall_s"]) / 60, budget)
                rows.append((minute, float(row["eval_gamma_f_gbit"])))
    out = []
    for mark in marks:
        seen = [value for minute, value in rows if minute <= mark]
        out.append(max(seen) if seen else None)
    return out


def score(run: Path) -> float:
    """Gamma_f of the run's best validated snapshot on the evaluation layouts (mean)."""
    command = [
        sys.executable,
        "-m",
        "marl.evaluate",
        "--checkpoint",
        str(run / "best.pt"),
        "--episodes",
        str(EVAL_EPISODES),
        "--seed",
        str(EVAL_SEED),
        "--json",
    ]
    proc = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(proc.stdout)["fairness_weighted_gbit_mean"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", required=True, help="recipe files")
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--marks", default="5,10,15,20,25,30", help="minute marks of the curve")
    parser.add_argument("--out", default="runs/time_to_quality")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    marks = [float(m) for m in args.marks.split(",")]
    for config in args.configs:
        if not Path(config).is_file():
            parser.error(f"--configs: {config!r} does not exist")
    runs = {
        (config, seed): Path(args.out) / f"{Path(config).stem}_s{seed}"
        for seed in seeds
        for config in args.configs
    }
    commands = []
    for (config, seed), run in runs.items():
        command = train_command(config, seed, args.minutes, run)
        if command:
            commands.append((command, run))
    run_all(commands, args.jobs)
    result: dict = {"minutes": args.minutes, "seeds": seeds, "marks": marks, "recipes": {}}
    for config in args.configs:
        per_seed = {seed: runs[(config, seed)] for seed in seeds}
        curves = {seed: best_by_marks(run, marks, args.minutes) for seed, run in per_seed.items()}
        scores = {seed: score(run) for seed, run in per_seed.items()}
        mean_curve = []
        for i in range(len(marks)):
            values = [curves[s][i] for s in seeds]
            mean_curve.append(None if None in values else round(statistics.mean(values), 2))
        result["recipes"][config] = {
            "best_validation_by_mark_mean": mean_curve,
            "best_validation_by_mark": {s: curves[s] for s in seeds},
            "best_snapshot_on_1000_1099": {s: round(v, 2) for s, v in scores.items()},
            "best_snapshot_mean": round(statistics.mean(scores.values()), 2),
            "best_snapshot_sd": round(statistics.pstdev(scores.values()), 2),
            "trained_minutes": {s: round(trained_minutes(r), 2) for s, r in per_seed.items()},
        }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
