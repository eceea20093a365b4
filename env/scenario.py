"""The scenario: every parameter of the model (docs/model.md), loaded from YAML and validated.

A `Scenario` is frozen: the environment, the evaluator and the solver all read the same one.
Bad input raises `ScenarioError`, whose message names the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml


class ScenarioError(ValueError):
    """A scenario file or value that breaks the model's contract (docs/model.md)."""


@dataclasses.dataclass(frozen=True)
class Scenario:
    """System parameters; defaults are the paper's Table 2 and Section 6.1 (docs/model.md)."""

    num_uavs: int = 4
    num_users: int = 5
    area: float = 2000.0
    height: float = 100.0
    speed: float = 10.0
    slot: float = 10.0
    horizon: int = 150
    min_distance: float = 5.0
    bandwidth: float = 10e6
    rho0_db: float = -50.0
    noise_dbm_hz: float = -169.0
    p_max: float = 0.2
    power_levels: int = 5
    sense_range: float = 500.0
    reward_scale: float = 1e-9
    collision_penalty: float = -1.0
    seed: int = 0
    hover_action: bool = False
    # Explicit layout; when absent, `layout()` draws layout `seed` (env.layouts).
    uav_start: tuple[tuple[float, float], ...] | None = None
    user_positions: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        _validate(self)

    # Derived quantities (docs/model.md "Physics of one slot").
    @property
    def rho0(self) -> float:
        """Channel gain at the 1 m reference distance, linear."""
        return 10.0 ** (self.rho0_db / 10.0)

    @property
    def noise_power(self) -> float:
        """N = N0 B in watts (N0 given in dBm/Hz)."""
        return 10.0 ** (self.noise_dbm_hz / 10.0) * 1e-3 * self.bandwidth

    @property
    def step_length(self) -> float:
        """V tau: the distance a UAV flies in one slot (m)."""
        return self.speed * self.slot

    @property
    def power_values(self) -> np.ndarray:
        """The b power levels {0, Pmax/(b-1), ..., Pmax} in W."""
        return np.linspace(0.0, self.p_max, self.power_levels)

    @property
    def throughput_norm(self) -> float:
        """B tau log2(1 + Pmax rho0 / (N H^2)): the observation scale of average throughputs."""
        snr = self.p_max * self.rho0 / (self.noise_power * self.height**2)
        return self.bandwidth * self.slot * math.log2(1.0 + snr)

    def layout(self) -> tuple[np.ndarray, np.ndarray]:
        """UAV starts [U,2] and GU positions [M,2] of this scenario: layout `seed` of
        `env.layouts` (explicit positions win)."""
        from env.layouts import draw_layout  # env.layouts builds on this module

        return draw_layout(self, self.seed)

    def with_layout(self, uav_start: Any, user_positions: Any) -> Scenario:
        """The same scenario with an explicit layout (e.g. one episode of a batched env)."""
        return dataclasses.replace(
            self,
            uav_start=_as_points(uav_start),
            user_positions=_as_points(user_positions),
        )

    def replace(self, **changes: Any) -> Scenario:
        """A validated copy with some keys changed (same rules as the YAML loader)."""
        return from_dict({**to_dict(self), **changes})


_FIELDS = {f.name: f for f in dataclasses.fields(Scenario)}
_INT_KEYS = {"num_uavs", "num_users", "horizon", "power_levels", "seed"}
_BOOL_KEYS = {"hover_action"}
_POSITION_KEYS = {"uav_start", "user_positions"}
# Allowed values (docs/model.md): (low, high, low is allowed). The upper limits keep every
# derived quantity finite and every consumer's arrays to a size this toolkit can hold; they are
# far beyond the paper's scale (4 UAVs, 5 GUs, 150 slots over 2 km).
LIMITS: dict[str, tuple[float, float, bool]] = {
    "num_uavs": (1, 64, True),
    "num_users": (1, 256, True),
    "area": (0.0, 1e6, False),
    "height": (0.0, 1e5, False),
    "speed": (0.0, 1e4, False),
    "slot": (0.0, 1e4, False),
    "horizon": (1, 10_000, True),
    "min_distance": (0.0, 1e6, True),
    "bandwidth": (0.0, 1e12, False),
    "rho0_db": (-200.0, 50.0, True),
    "noise_dbm_hz": (-300.0, 0.0, True),
    "p_max": (0.0, 1e3, False),
    "power_levels": (2, 256, True),
    "sense_range": (0.0, 1e7, True),
    "seed": (0, 2**63 - 1, True),
}


def closest_pair(points: np.ndarray) -> float:
    if len(points) < 2:
        return math.inf
    diff = points[:, None, :] - points[None, :, :]
    dist = np.sqrt((diff**2).sum(-1))
    return float(dist[np.triu_indices(len(points), 1)].min())


