"""What each scheme (docs/model.md, "Schemes") lets the centralized planner choose.

- TAPC: trajectory, association and power.
- TPC: trajectory and power; every GU asks the UAV with the largest channel gain.
- TC: trajectory only; largest-gain association, every GU at Pmax.
- FDMA-TAC: trajectory and association; every GU at Pmax, UAV u owns the band B/U alone.

The planner works on a link plan (the per-slot matching that scheduling yields); `plan` turns
it into the env's plan under the scheme's rules, and `rematch` re-derives the matching that a
fixed association rule implies on a new trajectory.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from env import Plan, Scenario, Scheme
from policies.reference import channel_gains, nearest_matching
from solvers.links import LinkPlan


@dataclasses.dataclass(frozen=True)
class SchemeRules:
    scheme: Scheme
    objective: str = "gamma_f"  # solvers.settings.OBJECTIVES

    def score(self, metrics) -> float:
        """The evaluator's value of a plan under the objective (Gbit)."""
        if self.objective == "sum_rate":
            return metrics.total_gbit
        return metrics.fairness_weighted_gbit

    @property
    def spectrum(self) -> str:
        return "fdma" if self.scheme is Scheme.FDMA_TAC else "shared"

    @property
    def free_association(self) -> bool:
        return self.scheme in (Scheme.TAPC, Scheme.FDMA_TAC)

    @property
    def free_power(self) -> bool:
        return self.scheme in (Scheme.TAPC, Scheme.TPC)

    def normalize(self, links: LinkPlan) -> LinkPlan:
        """Links with the scheme's fixed power (Pmax on every link where power is not free)."""
        if self.free_power:
            return links
        return LinkPlan(links.uav_xy, links.served, np.where(links.served >= 0, 1.0, 0.0))

    def rematch(self, scenario: Scenario, links: LinkPlan, users: np.ndarray) -> LinkPlan:
        """Under a fixed association, the matching its rule gives on this trajectory (links
        that stay keep their power, new ones start at Pmax); otherwise the links as they are."""
        if self.free_association:
            return self.normalize(links)
        return self.normalize(links.with_matching(nearest_matching(scenario, links.uav_xy, users)))

    def plan(
        self, scenario: Scenario, links: LinkPlan, uav_start: np.ndarray, users: np.ndarray
    ) -> Plan:
        """The env's plan of `links` under the scheme's rules."""
        links = self.normalize(links)
        association, power = links.association_power(scenario, len(users))
        if not self.free_association:
            # Every GU asks its largest-gain UAV; only the scheduled one transmits under TPC
            # (the others choose power 0), all transmit at Pmax under TC.
            gain = channel_gains(scenario, links.uav_xy, users)
            association = gain.argmax(axis=1) + 1
        if not self.free_power:
            power = np.full(power.shape, scenario.p_max)
        return Plan(uav_start, users, links.uav_xy, association, power, spectrum=self.spectrum)


def rules_of(scheme: Scheme | str, objective: str = "gamma_f") -> SchemeRules:
    return SchemeRules(Scheme.parse(scheme), objective)
