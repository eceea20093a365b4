"""The trajectory block: SCA over the UAV positions, matching and powers fixed.

In km, with a_j = x_j Pmax rho0 / N (km^2) for each transmitting link j of slot t and
z_uj = |q_u - w_j|^2, the rate of the link l served by UAV u is (nats/Hz)

    r_l = log(1 + sum_j a_j / (H^2 + z_uj)) - log(1 + sum_{j != l} a_j / (H^2 + z_uj)).

In the style of Wu, Zeng and Zhang (IEEE TWC 2018):
- the first term is convex in z, so its first-order expansion in z is a global lower bound;
  its coefficients are negative and z is convex in q, so the bound is concave in q;
- the second term, log(1 + I), is concave in the interference I, so it is at most its tangent
  log(1 + I0) + (I - I0) / (1 + I0); each interfering distance is bounded from below through
  its linearization |q_u - w_j|^2 >= |q0 - w_j|^2 + 2 (q0 - w_j).(q_u - q0) =: lin_j(q) (a
  tangent of a convex function), so I <= sum_j a_j / (H^2 + lin_j(q)), convex in q
  (inv_pos of an affine function); subtracting keeps a concave lower bound of r_l.
Both are tight at the current trajectory q0. Interference at UAV u depends only on q_u.
Constraints: |q[t] - q[t-1]| <= V tau (and from the start), the area box, and the collision
constraint |q_u - q_v| >= l_min linearized at q0 (a restriction, so every iterate is safe).
"""

from __future__ import annotations

import dataclasses
import time

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from env import Scenario
from solvers.convex import BlockStats, solve
from solvers.links import LinkPlan
from solvers.power import surrogate_objective

KM = 1e-3
# The linearized collision constraint asks for a little more than l_min so that solver
# round-off never leaves a pair just under it.
COLLISION_MARGIN = 1.01


@dataclasses.dataclass
class TrajectoryBlock:
    problem: cp.Problem
    q: cp.Variable  # [T*U, 2] km, row t*U + u
    # H^2 + lin_j(q) per interfering pair and the link that receives it; the bound holds
    # where these are positive (the domain of inv_pos, which the solver enforces).
    interference_floor: cp.Expression | None
    interference_receiver: np.ndarray
    rates: cp.Expression
    transmitting: np.ndarray  # [T,U] mask of links in the objective

    def solve(self, stats: BlockStats, built_at: float) -> np.ndarray | None:
        if not solve(self.problem, stats, built_at):
            return None
        return self.q.value


def _selection(rows: np.ndarray, size: int) -> sp.csr_matrix:
    return sp.csr_matrix(
        (np.ones(len(rows)), (np.arange(len(rows)), rows)), shape=(len(rows), size)
    )


