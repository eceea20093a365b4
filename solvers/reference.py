"""Reference plans every method is compared with: simple, feasible, fully known rules."""

from __future__ import annotations

import numpy as np

from env import Plan, Scenario
from solvers.association import candidate_trajectories, cluster_users, nearest_matching
from solvers.links import LinkPlan


def _nearest_plan(scenario: Scenario, uav_xy: np.ndarray) -> Plan:
    uav_start, users = scenario.layout()
    served = nearest_matching(scenario, uav_xy, users)
    links = LinkPlan(uav_xy, served, np.ones(served.shape))
    return links.to_plan(scenario, uav_start, users)


def hover_at_start_plan(scenario: Scenario) -> Plan:
    """UAVs stay where they start; each GU asks the nearest UAV at Pmax."""
    uav_start, _ = scenario.layout()
    return _nearest_plan(scenario, np.repeat(uav_start[None], scenario.horizon, axis=0))


def hover_at_centres_plan(scenario: Scenario) -> Plan:
    """UAVs fly straight to k-means centres of the GUs and hover; nearest association, Pmax."""
    uav_start, users = scenario.layout()
    owner = cluster_users(scenario, uav_start, users)
    xy = candidate_trajectories(scenario, uav_start, users, owner)["centre"]
    return _nearest_plan(scenario, xy)
