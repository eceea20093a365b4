"""Checkpoints: written atomically, loaded with `torch.load(..., weights_only=True)`.

A checkpoint holds the networks, target networks, optimizer, counters, exploration position,
RNG states and the settings and scenario it was trained with, as plain tensors and Python
values only (no pickled classes), so a wrong or corrupt file fails with a clear error. It also
holds a SHA-256 digest of everything else in it, which loading verifies, and loading refuses
weights that are not finite: a flipped bit or a diverged run never evaluates silently.
"""

from __future__ import annotations

import contextlib
import dataclasses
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

from env.scenario import Scenario, from_dict
from marl.config import GROUPS, TrainConfig
from marl.inputs import effective_inputs

# 2: settings grouped as run / learner / inputs (marl.config); 1 held them flat.
FORMAT = "uav-uplink-marl/2"
# Settings this toolkit no longer has, with the value that behaves as without them: a
# checkpoint holding that value loads, any other is refused by name (docs/marl.md, "Ablations",
# says why each went).
REMOVED_SETTINGS = {
    ("run", "init_from"): "",
    ("learner", "target_tau"): 0.0,
    ("inputs", "unseen"): False,
    ("inputs", "rule_advice"): False,
}
# What a run was asked to do, not how it learns: older checkpoints stored these as settings.
RUN_ACTIONS = (("run", "resume"), ("run", "overwrite"))
# What two checkpoints' agents must share to decide together: what they observe and how they act.
SHARED_SCENARIO_KEYS = ("num_uavs", "num_users", "power_levels", "hover_action", "sense_range")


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


def settings_of(config: dict[str, Any]) -> TrainConfig:
    """The `TrainConfig` of a checkpoint's stored settings, written by this version or an
    older one (removed settings at their neutral value and run actions are dropped)."""
    groups = {}
    for group, values in config.items():
        values = dict(values) if isinstance(values, dict) else values
        if group in GROUPS and isinstance(values, dict):
            for g, name in RUN_ACTIONS:
                if g == group:
                    values.pop(name, None)
            for (g, name), neutral in REMOVED_SETTINGS.items():
                if g == group and name in values and values.pop(name) != neutral:
                    raise CheckpointError(
                        f"checkpoint: it was trained with {group}.{name}, which this version "
                        "no longer has"
                    )
        groups[group] = values
    return TrainConfig.from_dict(groups)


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


def how_it_observes_and_acts(member: dict[str, Any]) -> dict[str, Any]:
    """`observes_and_acts` of a checkpoint payload (with its "source")."""
    with reading(f"{member['source']}: not a usable policy checkpoint"):
        config, scenario = settings_of(member["config"]), from_dict(member["scenario"])
    return observes_and_acts(config, scenario)


def observes_and_acts(config: TrainConfig, scenario: Scenario) -> dict[str, Any]:
    """The settings two checkpoints must share to decide together (an ensemble's members, a
    distilled student and its teacher), by name, of a training's config and scenario."""
    inputs = dataclasses.asdict(effective_inputs(config))
    return {
        "algo": config.run.algo,
        "scheme": config.run.scheme,
        **{key: getattr(scenario, key) for key in SHARED_SCENARIO_KEYS},
        **{f"inputs.{key}": value for key, value in inputs.items()},
    }


def first_difference(mine: dict[str, Any], theirs: dict[str, Any]) -> tuple[str, Any, Any] | None:
    """(setting, my value, their value) of the first setting in which two
    `how_it_observes_and_acts` differ, or None."""
    return next(((k, v, theirs[k]) for k, v in mine.items() if theirs[k] != v), None)


def check_alike(
    reference: dict[str, Any], other: dict[str, Any], sources: tuple[str, str], why: str
) -> None:
    """The settings `other` (`observes_and_acts` of the checkpoint sources[1]) must equal
    `reference` (of sources[0]) in every setting `reference` holds; else the first
    difference, named."""
    differ = first_difference(reference, other)
    if differ:
        key, mine, theirs = differ
        raise ValueError(
            f"{sources[1]}: {key} = {theirs!r} but {sources[0]} has {key} = {mine!r}; {why}"
        )
