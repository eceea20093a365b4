"""A certified upper bound on Gamma_f for a scenario (shared spectrum).

Derivation. Gamma_f = sum_t eta_t sum_m gamma_t^m tau with eta_t <= 1 (Jain's index), so
Gamma_f <= sum_t tau sum_m gamma_t^m. In slot t each UAV serves at most one GU and each GU is
served by at most one UAV (docs/model.md item 3), so the served pairs form a matching. Interference
only lowers an SINR and power is at most Pmax, so a served pair (u, m) has
gamma <= B log2(1 + Pmax rho0 / (N (H^2 + d^2))), where d is the smallest horizontal distance
UAV u can be from GU m in slot t: d_min = max(0, |q_u^0 - w_m| - t V tau), since UAV u flies at
most V tau per slot from its start q_u^0. Hence

    Gamma_f <= tau sum_t max_{matchings} sum_{(u,m)} B log2(1 + Pmax rho0 / (N (H^2 + d_min^2))),

and each slot's maximum-weight matching is solved exactly (Hungarian algorithm). The bound
holds for every feasible plan of the scenario, MARL or solver, whatever its association.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from env import Scenario, physics


def upper_bound_gbit(scenario: Scenario) -> float:
    """The bound above, in Gbit, for the scenario's layout."""
    uav_start, users = scenario.layout()
    dist = np.linalg.norm(uav_start[:, None, :] - users[None, :, :], axis=-1)  # [U,M]
    total = 0.0
    for t in range(1, scenario.horizon + 1):
        d_min = np.maximum(0.0, dist - t * scenario.step_length)
        gain = physics.path_gain(d_min**2, scenario.height, scenario.rho0)
        rate = scenario.bandwidth * np.log2(1.0 + scenario.p_max * gain / scenario.noise_power)
        rows, cols = linear_sum_assignment(rate, maximize=True)
        total += rate[rows, cols].sum() * scenario.slot
    return total / 1e9
