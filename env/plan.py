"""Plans, the common currency of the toolkit, and the one evaluator that scores any of them.

A plan fixes, for one scenario, where the UAVs are during each slot, which UAV each GU asks
for and at what power. The solver writes one, a MARL rollout records one, a person can make
one by hand; `evaluate_plan` turns any of them into docs/model.md's metrics with the physics of
`env.physics`, and lists every constraint the plan breaks.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from env import physics
from env.scenario import LIMITS, Scenario

SPECTRA = ("shared", "fdma")
_ARRAYS = ("uav_start", "user_xy", "uav_xy", "association", "power")
# Tolerances for feasibility checks: float32 rollouts round positions to ~1e-4 m and powers
# to ~1e-8 relative, which must not read as violations; real violations are far larger.
_REL_TOL = 1e-6


class PlanError(ValueError):
    """A plan file or array that cannot be read as a plan at all."""


_WANTED = {
    "uav_start": "real positions [U,2] in m",
    "user_xy": "real positions [M,2] in m",
    "uav_xy": "real positions [T,U,2] in m",
    "association": "integers 0..U [T,M]",
    "power": "real powers [T,M] in W",
}


def _describe(value: Any) -> str:
    """A value's kind and shape, never its contents (an array can be huge)."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):
        return f"a {type(value).__name__}"
    return f"a {array.dtype} array of shape {list(array.shape)}"