def build_trajectory_block(
    scenario: Scenario,
    links: LinkPlan,
    users: np.ndarray,
    uav_start: np.ndarray,
    surrogate: str = "pf",
) -> TrajectoryBlock:
    t_len, u_len = links.served.shape
    n_rows = t_len * u_len
    h2 = (scenario.height * KM) ** 2
    c = scenario.p_max * scenario.rho0 / scenario.noise_power * KM**2
    q0 = links.uav_xy.reshape(n_rows, 2) * KM
    w = users * KM
    transmitting = (links.served >= 0) & (links.power > 0)
    t_idx, u_idx = np.nonzero(transmitting)
    m_idx = links.served[t_idx, u_idx]
    n = len(t_idx)
    a = c * links.power[t_idx, u_idx]
    link_row = t_idx * u_len + u_idx

    # Every ordered pair (receiver link l, transmitter link j) within a slot, j = l included.
    starts = np.searchsorted(t_idx, np.arange(t_len + 1))
    pr, pj = [], []
    for t in range(t_len):
        ids = np.arange(starts[t], starts[t + 1])
        pr.append(np.repeat(ids, len(ids)))
        pj.append(np.tile(ids, len(ids)))
    pr = np.concatenate(pr) if pr else np.zeros(0, int)
    pj = np.concatenate(pj) if pj else np.zeros(0, int)
    rows = link_row[pr]
    wj = w[m_idx[pj]]
    z0 = ((q0[rows] - wj) ** 2).sum(-1)
    received0 = a[pj] / (h2 + z0)
    s0 = 1.0 + np.bincount(pr, received0, minlength=n)
    slope = -(a[pj] / (h2 + z0) ** 2) / s0[pr]  # d/dz of log(1 + sum a/(H^2 + z)) < 0

    q = cp.Variable((n_rows, 2), name="q_km")
    select = _selection(rows, n_rows)
    z = cp.sum(cp.square(select @ q - wj), axis=1)
    to_link = sp.csr_matrix((np.ones(len(pr)), (pr, np.arange(len(pr)))), shape=(n, len(pr)))
    useful = np.log(s0) + to_link @ cp.multiply(slope, z - z0)

    interf = pr != pj
    interference_terms = cp.Constant(np.zeros(n))
    floor, ir = None, np.zeros(0, dtype=int)
    if interf.any():
        # -log(1 + I) >= -log(1 + I0) - (I - I0) / (1 + I0)  (log is concave), and each
        # interferer's a / (H^2 + z) <= a / (H^2 + lin(q)) with lin the tangent of z at q0.
        ir = pr[interf]
        ir_rows = link_row[ir]
        base = q0[ir_rows] - wj[interf]
        lin = z0[interf] + cp.sum(
            cp.multiply(2.0 * base, _selection(ir_rows, n_rows) @ q - q0[ir_rows]), axis=1
        )
        interference0 = np.bincount(ir, received0[interf], minlength=n)
        floor = h2 + lin
        bound = cp.multiply(a[pj[interf]], cp.inv_pos(floor))
        to_recv = sp.csr_matrix((np.ones(len(ir)), (ir, np.arange(len(ir)))), shape=(n, len(ir)))
        interference_terms = np.log1p(interference0) + (to_recv @ bound - interference0) / (
            1.0 + interference0
        )
    rates = useful - interference_terms

    m_of = np.zeros(n, dtype=int) if n == 0 else m_idx
    sums = sp.csr_matrix((np.ones(n), (m_of, np.arange(n))), shape=(len(users), n))
    has = np.asarray(sums.sum(axis=1)).ravel() > 0
    objective = surrogate_objective(sums[has] @ rates, surrogate)

    vtau = scenario.step_length * KM
    start = uav_start * KM
    constraints = [q >= 0, q <= scenario.area * KM]
    constraints.append(cp.norm(q[:u_len] - start, 2, axis=1) <= vtau)
    if t_len > 1:
        constraints.append(cp.norm(q[u_len:] - q[:-u_len], 2, axis=1) <= vtau)
    if u_len > 1 and scenario.min_distance > 0:
        iu, iv = np.triu_indices(u_len, 1)
        ru = (np.arange(t_len)[:, None] * u_len + iu[None, :]).reshape(-1)
        rv = (np.arange(t_len)[:, None] * u_len + iv[None, :]).reshape(-1)
        d0 = q0[ru] - q0[rv]
        diff = _selection(ru, n_rows) @ q - _selection(rv, n_rows) @ q
        need = (COLLISION_MARGIN * scenario.min_distance * KM) ** 2 + (d0**2).sum(-1)
        constraints.append(cp.sum(cp.multiply(2.0 * d0, diff), axis=1) >= need)
    problem = cp.Problem(cp.Maximize(objective), constraints)
    return TrajectoryBlock(problem, q, floor, ir, rates, transmitting)


def trajectory_step(
    scenario: Scenario,
    links: LinkPlan,
    users: np.ndarray,
    uav_start: np.ndarray,
    surrogate: str,
    stats: BlockStats,
) -> LinkPlan:
    """One SCA step on the trajectory; the previous iterate is kept if Clarabel fails twice."""
    start = time.perf_counter()
    if not ((links.served >= 0) & (links.power > 0)).any():
        return links
    block = build_trajectory_block(scenario, links, users, uav_start, surrogate)
    q = block.solve(stats, start)
    if q is None:
        return links
    out = links.copy()
    out.uav_xy = q.reshape(links.uav_xy.shape) / KM
    return out
