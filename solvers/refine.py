"""Refinement on Gamma_f itself: exact scheduling and a projected gradient on trajectories
and powers, both judged by the true objective (eq. (9), Jain weights included).

Two blocks alternate on a link plan (trajectory, per-slot matching, powers):

- **Scheduling** (`schedule_block`). The first-order weights w[t,m] = dGamma_f / dgamma[t,m]
  at the current plan say what one more bit/s for GU m in slot t is worth, the Jain index
  included: a starved GU weighs most. Each slot's matching is then chosen as the one that
  maximizes sum_m w[t,m] gamma[t,m] with the rates of that matching, interference included,
  by exact enumeration of every partial UAV -> GU matching (silent UAVs and GUs included)
  where there are at most `MAX_ENUMERATED` of them, otherwise by a maximum-weight assignment
  on the interference-free rates (Hungarian). The new matching is kept only where the
  exact Gamma_f improves (all slots, else the slots whose linearized gain was largest).
- **Gradient** (`gradient_block`). With the matching fixed, Gamma_f is a smooth function of
  the UAV steps and the link powers (env.physics in torch); Adam ascends it. Steps are
  projected onto |step| <= V tau and positions clamped to the area (a 1-Lipschitz map, so the
  speed limit holds after clamping), powers onto [0, Pmax], and a penalty keeps UAV pairs
  l_min apart with a margin. The iterate with the best exact Gamma_f and no violation is kept.

Both follow the scheme's rules (`solvers.schemes`): no scheduling where the association is
fixed (the matching is re-derived after each trajectory change instead), no power gradient
where the power is fixed, and FDMA-TAC's band per UAV in the rates.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import torch

from env import Scenario, evaluate_plan, physics
from solvers.links import LinkPlan
from solvers.schemes import SchemeRules

# Partial matchings of U UAVs to M GUs: sum_k C(U,k) P(M,k); 501 at U=4, M=5.
MAX_ENUMERATED = 5000
# Collision penalty: squared shortfall below (1 + margin) l_min, in (m / l_min)^2, weighted.
COLLISION_MARGIN = 0.5
COLLISION_WEIGHT = 1e3


def partial_matchings(num_uavs: int, num_users: int) -> np.ndarray | None:
    """Every partial matching as rows [K, U] of GU indices (-1 = the UAV serves nobody), or
    None when there are more than `MAX_ENUMERATED`."""
    count = sum(
        math.comb(num_uavs, k) * math.perm(num_users, k)
        for k in range(min(num_uavs, num_users) + 1)
    )
    if count > MAX_ENUMERATED:
        return None
    rows = []
    choices = [-1, *range(num_users)]
    for row in itertools.product(choices, repeat=num_uavs):
        served = [m for m in row if m >= 0]
        if len(served) == len(set(served)):
            rows.append(row)
    return np.array(rows, dtype=np.int64)


class Objective:
    """Gamma_f (bit) of a link plan as a differentiable torch function (float64)."""

    def __init__(
        self,
        scenario: Scenario,
        users: np.ndarray,
        uav_start: np.ndarray,
        spectrum: str,
        objective: str = "gamma_f",
    ) -> None:
        self.s = scenario
        self.fairness = objective == "gamma_f"  # else the sum rate (`SchemeRules.objective`)
        self.rate = physics.fdma_rate if spectrum == "fdma" else physics.shannon_rate
        self.users = torch.as_tensor(users, dtype=torch.float64)
        self.start = torch.as_tensor(uav_start, dtype=torch.float64)
        self.pairs = torch.triu_indices(len(uav_start), len(uav_start), 1)  # UAV pairs u < u'

    def positions(self, steps: torch.Tensor) -> torch.Tensor:
        """Positions [T,U,2] from steps [T,U,2] (|step| <= V tau): clamped cumulative sums."""
        return (self.start + torch.cumsum(steps, 0)).clamp(0.0, self.s.area)

    def link_mask(self, served: torch.Tensor) -> torch.Tensor:
        """The links of matching served [T,U] as a mask [T,U,M]."""
        t_len, u_len = served.shape
        active = served >= 0
        mask = torch.zeros(t_len, u_len, self.users.shape[0], dtype=torch.bool)
        mask[active.nonzero(as_tuple=True) + (served[active],)] = True
        return mask

    def rates(
        self,
        xy: torch.Tensor,
        served: torch.Tensor,
        power: torch.Tensor,
        mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Rates [T,M] (bit/s) of matching served [T,U] (its `link_mask`, if already made) at
        powers power [T,U] (share of Pmax)."""
        s = self.s
        mask = self.link_mask(served) if mask is None else mask
        users = self.users.expand(mask.shape[0], *self.users.shape)
        gain = physics.channel_gain(xy, users, s.height, s.rho0)  # [T,U,M]
        # The power of GU m is its link's (a GU has at most one link in a matching).
        user_power = (mask.to(power.dtype) * (power * s.p_max).unsqueeze(-1)).sum(1)  # [T,M]
        return self.rate(gain, mask, user_power, s.noise_power, s.bandwidth)

    def value(self, rates: torch.Tensor) -> torch.Tensor:
        """Gamma_f (eq. (9)) of rates [T,M] in bit, or the total throughput under sum_rate."""
        if not self.fairness:
            return rates.sum() * self.s.slot
        return physics.fairness_weighted_throughput(rates.unsqueeze(0), self.s.slot)[0]

    def collision_penalty(self, xy: torch.Tensor) -> torch.Tensor:
        u = xy.shape[1]
        if u < 2:
            return xy.new_zeros(())
        diff = xy.unsqueeze(2) - xy.unsqueeze(1)
        dist = torch.sqrt((diff * diff).sum(-1) + 1e-9)
        limit = (1 + COLLISION_MARGIN) * self.s.min_distance
        short = torch.relu(limit - dist[:, self.pairs[0], self.pairs[1]]) / max(
            self.s.min_distance, 1e-9
        )
        return (short * short).sum()