@dataclasses.dataclass(frozen=True)
class Plan:
    """One episode's decisions (docs/model.md "Plans").

    uav_start [U,2]: positions before slot 1. user_xy [M,2]: GU positions.
    uav_xy [T,U,2]: positions during slot t. association [T,M]: 0 = none, 1..U.
    power [T,M]: transmit power in W. spectrum: "shared" (one band) or "fdma" (B/U each).
    """

    uav_start: np.ndarray
    user_xy: np.ndarray
    uav_xy: np.ndarray
    association: np.ndarray
    power: np.ndarray
    spectrum: str = "shared"

    def __post_init__(self) -> None:
        for name in _ARRAYS:
            value = getattr(self, name)
            try:
                raw = np.asarray(value)
            except (TypeError, ValueError):
                got = _describe(value)
                raise PlanError(f"{name}: expected {_WANTED[name]}, got {got}") from None
            # Booleans would read as UAV 1 or power 1 W, complex numbers lose their imaginary
            # part: both are refused rather than converted.
            if raw.dtype.kind not in "iuf":
                raise PlanError(f"{name}: expected {_WANTED[name]}, got {_describe(raw)}")
            if name == "association" and raw.dtype.kind == "f":
                if not (np.isfinite(raw).all() and (raw == np.round(raw)).all()):
                    raise PlanError("association: expected integers 0..U")
            array = raw.astype(np.int64 if name == "association" else float)
            if name != "association" and not np.isfinite(array).all():
                raise PlanError(f"{name}: contains NaN or infinite values")
            object.__setattr__(self, name, array)
        if self.spectrum not in SPECTRA:
            raise PlanError(f"spectrum: expected one of {SPECTRA}, got {self.spectrum!r}")
        _check_shapes(self)

    @property
    def horizon(self) -> int:
        return self.uav_xy.shape[0]

    @property
    def num_uavs(self) -> int:
        return self.uav_xy.shape[1]

    @property
    def num_users(self) -> int:
        return self.user_xy.shape[0]

    def save(self, path: str | Path) -> None:
        """Write the plan as .npz atomically: a temporary file, then a rename."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as handle:
                np.savez(handle, spectrum=np.array(self.spectrum), **self.arrays())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in _ARRAYS}


def _check_shapes(plan: Plan) -> None:
    """Shapes that make a plan self-contradictory (not merely unlike its scenario)."""
    start, users, xy = plan.uav_start, plan.user_xy, plan.uav_xy
    if start.ndim != 2 or start.shape[1] != 2:
        raise PlanError(f"uav_start: expected shape [U,2], got {list(start.shape)}")
    if users.ndim != 2 or users.shape[1] != 2:
        raise PlanError(f"user_xy: expected shape [M,2], got {list(users.shape)}")
    u, m = start.shape[0], users.shape[0]
    if xy.ndim != 3 or xy.shape[1:] != (u, 2) or xy.shape[0] < 1:
        raise PlanError(f"uav_xy: expected shape [T,{u},2] (U = {u}), got {list(xy.shape)}")
    t = xy.shape[0]
    for name in ("association", "power"):
        shape = getattr(plan, name).shape
        if shape != (t, m):
            raise PlanError(
                f"{name}: expected shape [{t},{m}] (T = {t}, M = {m}), got {list(shape)}"
            )


def _header_shapes(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """(shape, dtype) of each array of an .npz from its .npy headers, without reading data."""
    out = {}
    with zipfile.ZipFile(path) as archive:
        for member in archive.namelist():
            if not member.endswith(".npy"):
                continue
            with archive.open(member) as handle:
                version = np.lib.format.read_magic(handle)
                if version not in ((1, 0), (2, 0)):
                    raise PlanError(f"{path}: {member} is .npy version {version}, not 1.0 or 2.0")
                read = (
                    np.lib.format.read_array_header_1_0
                    if version == (1, 0)
                    else np.lib.format.read_array_header_2_0
                )
                shape, _, dtype = read(handle)
            out[member[:-4]] = (shape, dtype)
    return out


def _check_headers(path: Path, headers: dict, scenario: Scenario | None) -> None:
    """Refuse, before any data is read, arrays of another shape than the plan of `scenario`
    has, larger or smaller (without a scenario, arrays larger than the largest scenario's): a
    1 KB file can claim a shape of many GiB."""
    if scenario is not None:
        t, u, m = scenario.horizon, scenario.num_uavs, scenario.num_users
    else:
        t, u, m = (int(LIMITS[key][1]) for key in ("horizon", "num_uavs", "num_users"))
    wanted = {
        "uav_start": (u, 2),
        "user_xy": (m, 2),
        "uav_xy": (t, u, 2),
        "association": (t, m),
        "power": (t, m),
        "spectrum": (),
    }
    for name, (shape, dtype) in headers.items():
        if dtype.hasobject:
            raise PlanError(f"{path}: {name} holds Python objects; a plan holds numbers only")
        want = wanted.get(name)
        if scenario is not None and want is not None and tuple(shape) != want:
            raise PlanError(
                f"{path}: {name} claims shape {list(shape)}, but a plan of this scenario has "
                f"{list(want)} (T = {t}, U = {u}, M = {m}); refused before reading it"
            )
        size = int(np.prod(shape, dtype=object)) if shape else 1
        limit = int(np.prod(want)) if want is not None else 0
        if size > limit:
            raise PlanError(
                f"{path}: {name} claims shape {list(shape)} ({size:,} values), more than "
                f"the largest allowed plan holds ({limit:,}); refused before reading it"
            )


def load_plan(path: str | Path, scenario: Scenario | None = None) -> Plan:
    """Read a plan .npz; a missing, unreadable, oversized or malformed file raises PlanError.

    Each array's header is checked against the plan of `scenario` (its shape exactly; without
    a scenario, against the largest scenario allowed) before its data is read."""
    path = Path(path)
    try:
        headers = _header_shapes(path)
        missing = [name for name in _ARRAYS if name not in headers]
        if missing:
            raise PlanError(f"{path}: missing arrays {missing}; a plan holds {list(_ARRAYS)}")
        _check_headers(path, headers, scenario)
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in _ARRAYS}
            spectrum = str(data["spectrum"]) if "spectrum" in data.files else "shared"
    except PlanError:
        raise
    except FileNotFoundError:
        raise PlanError(f"plan file {str(path)!r} does not exist") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise PlanError(f"{path}: not a readable .npz plan ({exc.__class__.__name__})") from None
    try:
        return Plan(**arrays, spectrum=spectrum)
    except PlanError as exc:
        raise PlanError(f"{path}: {exc}") from None


@dataclasses.dataclass
class Metrics:
    """docs/model.md's metrics of one plan, plus the findings of the feasibility check."""

    fairness_weighted_gbit: float
    total_gbit: float
    final_jain: float
    mean_jain: float
    user_throughput_gbit: list[float]
    collisions: int
    violations: list[str]
    rates: np.ndarray  # [T,M] bit/s, for figures
    jain: np.ndarray  # [T]

    @property
    def feasible(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (without the per-slot arrays)."""
        return {
            "fairness_weighted_gbit": self.fairness_weighted_gbit,
            "total_gbit": self.total_gbit,
            "final_jain": self.final_jain,
            "mean_jain": self.mean_jain,
            "user_throughput_gbit": self.user_throughput_gbit,
            "collisions": self.collisions,
            "violations": self.violations,
        }


def _find_violations(scenario: Scenario, plan: Plan, max_listed: int = 20) -> list[str]:
    found: list[str] = []

    def report(kind: str, items: np.ndarray, describe) -> None:
        if len(items):
            shown = "; ".join(describe(*i) for i in items[:3])
            more = f" (and {len(items) - 3} more)" if len(items) > 3 else ""
            found.append(f"{kind}: {shown}{more}")

    expected = {
        "horizon": (plan.horizon, scenario.horizon),
        "num_uavs": (plan.num_uavs, scenario.num_uavs),
        "num_users": (plan.num_users, scenario.num_users),
    }
    for key, (got, want) in expected.items():
        if got != want:
            found.append(f"shape: the plan has {key} = {got}, the scenario {want}")

    area, vtau = scenario.area, scenario.step_length
    tol_xy = _REL_TOL * max(area, vtau)
    path = np.concatenate([plan.uav_start[None], plan.uav_xy], axis=0)
    step = np.sqrt(((path[1:] - path[:-1]) ** 2).sum(-1))  # [T,U]
    report(
        f"speed: a step longer than V*tau = {vtau:g} m",
        np.argwhere(step > vtau + tol_xy),
        lambda t, u: f"UAV {u} slot {t + 1} moves {step[t, u]:.4g} m",
    )
    outside = (plan.uav_xy < -tol_xy) | (plan.uav_xy > area + tol_xy)
    report(
        f"area: a position outside [0, {area:g}]^2",
        np.argwhere(outside.any(-1)),
        lambda t, u: f"UAV {u} slot {t + 1} at {np.round(plan.uav_xy[t, u], 3).tolist()}",
    )
    p_tol = _REL_TOL * scenario.p_max
    report(
        f"power: outside [0, Pmax = {scenario.p_max:g} W]",
        np.argwhere((plan.power < -p_tol) | (plan.power > scenario.p_max + p_tol)),
        lambda t, m: f"GU {m} slot {t + 1} at {plan.power[t, m]:.4g} W",
    )
    report(
        f"association: outside 0..{plan.num_uavs}",
        np.argwhere((plan.association < 0) | (plan.association > plan.num_uavs)),
        lambda t, m: f"GU {m} slot {t + 1} asks for {plan.association[t, m]}",
    )
    if plan.num_uavs >= 2 and scenario.min_distance > 0:
        diff = plan.uav_xy[:, :, None] - plan.uav_xy[:, None]
        dist = np.sqrt((diff**2).sum(-1))
        iu = np.triu_indices(plan.num_uavs, 1)
        close = np.argwhere(dist[:, iu[0], iu[1]] < scenario.min_distance)
        report(
            f"collision: UAVs closer than l_min = {scenario.min_distance:g} m",
            close,
            lambda t, k: f"UAVs {iu[0][k]} and {iu[1][k]} at slot {t + 1}",
        )
    start, users = scenario.layout()
    for name, got, want in (("uav_start", plan.uav_start, start), ("user_xy", plan.user_xy, users)):
        if got.shape == want.shape and not np.allclose(got, want, rtol=0, atol=tol_xy):
            worst = float(np.abs(got - want).max())
            found.append(f"layout: {name} differs from the scenario's by up to {worst:.4g} m")
    return found[:max_listed]


def evaluate_plan(scenario: Scenario, plan: Plan | str | Path) -> Metrics:
    """Score a plan with docs/model.md's physics (float64) and list its violations.

    Infeasible plans are still scored; their findings are in `Metrics.violations`.
    Implements eqs. (3), (6)-(9) through `env.physics`, slot by slot in one batch.
    """
    if not isinstance(plan, Plan):
        plan = load_plan(plan, scenario)
    xy = torch.from_numpy(plan.uav_xy)  # [T,U,2]: the slots are the batch here
    users = torch.from_numpy(plan.user_xy).expand(plan.horizon, -1, -1)
    association = torch.from_numpy(plan.association)
    power = torch.from_numpy(plan.power)
    gain = physics.channel_gain(xy, users, scenario.height, scenario.rho0)
    # Out-of-range associations are listed as violations and request no service.
    valid = (association >= 0) & (association <= plan.num_uavs)
    association = torch.where(valid, association, torch.zeros_like(association))
    rates, _ = physics.slot_rates(
        gain, association, power, scenario.noise_power, scenario.bandwidth, plan.spectrum
    )
    # The slots are the batch above; the episode is a batch of one for eqs. (8)-(9).
    episode = rates.unsqueeze(0)
    cumulative, jain = (x[0] for x in physics.throughput_over_time(episode, scenario.slot))
    fairness_weighted = float(physics.fairness_weighted_throughput(episode, scenario.slot)[0])
    collisions = int(physics.count_collisions(xy, scenario.min_distance).sum())
    return Metrics(
        fairness_weighted_gbit=fairness_weighted / 1e9,
        total_gbit=float(cumulative[-1].sum()) / 1e9,
        final_jain=float(jain[-1]),
        mean_jain=float(jain.mean()),
        user_throughput_gbit=(cumulative[-1] / 1e9).tolist(),
        collisions=collisions,
        violations=_find_violations(scenario, plan),
        rates=rates.numpy(),
        jain=jain.numpy(),
    )
