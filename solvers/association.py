"""Association heuristics and the initial trajectories they imply.

Each heuristic turns a trajectory into a per-slot matching `served` [T,U] (the GU each UAV
serves, -1 for none); the solver re-derives it from the current trajectory between BCD rounds.

- `nearest`: each GU asks for the UAV with the largest channel gain; each UAV then serves the
  strongest GU that asked (docs/model.md item 3).
- `pf`: per slot, a maximum-weight matching of GUs to UAVs with weights rate / running average
  (proportional-fair scheduling), so GUs with low throughput so far are favoured.
- `visit`: GUs are clustered to UAVs once; a UAV with several GUs time-shares them, serving in
  each slot the one of its own GUs with the best rate / running average.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from env import Scenario
from policies.reference import centre_trajectory, channel_gains, nearest_matching, route
from solvers.settings import ASSOCIATIONS


def interference_free_rate(scenario: Scenario, uav_xy: np.ndarray, users: np.ndarray) -> np.ndarray:
    """log2(1 + Pmax g / N) [T,U,M]: the spectral efficiency of each link at full power alone."""
    return np.log2(
        1.0 + scenario.p_max * channel_gains(scenario, uav_xy, users) / scenario.noise_power
    )


def _running_pf(rate: np.ndarray, choose) -> np.ndarray:
    """Slot by slot, let `choose(t, weights)` pick served [U]; weights = rate / running average."""
    t_len, u_len, m_len = rate.shape
    served = np.full((t_len, u_len), -1, dtype=int)
    total = np.zeros(m_len)
    floor = 1e-3 * max(float(rate.max()), 1e-12)
    for t in range(t_len):
        average = total / max(t, 1)
        weights = rate[t] / (average + floor)[None, :]
        served[t] = choose(t, weights)
        mask = served[t] >= 0
        total[served[t][mask]] += rate[t, np.flatnonzero(mask), served[t][mask]]
    return served


def pf_matching(scenario: Scenario, uav_xy: np.ndarray, users: np.ndarray) -> np.ndarray:
    """Per slot, the matching of GUs to UAVs with the largest sum of rate / running average."""
    rate = interference_free_rate(scenario, uav_xy, users)

    def choose(t: int, weights: np.ndarray) -> np.ndarray:
        rows, cols = linear_sum_assignment(weights, maximize=True)
        out = np.full(weights.shape[0], -1, dtype=int)
        out[rows] = cols
        return out

    return _running_pf(rate, choose)


def visit_matching(
    scenario: Scenario, uav_xy: np.ndarray, users: np.ndarray, owner: np.ndarray
) -> np.ndarray:
    """Each UAV time-shares its own GUs: the best rate / running average among them [T,U]."""
    rate = interference_free_rate(scenario, uav_xy, users)
    own = owner[None, :] == np.arange(uav_xy.shape[1])[:, None]  # [U,M]

    def choose(t: int, weights: np.ndarray) -> np.ndarray:
        masked = np.where(own, weights, -np.inf)
        return np.where(own.any(axis=1), masked.argmax(axis=1), -1)

    return _running_pf(rate, choose)


def matching(
    kind: str,
    scenario: Scenario,
    uav_xy: np.ndarray,
    users: np.ndarray,
    owner: np.ndarray,
) -> np.ndarray:
    """The matching of heuristic `kind` on trajectory `uav_xy` [T,U,2]."""
    if kind == "nearest":
        return nearest_matching(scenario, uav_xy, users)
    if kind == "pf":
        return pf_matching(scenario, uav_xy, users)
    if kind == "visit":
        return visit_matching(scenario, uav_xy, users, owner)
    raise ValueError(f"--association: unknown value {kind!r}; allowed: {', '.join(ASSOCIATIONS)}")


def visit_order(start: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Nearest-neighbour tour through `points` from `start` (indices)."""
    left = list(range(len(points)))
    order, pos = [], start
    while left:
        nxt = min(left, key=lambda i: float(np.linalg.norm(points[i] - pos)))
        order.append(nxt)
        left.remove(nxt)
        pos = points[nxt]
    return np.array(order, dtype=int)


def candidate_trajectories(
    scenario: Scenario, uav_start: np.ndarray, users: np.ndarray, owner: np.ndarray
) -> dict[str, np.ndarray]:
    """Feasible starting trajectories [T,U,2]: hover over each UAV's cluster centre, or cycle
    over its GUs with a few dwell times. A UAV with one GU flies to it and hovers; one with
    none stays where it starts."""
    t_len, u_len = scenario.horizon, len(uav_start)
    candidates = {"centre": centre_trajectory(scenario, uav_start, users, owner)}
    for dwell in (5, 10, 20):
        xy = np.zeros((t_len, u_len, 2))
        for u in range(u_len):
            mine = users[owner == u]
            if len(mine) == 0:
                waypoints = uav_start[u][None]
            elif len(mine) == 1:
                waypoints = mine.mean(axis=0, keepdims=True)
            else:
                waypoints = mine[visit_order(uav_start[u], mine)]
            xy[:, u] = route(scenario, uav_start[u], waypoints, dwell, t_len)
        candidates[f"cycle-{dwell}"] = xy
    return candidates


def roaming_trajectories(
    scenario: Scenario, uav_start: np.ndarray, users: np.ndarray, dwell: int = 5
) -> list[np.ndarray]:
    """One start [T,U,2] per UAV u: u roams a tour of the GUs the others leave, the others fly
    to one GU each (the assignment nearest their starts) and hover over it. Plans of this
    shape, one UAV time-sharing the GUs that no UAV hovers over, are what BCD's clustered
    starts miss (an independent optimizer found them). With no GU left the roamer tours them
    all."""
    t_len, u_len = scenario.horizon, len(uav_start)
    out = []
    for roamer in range(u_len):
        others = [u for u in range(u_len) if u != roamer]
        xy = np.zeros((t_len, u_len, 2))
        taken: set[int] = set()
        if others:
            dist = np.linalg.norm(uav_start[others][:, None] - users[None], axis=-1)
            rows, cols = linear_sum_assignment(dist)
            taken = set(cols.tolist())
            for r, c in zip(rows, cols, strict=True):
                xy[:, others[r]] = route(scenario, uav_start[others[r]], users[c][None], 0, t_len)
            for u in set(others) - {others[r] for r in rows}:  # more UAVs than GUs: stay
                xy[:, u] = uav_start[u]
        left = [m for m in range(len(users)) if m not in taken] or list(range(len(users)))
        tour = users[left][visit_order(uav_start[roamer], users[left])]
        xy[:, roamer] = route(scenario, uav_start[roamer], tour, dwell, t_len)
        out.append(xy)
    return out
