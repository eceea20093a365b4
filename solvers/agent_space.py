"""Plans in the agents' own action space (`--action-space agents`).

The relaxed plan (`solvers.bcd`) lets a UAV fly any step up to V tau and a GU transmit any
power in [0, Pmax]; the agents fly exactly V tau along one compass direction every slot (or
hover, where the scenario's `hover_action` is on) and choose one of the b power levels
(docs/model.md, "Mobility" and "Actions"). A gap to the relaxed plan therefore mixes the price
of that relaxation with the price of deciding apart; a gap to a plan of this module is the
price of deciding apart alone.

The relaxed plan is projected (per UAV the lattice path nearest its trajectory, by dynamic
programming; powers to the nearest level), then improved by three blocks, each kept only
where the evaluator's Gamma_f improves:

- **Scheduling**: `solvers.refine.schedule_block` (new links start at Pmax, the top level).
- **Levels**: per UAV, each slot's level of its link (0 drops it) chosen against the
  first-order weights w[t,m] = dGamma_f / dgamma[t,m], the slot's interference included.
- **Paths**: per UAV with the others fixed. With the matching and powers fixed, the position
  of UAV u in slot t changes only the rate of its own link (its signal and the interference it
  receives: eq. (6)); the other links' rates depend on their own UAVs. The first-order change
  of Gamma_f is then sum_t w[t, m_u(t)] gamma_u(q_u(t)), a sum over slots of a function of
  one lattice position each, which a Viterbi pass over the lattice maximizes exactly.

A UAV's lattice is its start plus whole steps of V tau in x and y, inside the area; moves that
would leave the area (the env stops them at its edge) are not used.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from env import Plan, Scenario, physics
from env.physics import DIRECTIONS
from solvers.links import LinkPlan
from solvers.refine import Objective, exact_value, schedule_block
from solvers.schemes import SchemeRules

# Weight of the squared distance (m^2) to the path a block starts from: a tie-break only,
# so that among equally scored paths the one nearest the current plan is kept.
TIE_BREAK = 1e-6
# Rounds of the three blocks at most; a round that gains under 0.01% ends them sooner.
ROUNDS = 20


class Lattice:
    """The positions a UAV can reach from `start` by compass moves of length `step`, as an
    nx x ny grid of cells (cell (i, j) at start + step (i - i0, j - j0))."""

    def __init__(self, start: np.ndarray, step: float, area: float) -> None:
        low = np.floor(start / step + 1e-9).astype(int)  # whole steps down to 0
        high = np.floor((area - start) / step + 1e-9).astype(int)  # and up to the area
        self.origin = (int(low[0]), int(low[1]))
        self.x = start[0] + step * np.arange(-low[0], high[0] + 1)
        self.y = start[1] + step * np.arange(-low[1], high[1] + 1)
        self.shape = (len(self.x), len(self.y))

    @property
    def points(self) -> np.ndarray:
        """Every cell's position [nx * ny, 2] (row-major)."""
        gx, gy = np.meshgrid(self.x, self.y, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], -1)


def moves(hover: bool) -> list[tuple[int, int]]:
    """The agents' moves in cells (env.physics.DIRECTIONS; hover only where enabled)."""
    return [(int(dx), int(dy)) for dx, dy in DIRECTIONS[: 5 if hover else 4]]


def best_path(score: np.ndarray, origin: tuple[int, int], hover: bool) -> np.ndarray:
    """The lattice path from `origin` maximizing sum_t score[t, cell_t], one move per slot
    (Viterbi): score [T, nx, ny] (-inf = forbidden) -> cells [T, 2]."""
    t_len, nx, ny = score.shape
    steps = moves(hover)
    value = np.full((nx, ny), -np.inf)
    value[origin] = 0.0
    back = np.zeros((t_len, nx, ny), dtype=np.int8)
    for t in range(t_len):
        reached = np.full((len(steps), nx, ny), -np.inf)
        for k, (dx, dy) in enumerate(steps):
            # reached[k, i, j]: the value of the cell that move k brings to (i, j)
            src = value[max(-dx, 0) : nx - max(dx, 0), max(-dy, 0) : ny - max(dy, 0)]
            reached[k, max(dx, 0) : nx + min(dx, 0), max(dy, 0) : ny + min(dy, 0)] = src
        back[t] = reached.argmax(0)
        value = reached.max(0) + score[t]
    cell = np.unravel_index(int(np.argmax(value)), (nx, ny))
    if not np.isfinite(value[cell]):
        raise ValueError("no lattice path avoids the other UAVs")
    path = np.zeros((t_len, 2), dtype=int)
    for t in range(t_len - 1, -1, -1):
        path[t] = cell
        dx, dy = steps[back[t][cell]]
        cell = (cell[0] - dx, cell[1] - dy)
    return path


