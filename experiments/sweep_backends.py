"""Where a sweep's tasks run: a process pool on this machine (`local`, no Ray needed) or Ray
tasks (`ray`) on a local Ray the command starts or on an existing cluster (`--address`).

Both give each task one CPU, retry a failed task once and hand every outcome, success or
failure, to `on_done` in the driver, which stores it; neither lets a failure stop the others.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import sys
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context

from experiments.sweep_grid import Task
from experiments.sweep_tasks import SweepContext, failed_result, run_task

ATTEMPTS = 2  # a failed task is retried once
Done = Callable[[dict], None]


def _error_line(exc: BaseException) -> str:
    """The failure as one line: the exception and where in the project it was raised."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if "site-packages" not in f[0]]
    where = f" (at {os.path.basename(frames[-1][0])}:{frames[-1][1]})" if frames else ""
    return f"{type(exc).__name__}: {exc}".splitlines()[0] + where


def _worker_init(parent: int) -> None:
    """One thread per worker, and the worker dies with the sweep: a SIGKILLed driver must not
    leave trainings running that the next run of the same command would collide with."""
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the driver died before the line above took effect
        os._exit(1)
    import torch

    torch.set_num_threads(1)


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    # The executor has no public way to stop running tasks; without this an interrupted sweep
    # would wait for every running training to finish.
    for process in list(getattr(pool, "_processes", {}).values()):
        process.kill()
    pool.shutdown(wait=False, cancel_futures=True)


def run_local(tasks: Sequence[Task], context: SweepContext, workers: int, on_done: Done) -> None:
    """A process pool of `workers` (spawned, so no torch state is forked)."""
    queue = [(task, 1) for task in tasks]
    while queue:
        pool = ProcessPoolExecutor(
            workers, mp_context=get_context("spawn"), initializer=_worker_init,
            initargs=(os.getpid(),),
        )  # fmt: skip
        pending = {pool.submit(run_task, task, context): (task, n) for task, n in queue}
        queue = []
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    task, attempt = pending.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        # A worker died (killed, out of memory): every task in flight fails
                        # with it; they go to a fresh pool, each counting one attempt.
                        retry = [(task, attempt)] + list(pending.values())
                        pending = {}
                        for t, n in retry:
                            if n < ATTEMPTS:
                                queue.append((t, n + 1))
                            else:
                                on_done(failed_result(t, "the worker process died", n))
                        break
                    except Exception as exc:
                        if attempt < ATTEMPTS:
                            pending[pool.submit(run_task, task, context)] = (task, attempt + 1)
                        else:
                            on_done(failed_result(task, _error_line(exc), attempt))
                    else:
                        on_done({**result, "attempts": attempt})
        except BaseException:
            _kill_workers(pool)
            raise
        pool.shutdown(wait=True)


def check_address(address: str, timeout: float = 3.0) -> None:
    """A `host:port` that no Ray head answers is one line now, not a long wait in ray.init."""
    if address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(
            f"--address: expected HOST:PORT (e.g. 10.0.0.1:6379) or auto, got {address!r}"
        )
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ValueError(
            f"--address {address}: no Ray cluster answers there ({exc.strerror or exc}); "
            "start one with `ray start --head` and pass the address it prints"
        ) from None


def start_ray(address: str | None, workers: int):
    """Connect to the cluster at `address`, or start a local Ray with `workers` CPUs."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--backend ray: Ray is not installed; `pip install -e '.[cluster]'` (or use "
            "--backend local)"
        ) from None
    import logging

    options = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    try:
        if address:
            ray.init(address=address, **options)
        else:
            # A small object store: tasks pass only their settings and a small result.
            ray.init(num_cpus=workers, object_store_memory=128 * 2**20, **options)
    except (ConnectionError, RuntimeError, TimeoutError) as exc:
        raise ValueError(f"--address {address}: cannot connect to Ray ({exc})") from None
    return ray


def run_ray(
    tasks: Sequence[Task], context: SweepContext, workers: int, address: str | None, on_done: Done
) -> None:
    """Ray tasks of one CPU each; on a cluster, every node needs the project installed."""
    ray = start_ray(address, workers)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_task)
        pending = {remote.remote(task, context): (task, 1) for task in tasks}
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            task, attempt = pending.pop(ref)
            try:
                result = ray.get(ref)
            except Exception as exc:
                if attempt < ATTEMPTS:
                    pending[remote.remote(task, context)] = (task, attempt + 1)
                else:
                    cause = getattr(exc, "cause", None) or exc
                    on_done(failed_result(task, _error_line(cause), attempt))
            else:
                on_done({**result, "attempts": attempt})
    finally:
        ray.shutdown()
