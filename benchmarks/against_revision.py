"""Wall time of one command in this checkout and in a git worktree of an earlier revision,
side by side in one run: the two alternate, seed by seed, so that both see the same machine.
Prints one JSON object: each seed's seconds in both, the means and their ratio, and with
`--value KEY.KEY` that number of the command's JSON output in both (e.g. the plan's Gamma_f,
to show that a faster solve plans as well).

    python benchmarks/against_revision.py --rev 90b509a --seeds 0-9 \\
        [--value metrics.fairness_weighted_gbit] -- -m solvers.bcd_sca --seed {seed} --json

The command's arguments follow `--`, `{seed}` replaced by each seed; it runs with this
checkout's Python in both trees, its working directory the tree's root.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cli import parse_seeds

ROOT = Path(__file__).resolve().parents[1]


def timed(tree: Path, args: list[str], value: str | None) -> tuple[float, float | None]:
    """(the command's wall seconds in `tree`, the number at `value` in its JSON output)."""
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], cwd=tree, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"error: {' '.join(args)} failed in {tree}: {proc.stderr[-500:]}")
    if value is None:
        return seconds, None
    try:
        out = json.loads(proc.stdout)
        for key in value.split("."):
            out = out[key]
        return seconds, float(out)
    except (ValueError, KeyError, TypeError):
        raise SystemExit(f"error: --value {value}: not a number in the output of {tree}") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rev", required=True, help="the earlier revision (a commit or tag)")
    parser.add_argument("--seeds", default="0-9")
    parser.add_argument("--value", help="KEY.KEY of a number in the command's JSON output")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- ARGS of python")
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("the command to time follows --")
    seeds = parse_seeds(args.seeds)
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "tree"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(old), args.rev],
            cwd=ROOT, check=True, capture_output=True,
        )  # fmt: skip
        try:
            rows = []
            for seed in seeds:
                line = [a.replace("{seed}", str(seed)) for a in command]
                (rev_s, rev_v), (here_s, here_v) = (timed(t, line, args.value) for t in (old, ROOT))
                row = {"seed": seed, "rev_s": rev_s, "here_s": here_s}
                if args.value:
                    row.update(rev_value=rev_v, here_value=here_v)
                rows.append(row)
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT)
    rev, here = (statistics.mean(r[k] for r in rows) for k in ("rev_s", "here_s"))
    summary = {
        "rev": args.rev,
        "command": command,
        "rows": rows,
        "rev_mean_s": round(rev, 2),
        "here_mean_s": round(here, 2),
        "here_over_rev": round(here / rev, 3),
    }
    if args.value:
        summary["value"] = args.value
        summary["lower_here"] = [r["seed"] for r in rows if r["here_value"] < r["rev_value"]]
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
