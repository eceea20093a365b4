"""The four communication schemes of Section 6.3 (docs/model.md "Schemes"): who decides what."""

from __future__ import annotations

import dataclasses
import enum
from typing import TYPE_CHECKING

from env.scenario import Scenario

if TYPE_CHECKING:  # light to import: configs name a scheme without loading torch
    import torch


class Scheme(str, enum.Enum):
    """TAPC is the paper's; TPC, TC and FDMA-TAC are its benchmark schemes."""

    TAPC = "tapc"
    TPC = "tpc"
    TC = "tc"
    FDMA_TAC = "fdma_tac"

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Every scheme's name, as a config or a command line gives it."""
        return tuple(s.value for s in cls)

    @property
    def gu_names_uav(self) -> bool:
        """Whether a GU's action names the UAV it associates with (TAPC, FDMA-TAC)."""
        return self in (Scheme.TAPC, Scheme.FDMA_TAC)

    @classmethod
    def parse(cls, value: str | Scheme) -> Scheme:
        try:
            return cls(value.lower() if isinstance(value, str) else value)
        except ValueError:
            allowed = ", ".join(s.value for s in cls)
            raise ValueError(f"scheme: unknown value {value!r}; allowed: {allowed}") from None


@dataclasses.dataclass(frozen=True)
class ActionLayout:
    """Action counts of one scheme on one scenario."""

    scheme: Scheme
    num_uav_actions: int
    num_user_actions: int  # 0 when GUs are not agents (TC)
    spectrum: str  # "shared" or "fdma"

    @property
    def user_agents(self) -> bool:
        return self.num_user_actions > 0


def action_layout(scenario: Scenario, scheme: Scheme | str) -> ActionLayout:
    """UAV: 4 directions (+ hover when enabled); GU actions per docs/model.md's scheme table."""
    scheme = Scheme.parse(scheme)
    uav_actions = 5 if scenario.hover_action else 4
    b, u = scenario.power_levels, scenario.num_uavs
    user_actions = {
        Scheme.TAPC: b * (u + 1),
        Scheme.TPC: b,
        Scheme.TC: 0,
        Scheme.FDMA_TAC: u + 1,
    }[scheme]
    spectrum = "fdma" if scheme is Scheme.FDMA_TAC else "shared"
    return ActionLayout(scheme, uav_actions, user_actions, spectrum)


def decode_user_actions(
    layout: ActionLayout,
    user_actions: torch.Tensor | None,
    gain: torch.Tensor,
    power_values: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Turn GU actions [B,M] into (association [B,M] in 0..U, power [B,M] in W).

    TAPC: index = a*b + level. TPC: level; association to the largest-g UAV.
    TC: largest-g association at Pmax. FDMA-TAC: association; power Pmax.
    `gain` [B,U,M] is the slot's channel, used by the fixed largest-g rule.
    """
    import torch

    b = power_values.shape[0]
    scheme = layout.scheme
    if scheme in (Scheme.TPC, Scheme.TC):
        # argmax picks the lowest UAV index on a tie, as scheduling does.
        association = gain.argmax(dim=1) + 1
    if scheme is Scheme.TAPC:
        association = torch.div(user_actions, b, rounding_mode="floor")
        power = power_values[user_actions - association * b]
    elif scheme is Scheme.TPC:
        power = power_values[user_actions]
    elif scheme is Scheme.FDMA_TAC:
        association = user_actions
        power = power_values[-1].expand(association.shape)
    else:
        power = power_values[-1].expand(association.shape)
    return association, power