def level_values(scenario: Scenario) -> np.ndarray:
    """The b power levels as shares of Pmax (env.Scenario.power_values / Pmax)."""
    return np.linspace(0.0, 1.0, scenario.power_levels)


def gamma_f_weights(objective: Objective, links: LinkPlan) -> np.ndarray:
    """w[t,m] = dGamma_f / dgamma[t,m] [T,M] at the plan: what one more bit/s for GU m in slot
    t is worth, the Jain index included (eq. (9))."""
    rates = objective.rates(
        torch.as_tensor(links.uav_xy), torch.as_tensor(links.served), torch.as_tensor(links.power)
    ).detach()
    rates.requires_grad_(True)
    (weights,) = torch.autograd.grad(objective.value(rates), rates)
    return weights.numpy()


class AgentSpaceRefiner:
    """The projection and the three blocks (module docstring) for one layout and scheme."""

    def __init__(
        self, scenario: Scenario, uav_start: np.ndarray, users: np.ndarray, rules: SchemeRules
    ) -> None:
        self.s, self.start, self.users, self.rules = scenario, uav_start, users, rules
        self.objective = Objective(scenario, users, uav_start, rules.spectrum, rules.objective)
        self.lattices = [Lattice(q, scenario.step_length, scenario.area) for q in uav_start]
        self.levels = level_values(scenario)

    def value(self, links: LinkPlan) -> float:
        """The evaluator's Gamma_f (Gbit), -inf for a plan with a violation."""
        value, feasible = exact_value(self.s, links, self.start, self.users, self.rules)
        return value if feasible else -math.inf

    # ------------------------------------------------------------------ projection
    def project(self, links: LinkPlan) -> LinkPlan:
        """The relaxed plan's nearest plan in the agents' space: each UAV's lattice path nearest
        its trajectory (squared distance summed over slots), the others' paths avoided; powers
        rounded to the nearest level."""
        xy = links.uav_xy.copy()
        for u in range(self.s.num_uavs):
            xy[:, u] = self._path(u, xy, -self._distance_sq(u, links.uav_xy[:, u]))
        b = len(self.levels)
        power = self.levels[np.rint(np.clip(links.power, 0.0, 1.0) * (b - 1)).astype(int)]
        projected = LinkPlan(xy, links.served.copy(), np.where(links.served >= 0, power, 0.0))
        return self._drop_silent(self.rules.rematch(self.s, projected, self.users))

    # ------------------------------------------------------------------ blocks
    def refine(
        self, links: LinkPlan, rounds: int = ROUNDS, progress=None, deadline: float = math.inf
    ) -> LinkPlan:
        """Up to `rounds` rounds of scheduling, levels and paths, stopping when a round gains
        less than 0.01% or at `deadline` (time.perf_counter()); `progress(round, Gamma_f in
        Gbit, seconds)` after each. Never worse than `links`."""
        value = self.value(links)
        for k in range(1, rounds + 1):
            start = time.perf_counter()
            if start >= deadline:
                break
            before = value
            if self.rules.free_association:
                candidate = self._drop_silent(
                    schedule_block(self.s, links, self.start, self.users, self.rules)
                )
                links, value = self._keep(links, value, candidate)
            if self.rules.free_power:
                for u in range(self.s.num_uavs):
                    links, value = self._keep(links, value, self.level_block(links, value, u))
            for u in range(self.s.num_uavs):
                links, value = self._keep(links, value, self.path_block(links, u))
            if progress:
                progress(k, value, time.perf_counter() - start)
            if not value > before * (1 + 1e-4):
                break
        return links

    def level_block(self, links: LinkPlan, value: float, u: int) -> LinkPlan:
        """UAV u's link level in every slot against the first-order weights (interference on
        the other links included); kept in the slots of largest linearized gain that raise
        the exact Gamma_f `value` of `links` (all of them, else half as many, ...)."""
        active = np.nonzero(links.served[:, u] >= 0)[0]
        if not len(active):
            return links
        weights = gamma_f_weights(self.objective, links)
        b = len(self.levels)
        xy = torch.as_tensor(links.uav_xy[active]).repeat_interleave(b, 0)
        served = torch.as_tensor(links.served[active]).repeat_interleave(b, 0)
        power = links.power[active].repeat(b, 0)
        power[:, u] = np.tile(self.levels, len(active))
        with torch.no_grad():
            rates = self.objective.rates(xy, served, torch.as_tensor(power)).numpy()
        score = (rates * np.repeat(weights[active], b, 0)).sum(-1).reshape(len(active), b)
        current = np.rint(links.power[active, u] * (b - 1)).astype(int)
        best = score.argmax(-1)
        gain = score[np.arange(len(active)), best] - score[np.arange(len(active)), current]
        return self._in_halves(links, value, gain, self._set_level(links, u, active, best))

    def path_block(self, links: LinkPlan, u: int) -> LinkPlan:
        """UAV u's lattice path maximizing the first-order change of Gamma_f with the others
        fixed (module docstring), the others' positions avoided by min_distance; re-matched
        where the scheme fixes the association."""
        weights = gamma_f_weights(self.objective, links)
        lattice = self.lattices[u]
        own = self._link_rates(links, u, lattice.points)  # [T, cells]
        m = links.served[:, u]
        w = np.where(m >= 0, weights[np.arange(len(m)), np.maximum(m, 0)], 0.0)
        score = w[:, None] * own - TIE_BREAK * self._distance_sq(u, links.uav_xy[:, u])
        xy = links.uav_xy.copy()
        xy[:, u] = self._path(u, links.uav_xy, score)
        moved = LinkPlan(xy, links.served.copy(), links.power.copy())
        return self._drop_silent(self.rules.rematch(self.s, moved, self.users))

    # ------------------------------------------------------------------ helpers
    def _path(self, u: int, xy: np.ndarray, score: np.ndarray) -> np.ndarray:
        """Positions [T, 2] of UAV u's best lattice path for score [T, cells], the cells within
        min_distance of another UAV forbidden."""
        lattice = self.lattices[u]
        points = lattice.points
        others = np.delete(xy, u, axis=1)  # [T, U-1, 2]
        gap = np.linalg.norm(points[None, :, None] - others[:, None], axis=-1)  # [T, cells, U-1]
        score = np.where((gap < self.s.min_distance).any(-1), -np.inf, score)
        cells = best_path(score.reshape(-1, *lattice.shape), lattice.origin, self.s.hover_action)
        return np.stack([lattice.x[cells[:, 0]], lattice.y[cells[:, 1]]], -1)

    def _distance_sq(self, u: int, target: np.ndarray) -> np.ndarray:
        """Squared distance [T, cells] from every cell of UAV u's lattice to target [T, 2]."""
        return ((self.lattices[u].points[None] - target[:, None]) ** 2).sum(-1)

    def _link_rates(self, links: LinkPlan, u: int, points: np.ndarray) -> np.ndarray:
        """The rate [T, cells] of UAV u's link with UAV u at each point, everything else as in
        the plan (0 where it serves nobody): eqs. (6)-(7) at UAV u alone, its interferers the
        GUs the other UAVs serve (none under FDMA, where UAV u owns the band B/U)."""
        s, t_len = self.s, links.served.shape[0]
        gain = physics.channel_gain(points[None], self.users[None], s.height, s.rho0)[0]
        m = links.served[:, u]
        power = links.power * s.p_max  # [T,U]: the power of each UAV's link
        own = np.where(m >= 0, power[:, u], 0.0)
        signal = own[:, None] * gain[:, np.maximum(m, 0)].T  # [T, cells]
        if self.rules.spectrum == "fdma":
            share = s.num_uavs
            return s.bandwidth / share * np.log2(1.0 + signal / (s.noise_power / share))
        others = np.zeros((t_len, len(self.users)))  # [T,M]: the power of GUs served by others
        for v in range(s.num_uavs):
            if v != u:
                t_idx = np.nonzero(links.served[:, v] >= 0)[0]
                others[t_idx, links.served[t_idx, v]] = power[t_idx, v]
        interference = others @ gain.T  # [T, cells]
        return s.bandwidth * np.log2(1.0 + signal / (s.noise_power + interference))

    def _set_level(self, links: LinkPlan, u: int, active: np.ndarray, best: np.ndarray):
        def apply(chosen: np.ndarray) -> LinkPlan:
            power = links.power.copy()
            power[active[chosen], u] = self.levels[best[chosen]]
            return self._drop_silent(LinkPlan(links.uav_xy, links.served.copy(), power))

        return apply

    def _in_halves(self, links: LinkPlan, base: float, gain: np.ndarray, apply):
        """apply(the indices of the entries of largest positive gain), all of them first, then
        half as many, until the exact Gamma_f improves on `base`, that of `links`; `links` if
        it never does."""
        order = np.argsort(-gain)
        count = int((gain > 1e-12).sum())
        while count >= 1:
            candidate = apply(order[:count])
            if self.value(candidate) > base:
                return candidate
            count //= 2
        return links

    def _keep(self, links: LinkPlan, value: float, candidate: LinkPlan) -> tuple[LinkPlan, float]:
        new = self.value(candidate)
        return (candidate, new) if new > value else (links, value)

    @staticmethod
    def _drop_silent(links: LinkPlan) -> LinkPlan:
        """A link at level 0 requests nothing: it is no link."""
        served = np.where(links.power > 0, links.served, -1)
        return LinkPlan(links.uav_xy, served, np.where(served >= 0, links.power, 0.0))


