"""Reference plans every method is compared with: simple, feasible, fully known rules.

Their pieces (clustering GUs to UAVs, flying a route, the largest-gain association) are also
the centralized solver's starting points (`solvers.association`).
"""

from __future__ import annotations

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.optimize import linear_sum_assignment

from env import Plan, Scenario, physics


def channel_gains(scenario: Scenario, uav_xy: np.ndarray, users: np.ndarray) -> np.ndarray:
    """Channel gains [T,U,M] of eq. (3) along a trajectory [T,U,2] (slots as the batch)."""
    users = np.broadcast_to(users, (uav_xy.shape[0], *users.shape))
    return physics.channel_gain(uav_xy, users, scenario.height, scenario.rho0)


def nearest_matching(scenario: Scenario, uav_xy: np.ndarray, users: np.ndarray) -> np.ndarray:
    """Largest-gain association, then the env's strongest-channel scheduling: served [T,U]
    (the GU each UAV serves, -1 for none)."""
    g = channel_gains(scenario, uav_xy, users)  # [T,U,M]
    association = g.argmax(axis=1) + 1
    served = physics.schedule(g, association, np.ones(association.shape))  # [T,U,M]
    return np.where(served.any(axis=2), served.argmax(axis=2), -1)


def cluster_users(scenario: Scenario, uav_start: np.ndarray, users: np.ndarray) -> np.ndarray:
    """owner [M]: the UAV each GU is clustered to (k-means on GU positions, k = min(U, M),
    clusters matched to UAVs by the shortest total flight from the starts)."""
    u, m = len(uav_start), len(users)
    k = min(u, m)
    if k == m:
        centres, labels = users.copy(), np.arange(m)
    else:
        centres, labels = kmeans2(users, k, seed=0, minit="++", iter=50)
        # k-means can empty a cluster; then give each point its nearest remaining centre.
        used = np.unique(labels)
        centres = centres[used]
        labels = np.searchsorted(used, labels)
        k = len(used)
    cost = np.linalg.norm(uav_start[:, None, :] - centres[None, :, :], axis=-1)  # [U,k]
    uav_of_cluster = np.empty(k, dtype=int)
    rows, cols = linear_sum_assignment(cost)
    uav_of_cluster[cols] = rows
    return uav_of_cluster[labels]


def route(
    scenario: Scenario, start: np.ndarray, waypoints: np.ndarray, dwell: int, horizon: int
) -> np.ndarray:
    """Positions [T,2] of a UAV that flies straight at speed V to each waypoint in turn,
    stays `dwell` slots there, and cycles through the waypoints (one waypoint: hover there)."""
    out = np.zeros((horizon, 2))
    pos = np.asarray(start, dtype=float).copy()
    step = scenario.step_length * (1 - 1e-9)
    k, wait = 0, 0
    for t in range(horizon):
        if wait > 0:
            wait -= 1
        else:
            gap = waypoints[k] - pos
            dist = float(np.linalg.norm(gap))
            if dist <= step:
                pos = np.asarray(waypoints[k], dtype=float).copy()
                k, wait = (k + 1) % len(waypoints), dwell
            else:
                pos = pos + gap * (step / dist)
        out[t] = pos
    return out


def centre_trajectory(
    scenario: Scenario, uav_start: np.ndarray, users: np.ndarray, owner: np.ndarray
) -> np.ndarray:
    """[T,U,2]: each UAV flies straight to the centre of its GUs and hovers (one without GUs
    stays where it starts)."""
    xy = np.zeros((scenario.horizon, len(uav_start), 2))
    for u in range(len(uav_start)):
        mine = users[owner == u]
        waypoint = mine.mean(axis=0, keepdims=True) if len(mine) else uav_start[u][None]
        xy[:, u] = route(scenario, uav_start[u], waypoint, 0, scenario.horizon)
    return xy


def nearest_plan(scenario: Scenario, uav_xy: np.ndarray) -> Plan:
    """The plan of trajectory `uav_xy` where each GU asks the nearest UAV at Pmax."""
    uav_start, users = scenario.layout()
    served = nearest_matching(scenario, uav_xy, users)
    t_idx, u_idx = np.nonzero(served >= 0)
    association = np.zeros((scenario.horizon, len(users)), dtype=np.int64)
    power = np.zeros((scenario.horizon, len(users)))
    association[t_idx, served[t_idx, u_idx]] = u_idx + 1
    power[t_idx, served[t_idx, u_idx]] = scenario.p_max
    return Plan(uav_start, users, uav_xy, association, power)


def hover_at_start_plan(scenario: Scenario) -> Plan:
    """UAVs stay where they start; each GU asks the nearest UAV at Pmax."""
    uav_start, _ = scenario.layout()
    return nearest_plan(scenario, np.repeat(uav_start[None], scenario.horizon, axis=0))


def hover_at_centres_plan(scenario: Scenario) -> Plan:
    """UAVs fly straight to k-means centres of the GUs and hover; nearest association, Pmax."""
    uav_start, users = scenario.layout()
    owner = cluster_users(scenario, uav_start, users)
    return nearest_plan(scenario, centre_trajectory(scenario, uav_start, users, owner))
