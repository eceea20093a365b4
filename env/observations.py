"""The observation and state layout (Section 4, eqs. (12)-(14)): one definition of every offset.

Vectors are feature-major: a UAV sees its own xy, then the visibility flags of the other UAVs
(cyclic order u+1, u+2, ... mod U), their relative x, their relative y, then the GUs'
visibility flags, relative x, relative y, average throughputs and last powers. An entity out
of sensing range is zeros with a 0 flag. Positions are divided by the area, averages by
B tau log2(1 + Pmax rho0 / (N H^2)), powers by Pmax. The env builds its vectors in this order
from these segments and every reader (the local rule, agent-input builders, tests) takes
its slices from here.
"""

from __future__ import annotations

import dataclasses

from env.scenario import Scenario

# The relative-position segments of each agent type's observation (divided by the area).
RELATIVE_SEGMENTS = {"uav": ("uav_dx", "uav_dy", "gu_dx", "gu_dy"), "user": ("uav_dx", "uav_dy")}


@dataclasses.dataclass(frozen=True)
class VectorLayout:
    """Named consecutive segments of one vector: `layout["gu_visible"]` is its slice."""

    segments: tuple[tuple[str, int], ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.segments)

    @property
    def dim(self) -> int:
        return sum(size for _, size in self.segments)

    def __getitem__(self, name: str) -> slice:
        start = 0
        for segment, size in self.segments:
            if segment == name:
                return slice(start, start + size)
            start += size
        raise KeyError(f"no segment {name!r}; segments: {', '.join(self.names)}")


@dataclasses.dataclass(frozen=True)
class ObsLayout:
    """The UAV observation (eq. (12)), the GU observation (eq. (13)) and the state (eq. (14))."""

    uav: VectorLayout
    user: VectorLayout
    state: VectorLayout

    @classmethod
    def of(cls, scenario: Scenario) -> ObsLayout:
        u, m = scenario.num_uavs, scenario.num_users
        others = u - 1
        uav = VectorLayout(
            (
                ("own_xy", 2),
                ("uav_visible", others),
                ("uav_dx", others),
                ("uav_dy", others),
                ("gu_visible", m),
                ("gu_dx", m),
                ("gu_dy", m),
                ("gu_average", m),
                ("gu_power", m),
            )
        )
        user = VectorLayout(
            (
                ("own_xy", 2),
                ("last_association", u + 1),  # one-hot, 0 = none
                ("last_power", 1),
                ("uav_visible", u),
                ("uav_dx", u),
                ("uav_dy", u),
            )
        )
        state = VectorLayout(
            (
                ("uav_xy", 2 * u),
                ("user_xy", 2 * m),
                ("last_association", m * (u + 1)),
                ("last_power", m),
                ("average", m),
            )
        )
        return cls(uav, user, state)