def _as_points(value: Any) -> tuple[tuple[float, float], ...]:
    array = np.asarray(value, dtype=float)
    return tuple((float(x), float(y)) for x, y in array.reshape(-1, 2))


def _check_type(key: str, value: Any) -> Any:
    """Coerce a YAML value to its field's type, or raise naming the key."""
    if key in _BOOL_KEYS:
        if not isinstance(value, bool):
            raise ScenarioError(f"{key}: expected true or false, got {value!r}")
        return value
    if isinstance(value, bool):
        raise ScenarioError(f"{key}: expected a number, got {value!r}")
    if key in _INT_KEYS:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int):
            raise ScenarioError(f"{key}: expected an integer, got {value!r}")
        return value
    if isinstance(value, str):
        # PyYAML (YAML 1.1) reads `10e6` as a string; accept what float() reads as a number.
        try:
            value = float(value)
        except ValueError:
            raise ScenarioError(f"{key}: expected a number, got {value!r}") from None
    if not isinstance(value, (int, float)):
        raise ScenarioError(f"{key}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(f"{key}: expected a finite number, got {value!r}")
    return value


def _check_points(key: str, value: Any, count: int, count_key: str) -> tuple:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{key}: expected a list of [x, y] pairs, got {value!r}") from None
    if array.shape != (count, 2):
        raise ScenarioError(
            f"{key}: expected shape [{count}, 2] ({count_key} = {count}), got {list(array.shape)}"
        )
    if not np.isfinite(array).all():
        raise ScenarioError(f"{key}: positions must be finite numbers")
    return _as_points(array)


def _validate(s: Scenario) -> None:
    for key in _FIELDS:
        value = getattr(s, key)
        if key in _POSITION_KEYS:
            continue
        object.__setattr__(s, key, _check_type(key, value))
    for key, (low, high, closed) in LIMITS.items():
        value = getattr(s, key)
        if not (low <= value if closed else low < value) or value > high:
            bracket = "[" if closed else "("
            raise ScenarioError(f"{key}: must be in {bracket}{low:g}, {high:g}], got {value!r}")
    for key, count, count_key in (
        ("uav_start", s.num_uavs, "num_uavs"),
        ("user_positions", s.num_users, "num_users"),
    ):
        value = getattr(s, key)
        if value is None:
            continue
        points = _check_points(key, value, count, count_key)
        object.__setattr__(s, key, points)
        array = np.asarray(points)
        outside = np.flatnonzero(((array < 0) | (array > s.area)).any(axis=1))
        if outside.size:
            i = int(outside[0])
            raise ScenarioError(
                f"{key}[{i}] = {list(points[i])} lies outside the area [0, {s.area:g}]^2"
            )
    if s.uav_start is not None and closest_pair(np.asarray(s.uav_start)) < s.min_distance:
        raise ScenarioError(
            f"uav_start: two UAVs start {closest_pair(np.asarray(s.uav_start)):.3g} m apart, "
            f"closer than min_distance = {s.min_distance:g} m"
        )


def to_dict(s: Scenario) -> dict[str, Any]:
    """Plain dict of the scenario (positions as lists), suitable for YAML/JSON/checkpoints."""
    out: dict[str, Any] = {}
    for key in _FIELDS:
        value = getattr(s, key)
        if key in _POSITION_KEYS and value is not None:
            value = [list(p) for p in value]
        out[key] = value
    return out


def from_dict(data: Any, source: str = "scenario") -> Scenario:
    """Build a Scenario from a mapping, rejecting unknown keys with a suggestion."""
    if data is None:
        raise ScenarioError(
            f"{source}: empty; give at least one key (missing keys take the paper's defaults, "
            "e.g. `num_uavs: 4`)"
        )
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a mapping of keys to values, got {data!r}")
    for key in data:
        if key not in _FIELDS:
            close = difflib.get_close_matches(str(key), list(_FIELDS), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ScenarioError(f"{source}: unknown key {key!r}{hint}")
    return Scenario(**data)


class _DuplicateKey(ValueError):
    pass


class _UniqueKeyLoader(yaml.SafeLoader):
    """`yaml.safe_load` that refuses a key given twice (PyYAML silently keeps the last)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                line = key_node.start_mark.line + 1
                raise _DuplicateKey(f"key {key!r} given twice (again on line {line})")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario YAML file (safe: plain data only, each key once); missing keys take the
    model's defaults."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {str(path)!r}: {exc.strerror}") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except _DuplicateKey as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    try:
        return from_dict(data, source=str(path))
    except ScenarioError as exc:
        message = str(exc)
        prefix = "" if message.startswith(str(path)) else f"{path}: "
        raise ScenarioError(prefix + message) from None