def agent_space_plan(
    scenario: Scenario,
    links: LinkPlan,
    rules: SchemeRules,
    progress=None,
    deadline: float = math.inf,
) -> LinkPlan:
    """The plan in the agents' action space made from the relaxed plan `links` of the
    scenario's layout: projected, then refined (`AgentSpaceRefiner`)."""
    uav_start, users = scenario.layout()
    refiner = AgentSpaceRefiner(scenario, uav_start, users, rules)
    return refiner.refine(refiner.project(links), progress=progress, deadline=deadline)


def action_space_violations(scenario: Scenario, plan: Plan) -> list[str]:
    """Where `plan` leaves the agents' action space: a step that is not one compass move of
    V tau (a move stopped at the area's edge allowed, no move only with `hover_action`), or a
    power that is not one of the b levels. Empty for a plan the agents could play."""
    found = []
    path = np.concatenate([plan.uav_start[None], plan.uav_xy], 0)
    v = scenario.step_length
    tol = 1e-6 * max(v, 1.0)
    options = np.array(DIRECTIONS[: 5 if scenario.hover_action else 4]) * v
    for t in range(plan.uav_xy.shape[0]):
        for u in range(plan.uav_xy.shape[1]):
            reached = np.clip(path[t, u] + options, 0.0, scenario.area)
            if np.abs(reached - path[t + 1, u]).max(-1).min() > tol:
                step = path[t + 1, u] - path[t, u]
                found.append(
                    f"slot {t + 1}: UAV {u} moves ({step[0]:.3f}, {step[1]:.3f}) m, not one of "
                    f"the agents' moves of {v:g} m"
                )
                break
        if len(found) >= 5:
            break
    levels = np.asarray(scenario.power_values)
    off = np.abs(plan.power[..., None] - levels).min(-1) > 1e-9 * scenario.p_max
    if off.any():
        t, m = np.argwhere(off)[0]
        found.append(
            f"slot {t + 1}: GU {m} transmits {plan.power[t, m]:.6g} W, not one of the "
            f"{scenario.power_levels} levels"
        )
    return found
