"""A training run's directory: one run at a time, never overwritten by accident, resumed only
with the settings it was started with, its log continued without duplicates.

The directory holds `checkpoint.pt`, `metrics.csv`, `tb/` and `.lock`, which a running
`marl.train` holds with `flock` (released by the kernel when the process dies, even by
SIGKILL) and in which it writes who it is.
"""

from __future__ import annotations

import csv
import fcntl
import os
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

from marl.checkpoint import settings_of
from marl.config import RESUME_MAY_CHANGE, TrainConfig


class RunDirError(ValueError):
    """A run directory that cannot be used as asked (in use, already holds a run, mismatch)."""


class RunLock:
    """An exclusive lock on a run directory for the life of a training process."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / ".lock"
        self.handle = open(self.path, "a+")
        try:
            fcntl.flock(self.handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.handle.seek(0)
            holder = self.handle.read().strip() or "another process"
            self.handle.close()
            raise RunDirError(
                f"run dir {str(run_dir)!r} is in use by {holder}; wait for it or give another "
                "--run-dir"
            ) from None
        self.handle.seek(0)
        self.handle.truncate()
        started = time.strftime("%Y-%m-%d %H:%M:%S")
        self.handle.write(f"pid {os.getpid()} on {socket.gethostname()} since {started}\n")
        self.handle.flush()

    def release(self) -> None:
        if not self.handle.closed:
            fcntl.flock(self.handle, fcntl.LOCK_UN)
            self.handle.close()


def check_fresh(run_dir: Path, resume: bool, overwrite: bool) -> None:
    """Refuse to start a new run over an existing one unless asked to replace it, and to
    resume where there is no run."""
    existing = [name for name in ("checkpoint.pt", "metrics.csv") if (run_dir / name).exists()]
    if resume and not (run_dir / "checkpoint.pt").exists():
        raise RunDirError(f"--resume: {str(run_dir)!r} holds no checkpoint.pt to resume")
    if existing and not resume and not overwrite:
        raise RunDirError(
            f"run dir {str(run_dir)!r} already holds a run ({', '.join(existing)}); pass "
            f"--resume {run_dir} to continue it or --overwrite to replace it"
        )


def check_resumable(checkpoint: dict[str, Any], config: TrainConfig, scenario: dict) -> None:
    """A resume must learn what the run learned: the same scenario, algorithm, scheme, learner
    and inputs; only `RESUME_MAY_CHANGE` may change, and --average-from-slots while the run
    holds no average yet (averaging changes what is deployed, not what the online networks
    learn, so a finished run may be extended and averaged). Names what differs."""
    try:
        saved = settings_of(checkpoint["config"]).to_dict()
        saved_scenario = checkpoint["scenario"]
    except (KeyError, TypeError, ValueError) as exc:
        raise RunDirError(f"checkpoint: no usable settings to resume from ({exc})") from None
    may_change = RESUME_MAY_CHANGE
    if not checkpoint.get("averaged"):
        may_change += ("average_from_slots",)
    differ = []
    for group, values in config.to_dict().items():
        for key, value in values.items():
            if key in may_change:
                continue
            if saved[group].get(key) != value:
                differ.append(f"{key} ({saved[group].get(key)!r} -> {value!r})")
    for key, value in scenario.items():
        if saved_scenario.get(key) != value:
            differ.append(f"scenario {key} ({saved_scenario.get(key)!r} -> {value!r})")
    if differ:
        raise RunDirError(
            "--resume: the run was trained with other settings: "
            + ", ".join(differ)
            + "; resume with the run's own settings or start a new --run-dir"
        )


def truncate_log(csv_path: Path, episodes: int) -> int:
    """Drop the log rows written after the checkpoint being resumed (a crash between a
    checkpoint and the next leaves them behind); returns how many rows were dropped."""
    if not csv_path.exists():
        return 0
    with open(csv_path, newline="") as f:
        reader = csv.DictReader(f)
        header = list(reader.fieldnames or ())
        rows = list(reader)
    kept = [row for row in rows if int(float(row.get("episodes") or 0)) <= episodes]
    if len(kept) == len(rows):
        return 0
    fd, tmp = tempfile.mkstemp(dir=csv_path.parent, prefix=".metrics.", suffix=".csv")
    with os.fdopen(fd, "w", newline="") as f:
        writer = csv.DictWriter(f, header)
        writer.writeheader()
        writer.writerows(kept)
    os.replace(tmp, csv_path)
    return len(rows) - len(kept)
