"""Sweep throughput: tasks per second of `python -m experiments.sweep` on 1 and 2 workers,
local process pool and local Ray, side by side in one run. Prints one JSON object.

    python benchmarks/sweep_throughput.py [--scenario scenarios/tiny.yaml] [--values 2,3]

Each configuration runs the same grid (Figure 6's points `--values`, every scheme, the solver,
hover and rule methods, `--seeds` layouts) into a fresh folder. `wall_s` is the whole
command, start-up of the pool or of Ray included; `tasks_per_s` divides the tasks by it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure(backend: str, workers: int, args: argparse.Namespace, folder: Path) -> dict:
    out = folder / f"{backend}-{workers}"
    command = [
        sys.executable, "-m", "experiments.sweep", "--figure", "6", "--scenario", args.scenario,
        "--values", args.values, "--seeds", str(args.seeds), "--methods", "solver,hover,rule",
        "--backend", backend, "--workers", str(workers), "--out", str(out),
    ]  # fmt: skip
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True)
    wall = time.perf_counter() - start
    tasks = len(list((out / "tasks").glob("*.json")))
    return {"backend": backend, "workers": workers, "tasks": tasks, "wall_s": wall,
            "tasks_per_s": tasks / wall}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="scenarios/tiny.yaml")
    parser.add_argument("--values", default="2,3")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = [
            measure(backend, workers, args, Path(tmp))
            for backend in ("local", "ray")
            for workers in (1, 2)
        ]
    by = {(r["backend"], r["workers"]): r["tasks_per_s"] for r in runs}
    print(
        json.dumps(
            {
                "grid": vars(args),
                "runs": runs,
                "speedup_2_over_1": {b: by[(b, 2)] / by[(b, 1)] for b in ("local", "ray")},
                "ray_over_local": {w: by[("ray", w)] / by[("local", w)] for w in (1, 2)},
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
