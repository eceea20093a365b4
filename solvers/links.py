"""The solver's view of a plan: a trajectory, a per-slot matching of UAVs to GUs, and powers.

Strongest-channel scheduling (docs/model.md item 3) serves at most one GU per UAV per slot, so any
plan's service pattern is a matching; the solver plans that matching directly. A GU that is
not matched in a slot is given association 0 and power 0: it requests no service and causes
no interference.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from env import Plan, Scenario, physics
from policies.reference import channel_gains


@dataclasses.dataclass
class LinkPlan:
    """uav_xy [T,U,2] in m; served [T,U]: index of the GU UAV u serves in slot t, -1 for none;
    power [T,U]: that GU's transmit power over Pmax, in [0, 1]."""

    uav_xy: np.ndarray
    served: np.ndarray
    power: np.ndarray

    def copy(self) -> LinkPlan:
        return LinkPlan(self.uav_xy.copy(), self.served.copy(), self.power.copy())

    def with_matching(self, served: np.ndarray) -> LinkPlan:
        """The same trajectory with matching `served`: links that stay keep their power, new
        ones start at Pmax."""
        power = np.where(served == self.served, self.power, 1.0)
        return LinkPlan(self.uav_xy, served, np.where(served >= 0, power, 0.0))

    def association_power(self, scenario: Scenario, num_users: int):
        """association [T,M] (u+1 for each matched, powered GU) and power [T,M] in W."""
        t_len = self.served.shape[0]
        association = np.zeros((t_len, num_users), dtype=np.int64)
        power = np.zeros((t_len, num_users))
        t_idx, u_idx = np.nonzero((self.served >= 0) & (self.power > 0))
        m_idx = self.served[t_idx, u_idx]
        association[t_idx, m_idx] = u_idx + 1
        power[t_idx, m_idx] = np.clip(self.power[t_idx, u_idx], 0.0, 1.0) * scenario.p_max
        return association, power

    def to_plan(self, scenario: Scenario, uav_start: np.ndarray, users: np.ndarray) -> Plan:
        """The env's plan: association u+1 and power p*Pmax for each matched (and powered) GU."""
        association, power = self.association_power(scenario, len(users))
        return Plan(uav_start, users, self.uav_xy, association, power)


def link_rates(scenario: Scenario, links: LinkPlan, users: np.ndarray) -> np.ndarray:
    """Per-GU rates [T,M] (bit/s) of a link plan, by the env's own scheduling and SINR."""
    association, power = links.association_power(scenario, len(users))
    rates, _ = physics.slot_rates(
        torch.from_numpy(channel_gains(scenario, links.uav_xy, users)),
        torch.from_numpy(association),
        torch.from_numpy(power),
        scenario.noise_power,
        scenario.bandwidth,
    )
    return rates.numpy()


def project_feasible(scenario: Scenario, uav_xy: np.ndarray, uav_start: np.ndarray) -> np.ndarray:
    """Repair solver round-off: shorten steps to at most V*tau and clip to the area."""
    out = uav_xy.copy()
    prev = uav_start
    limit = scenario.step_length * (1 - 1e-9)
    for t in range(out.shape[0]):
        step = out[t] - prev
        length = np.linalg.norm(step, axis=-1, keepdims=True)
        scale = np.minimum(1.0, limit / np.maximum(length, 1e-300))
        out[t] = np.clip(prev + step * scale, 0.0, scenario.area)
        prev = out[t]
    return out