class Adam:
    """torch.optim.Adam's update (default betas and eps, no weight decay) in the same
    arithmetic, op for op as its foreach path on CPU, so that the iterates are bit for bit
    torch's: without the optimizer's per-step bookkeeping, which on these small tensors costs
    about as much as the update itself. `step(grads)` takes the gradients of `params`."""

    BETA1, BETA2, EPS = 0.9, 0.999, 1e-8

    def __init__(self, params: list[torch.Tensor], lrs: list[float]) -> None:
        self.params, self.lrs, self.t = params, lrs, 0
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]

    @torch.no_grad()
    def step(self, grads: tuple[torch.Tensor, ...]) -> None:
        self.t += 1
        # torch counts steps in a float tensor and raises the betas to its value.
        bc1, bc2 = 1 - self.BETA1 ** float(self.t), 1 - self.BETA2 ** float(self.t)
        for p, g, m, v, lr in zip(self.params, grads, self.m, self.v, self.lrs, strict=True):
            m.lerp_(g, 1 - self.BETA1)
            v.mul_(self.BETA2).addcmul_(g, g, value=1 - self.BETA2)
            denom = v.sqrt().div_(bc2**0.5).add_(self.EPS)
            p.addcdiv_(m, denom, value=(lr / bc1) * -1)


def _steps_of(xy: np.ndarray, uav_start: np.ndarray) -> np.ndarray:
    path = np.concatenate([uav_start[None], xy], 0)
    return np.diff(path, axis=0)


def _project_steps(steps: torch.Tensor, limit: float) -> None:
    with torch.no_grad():
        norm = steps.norm(dim=-1, keepdim=True)
        steps.mul_(torch.clamp(limit / norm.clamp_min(1e-12), max=1.0))


def exact_value(
    scenario: Scenario, links: LinkPlan, uav_start, users, rules: SchemeRules
) -> tuple[float, bool]:
    """(the evaluator's Gamma_f in Gbit, or its total throughput under the sum_rate objective;
    feasible) of the scheme's plan of `links`."""
    metrics = evaluate_plan(scenario, rules.plan(scenario, links, uav_start, users))
    return rules.score(metrics), not metrics.violations


def gradient_block(
    scenario: Scenario,
    links: LinkPlan,
    uav_start: np.ndarray,
    users: np.ndarray,
    rules: SchemeRules,
    iterations: int = 300,
    lr_m: float = 0.5,
    lr_power: float = 0.02,
) -> LinkPlan:
    """Adam on the steps (and the powers where the scheme frees them) for Gamma_f with the
    matching fixed; the best feasible iterate (re-matched where the association is fixed)."""
    links = rules.normalize(links)
    objective = Objective(scenario, users, uav_start, rules.spectrum, rules.objective)
    limit = scenario.step_length * (1 - 1e-9)
    steps = torch.tensor(_steps_of(links.uav_xy, uav_start), requires_grad=True)
    _project_steps(steps, limit)
    power = torch.tensor(np.clip(links.power, 0.0, 1.0), requires_grad=True)
    served = torch.as_tensor(links.served)
    mask = objective.link_mask(served)  # the matching stays: its mask is made once
    params, lrs = ([steps, power], [lr_m, lr_power]) if rules.free_power else ([steps], [lr_m])
    optimizer = Adam(params, lrs)
    best, best_value = links, exact_value(scenario, links, uav_start, users, rules)
    best_value = best_value[0] if best_value[1] else -math.inf
    for i in range(iterations):
        xy = objective.positions(steps)
        gamma_f = objective.value(objective.rates(xy, served, power, mask)) / 1e9
        loss = -gamma_f + COLLISION_WEIGHT * objective.collision_penalty(xy)
        optimizer.step(torch.autograd.grad(loss, params))
        _project_steps(steps, limit)
        with torch.no_grad():
            power.clamp_(0.0, 1.0)
        if (i + 1) % 25 == 0 or i + 1 == iterations:
            candidate = LinkPlan(
                objective.positions(steps).detach().numpy(),
                links.served.copy(),
                power.detach().numpy().copy(),
            )
            candidate = rules.rematch(scenario, candidate, users)
            value, feasible = exact_value(scenario, candidate, uav_start, users, rules)
            if feasible and value > best_value:
                best, best_value = candidate, value
    return best


