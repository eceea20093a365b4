"""The power block: SCA over the GUs' transmit powers, trajectory and matching fixed.

In scaled units (powers over Pmax, received powers over the noise N), the rate of link l
(UAV u serving GU m in slot t), in nats per Hz, is

    r_l(x) = log(1 + sum_{l' in slot t} H[l,l'] x_l') - log(1 + sum_{l' != l} H[l,l'] x_l'),

with H[l,l'] = Pmax g[u_l, m_l'] / N. The first term is concave. The second is concave too,
so its tangent at the current powers x0 is a global upper bound of it; subtracting the
tangent gives a concave lower bound of r_l, tight at x0 (the power subproblem of Wu, Zeng
and Zhang, IEEE TWC 2018, in log form).
"""

from __future__ import annotations

import dataclasses
import time

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from env import Scenario
from policies.reference import channel_gains
from solvers.convex import BlockStats, solve
from solvers.links import LinkPlan


def scaled_gains(scenario: Scenario, uav_xy: np.ndarray, users: np.ndarray) -> np.ndarray:
    """Pmax g / N [T,U,M]: each link's SNR at full power."""
    return scenario.p_max * channel_gains(scenario, uav_xy, users) / scenario.noise_power


def link_matrix(scenario: Scenario, links: LinkPlan, users: np.ndarray):
    """(active [T*U] mask, A) with A[l,l'] = Pmax g[u_l, m_l'] / N for links of one slot."""
    g = scaled_gains(scenario, links.uav_xy, users)  # [T,U,M]
    u_len = g.shape[1]
    m_idx = np.where(links.served >= 0, links.served, 0)
    h = np.take_along_axis(g, m_idx[:, None, :].repeat(u_len, 1), axis=2)  # [T,U,V]
    active = (links.served >= 0).reshape(-1)
    full = sp.block_diag(list(h), format="csr")
    return active, full[active][:, active]


def user_sums(served: np.ndarray, active: np.ndarray, num_users: int) -> sp.csr_matrix:
    """Sparse [M, n] summing each GU's links."""
    m_of_link = served.reshape(-1)[active]
    n = len(m_of_link)
    return sp.csr_matrix((np.ones(n), (m_of_link, np.arange(n))), shape=(num_users, n))


def surrogate_objective(per_user: cp.Expression, surrogate: str) -> cp.Expression:
    """Proportional fairness sum_m log(Phi_m) (default) or max-min min_m Phi_m."""
    if surrogate == "pf":
        return cp.sum(cp.log(per_user))
    if surrogate == "maxmin":
        return cp.min(per_user)
    if surrogate == "alpha2":
        return -cp.sum(cp.inv_pos(per_user))
    raise ValueError(f"--surrogate: unknown value {surrogate!r}; allowed: pf, maxmin, alpha2")


def true_objective(per_user: np.ndarray, surrogate: str) -> float:
    """The surrogate's objective evaluated on true per-GU sums of nats (GUs with links)."""
    if len(per_user) == 0 or (per_user <= 0).any():
        return -np.inf
    if surrogate == "alpha2":
        return float(-(1.0 / per_user).sum())
    return float(np.log(per_user).sum()) if surrogate == "pf" else float(per_user.min())


@dataclasses.dataclass
class PowerBlock:
    """The convex power subproblem at the current point x0, built once per round."""

    problem: cp.Problem
    x: cp.Variable
    rates: cp.Expression  # lower bound of each link's rate, nats/Hz
    active: np.ndarray
    x0: np.ndarray

    def solve(self, stats: BlockStats, built_at: float) -> np.ndarray | None:
        """New powers for the active links, or None when Clarabel failed twice."""
        if not solve(self.problem, stats, built_at):
            return None
        x = np.clip(self.x.value, 0.0, 1.0)
        # Interior-point solutions leave "off" links at ~1e-9 rather than 0; switching them
        # off exactly keeps the next trajectory block well scaled (log a_j of tiny powers).
        return np.where(x < 1e-6, 0.0, x)


def build_power_block(
    scenario: Scenario, links: LinkPlan, users: np.ndarray, surrogate: str = "pf"
) -> PowerBlock:
    active, a_all = link_matrix(scenario, links, users)
    a_int = a_all - sp.diags(a_all.diagonal())
    x0 = links.power.reshape(-1)[active]
    n = len(x0)
    x = cp.Variable(n, name="power")
    i0 = 1.0 + a_int @ x0
    rates = cp.log(1.0 + a_all @ x) - (np.log(i0) + (a_int @ x - a_int @ x0) / i0)
    sums = user_sums(links.served, active, len(users))
    has_link = np.asarray(sums.sum(axis=1)).ravel() > 0
    per_user = (sums[has_link] @ rates) if has_link.any() else cp.Constant(np.zeros(0))
    problem = cp.Problem(cp.Maximize(surrogate_objective(per_user, surrogate)), [x >= 0, x <= 1])
    return PowerBlock(problem, x, rates, active, x0)


def power_step(
    scenario: Scenario,
    links: LinkPlan,
    users: np.ndarray,
    surrogate: str,
    stats: BlockStats,
) -> LinkPlan:
    """One SCA step on the powers; the previous iterate is kept if Clarabel fails twice."""
    start = time.perf_counter()
    if not (links.served >= 0).any():
        return links
    block = build_power_block(scenario, links, users, surrogate)
    x = block.solve(stats, start)
    if x is None:
        return links
    out = links.copy()
    flat = out.power.reshape(-1)
    flat[block.active] = x
    out.power = flat.reshape(links.power.shape)
    return out
