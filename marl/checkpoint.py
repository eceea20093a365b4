"""Checkpoints: written atomically, loaded with `torch.load(..., weights_only=True)`.

A checkpoint holds the networks, target networks, optimizer, counters, exploration position,
RNG states and the settings and scenario it was trained with, as plain tensors and Python
values only (no pickled classes), so a wrong or corrupt file fails with a clear error. It also
holds a SHA-256 digest of everything else in it, which loading verifies, and loading refuses
weights that are not finite: a flipped bit or a diverged run never evaluates silently.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import random
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

# 2: settings grouped as run / learner / inputs (marl.config); 1 held them flat.
FORMAT = "uav-uplink-marl/2"


class CheckpointError(ValueError):
    """A file that is not a readable checkpoint of this toolkit."""


def rng_state() -> dict[str, Any]:
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, cached],
        "python": list(random.getstate()[1]) + [random.getstate()[0], random.getstate()[2]],
    }


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    kind, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    *internal, version, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))


def _leaves(value: Any, prefix: str = ""):
    """(dotted name, leaf) of every tensor and plain value in a nested payload, in key order."""
    if isinstance(value, dict):
        for key in sorted(value, key=str):
            yield from _leaves(value[key], f"{prefix}{key}.")
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            yield from _leaves(item, f"{prefix}{i}.")
    else:
        yield prefix.rstrip("."), value


def digest(payload: dict[str, Any]) -> str:
    """SHA-256 over every name, tensor (dtype, shape, bytes) and value of a payload."""
    h = hashlib.sha256()
    for name, leaf in _leaves({k: v for k, v in payload.items() if k != "digest"}):
        h.update(name.encode())
        if isinstance(leaf, torch.Tensor):
            t = leaf.detach().cpu().contiguous()
            h.update(f"{t.dtype}{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
        else:
            h.update(repr(leaf).encode())
    return h.hexdigest()


def check_finite(payload: dict[str, Any], where: str) -> None:
    for name, leaf in _leaves(payload):
        if isinstance(leaf, torch.Tensor) and leaf.is_floating_point():
            if not torch.isfinite(leaf).all():
                raise CheckpointError(
                    f"{where}: {name} holds NaN or inf; the run diverged or the file is damaged"
                )


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """torch.save to a temporary file beside `path`, then rename over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    check_finite(payload, str(path))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        payload = {"format": FORMAT, **payload}
        torch.save({**payload, "digest": digest(payload)}, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError, OSError) as exc:
        reason = str(exc).strip().splitlines()[0][:120] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: not a readable checkpoint ({reason})") from None
    if isinstance(data, dict) and data.get("format") == "uav-uplink-marl/1":
        raise CheckpointError(
            f"{path}: written by an older version (uav-uplink-marl/1, flat settings); "
            "retrain it with this version"
        )
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a {FORMAT} checkpoint")
    if data.get("digest") != digest(data):
        raise CheckpointError(
            f"{path}: its content does not match its digest (damaged or edited after saving)"
        )
    check_finite(data, str(path))
    return data


def deployed_agents(data: dict[str, Any]) -> dict[str, Any]:
    """The agent weights a checkpoint deploys: the averaged ones where its run kept an average
    (--average-from-slots; the ones it validated), else the online agents."""
    return data["average_agents"] if "average_agents" in data else data["agents"]


@contextlib.contextmanager
def reading(what: str):
    """Turn what goes wrong while loading a checkpoint's content into one CheckpointError
    line: a missing key, or weights of other shapes than these settings build."""
    try:
        yield
    except CheckpointError:
        raise
    except KeyError as exc:
        raise CheckpointError(f"{what}: it lacks {exc}") from None
    except (RuntimeError, TypeError, ValueError) as exc:
        raise CheckpointError(
            f"{what}: it does not fit these settings ({describe_load_error(exc)})"
        ) from None


def describe_load_error(exc: BaseException) -> str:
    """One line for torch's multi-line `load_state_dict` errors (e.g. the first size mismatch)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    detail = next(
        (line for line in lines if line.startswith(("size mismatch", "Missing", "Unexpected"))),
        None,
    )
    text = detail or (lines[0] if lines else type(exc).__name__)
    return text.replace("torch.Size(", "(").rstrip(".")