def assignment_candidates(
    scenario: Scenario, links: LinkPlan, users: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """Where enumeration is too costly: per slot, the maximum-weight assignment of UAVs to GUs
    with weights w[t,m] x the interference-free rate (Hungarian), as candidates [T, U] beside
    the current matching (the scoring below then compares them with interference)."""
    from scipy.optimize import linear_sum_assignment

    from policies.reference import channel_gains

    snr = scenario.p_max * channel_gains(scenario, links.uav_xy, users) / scenario.noise_power
    value = weights[:, None, :] * np.log2(1.0 + snr)  # [T,U,M]
    rows = []
    for t in range(value.shape[0]):
        served = np.full(value.shape[1], -1)
        u_idx, m_idx = linear_sum_assignment(value[t], maximize=True)
        served[u_idx] = m_idx
        rows.append(served)
    return np.unique(np.concatenate([np.array(rows), links.served]), axis=0)


def schedule_block(
    scenario: Scenario,
    links: LinkPlan,
    uav_start: np.ndarray,
    users: np.ndarray,
    rules: SchemeRules,
) -> LinkPlan:
    """Re-choose each slot's matching against the first-order weights of Gamma_f; keep it
    where the exact Gamma_f improves. Under a fixed association there is nothing to choose."""
    if not rules.free_association:
        return links
    objective = Objective(scenario, users, uav_start, rules.spectrum, rules.objective)
    xy = torch.as_tensor(links.uav_xy)
    served = torch.as_tensor(links.served)
    power = torch.as_tensor(links.power)
    rates = objective.rates(xy, served, power).detach().requires_grad_(True)
    (weights,) = torch.autograd.grad(objective.value(rates), rates)  # [T,M]
    t_len, u_len = links.served.shape
    candidates = partial_matchings(u_len, len(users))
    if candidates is None:
        candidates = assignment_candidates(scenario, links, users, weights.numpy())
    k = len(candidates)
    # Rates of every candidate in every slot at full power on new links, the current power on
    # links that stay.
    cand = torch.as_tensor(candidates).unsqueeze(0).expand(t_len, k, u_len)  # [T,K,U]
    keep = cand == served.unsqueeze(1)
    kept_power = power.unsqueeze(1) if rules.free_power else torch.ones(()).double()
    cand_power = torch.where(keep, kept_power, torch.ones(()).double())
    cand_power = torch.where(cand >= 0, cand_power, torch.zeros(()).double())
    xy_rep = xy.unsqueeze(1).expand(t_len, k, u_len, 2).reshape(t_len * k, u_len, 2)
    with torch.no_grad():
        cand_rates = objective.rates(
            xy_rep, cand.reshape(t_len * k, u_len), cand_power.reshape(t_len * k, u_len)
        ).view(t_len, k, -1)
        score = (cand_rates * weights.unsqueeze(1)).sum(-1)  # [T,K]
        current = (rates.detach() * weights).sum(-1)  # [T]
        best = score.argmax(-1)
        gain = score.gather(1, best.unsqueeze(1)).squeeze(1) - current
    new_served = candidates[best.numpy()]
    new_power = cand_power[torch.arange(t_len), best].numpy()
    base_value, _ = exact_value(scenario, links, uav_start, users, rules)
    order = np.argsort(-gain.numpy())
    count = int((gain.numpy() > 1e-12).sum())  # the slots whose linearized gain is positive
    while count >= 1:
        chosen = order[:count]
        served_np = links.served.copy()
        power_np = links.power.copy()
        served_np[chosen] = new_served[chosen]
        power_np[chosen] = new_power[chosen]
        candidate = LinkPlan(links.uav_xy.copy(), served_np, power_np)
        value, feasible = exact_value(scenario, candidate, uav_start, users, rules)
        if feasible and value > base_value:
            return candidate
        count //= 2
    return links


def refine(
    scenario: Scenario,
    links: LinkPlan,
    uav_start: np.ndarray,
    users: np.ndarray,
    rounds: int,
    rules: SchemeRules,
    progress=None,
    deadline: float = math.inf,
) -> tuple[LinkPlan, bool]:
    """Alternate the scheduling and gradient blocks for up to `rounds` rounds, stopping when a
    round gains less than 0.01% (converged) or at `deadline` (time.perf_counter());
    `progress(round, Gamma_f in Gbit, seconds)` after each. Returns (the best feasible plan,
    never worse, converged): a plan that has not converged goes on the same way when refined
    again."""
    value, _ = exact_value(scenario, links, uav_start, users, rules)
    for k in range(1, rounds + 1):
        start = time.perf_counter()
        if start >= deadline:
            break
        links = schedule_block(scenario, links, uav_start, users, rules)
        links = gradient_block(scenario, links, uav_start, users, rules)
        new_value, _ = exact_value(scenario, links, uav_start, users, rules)
        if progress:
            progress(k, new_value, time.perf_counter() - start)
        if new_value < value * (1 + 1e-4):
            return links, True
        value = new_value
    return links, False
