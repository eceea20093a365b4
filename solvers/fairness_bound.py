"""Jain's index kept: a certified bound on Gamma_f, eq. (9), below the sum-rate bound.

`solvers.bound` bounds Gamma_f = tau sum_t eta_t S_t by tau sum_t b_t, b_t a bound on the slot's
sum rate S_t and eta_t <= 1. Here eta_t is bounded too, from which GUs can be served well
together. For a set G of GUs let h(G) be the slot bound of the scenario with G's GUs alone
(`subset_bounds`). In any slot of any plan the GUs of G that are served are served by a
matching of the same UAVs, and the GUs outside G only add interference (removing an
interferer raises every SINR), so the rates r of any slot satisfy

    sum_{m in G} r_m <= h(G)   for every G,   r >= 0,                       (P)

and so does every running average a_t = (1 / t) sum_{s <= t} r_s, a mean of such vectors.
Jain's index of a_t, eq. (8), is eta_t = sigma_t^2 / (M |a_t|^2) with sigma_t = 1^T a_t, so

    eta_t <= sigma_hi^2 / (M m(sigma_lo))  for sigma_t in [sigma_lo, sigma_hi],
    m(sigma) = min { |a|^2 : a in (P), 1^T a >= sigma },

m non-decreasing in sigma. A certified lower bound on m is Lagrange's: for multipliers
pi >= 0 on the rows of (P) and kappa >= 0 on 1^T a >= sigma, with mu = sum_G pi_G 1_G,

    m(sigma) >= kappa sigma - sum_G pi_G h(G) - (1/4) sum_m max(0, kappa - mu_m)^2    (*)

(the minimum over a >= 0 of |a|^2 + (mu - kappa 1)^T a is -(1/4) sum (kappa - mu_m)_+^2).
The QP (cvxpy, Clarabel) gives the multipliers; (*) is evaluated from them exactly, so the
solver's tolerance never enters the certificate (`min_square_lines`).

Sets alone leave (P) loose: time-sharing the served sets of (P)'s vertices would give every
GU its share at almost the best sum rate, which no slot's rates allow where GUs jam each other.
A weighted row is as valid: for weights lambda >= 0, every slot's rates satisfy

    lambda^T r <= h(lambda) = max over the slot's plans of sum_m lambda_m r_m,       (W)

and `solvers.bound` bounds h(lambda) from above as it bounds the sum rate, each GU's term (the
same per-GU bound) weighted by lambda_m: a non-negative combination of upper bounds bounds the
combination. Any lambda >= 0 gives a valid row; where it cuts depends on it. `weight_cuts`
takes the rows that support what hovering plans reach (`hover_rates`) at the least-square
point of each of `CUTS` sum rates: at the minimum of |a|^2 over the hull of those rates with
1^T a >= sigma, with multiplier kappa, the hull's supporting plane there has the normal
(kappa 1 - 2 a)_+, heavy on the GUs that are hard to serve, so the row cuts away the fair
averages (P) alone would allow. On paper seed 0 eight such rows take the bound on Gamma_f from
287.9 to 270.4 Gbit.

The slots are coupled through Z_t = sum_{s <= t} S_s = t sigma_t, with 0 <= S_t <= b_t.
Abel's summation gives sum_t psi_t S_t = psi_T Z_T + sum_{t < T} Z_t (psi_t - psi_{t+1}) for
any psi_t >= eta_t (S_t >= 0); `fairness_weighted_bound` maximizes the right side over the
cells of Z_t (width delta) by dynamic programming, each term at its worst point of its cell
and psi_t its cell's bound above, the cells linked where some Z_t, Z_{t+1} in them differ by
0 .. b_{t+1}. That maximum bounds Gamma_f / tau for every plan; the cells add at most delta
times (1 + the total variation of psi along the path).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import cvxpy as cp
import numpy as np

MAX_USERS = 6  # GUs at most for bounding every one of their 2^M - 1 sets
SIGMA_POINTS = 64  # sum rates at which m(sigma) is bounded (`jain_profile`)
SIGMA_FROM = 0.7  # the lowest of them, a share of the largest sum rate (below: eta <= 1)
CELLS = 6000  # cells of the cumulative sum rate Z_t (`fairness_weighted_bound`)
CUTS = 8  # weighted rows (W) added to (P) (`weight_cuts`)
CUT_FROM, CUT_TO = 0.8, 0.98  # their sum rates, shares of the best hovering sum rate
HOVER_POINTS = 20_000  # hovering rate vectors at most (`hover_rates`)
HOVER_LEVELS = (0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 1.0)  # their powers, shares of Pmax


def subset_bounds(
    num_users: int, bound_of: Callable[[tuple[int, ...]], float]
) -> tuple[np.ndarray, np.ndarray]:
    """(the indicator rows 1_G [2^M - 1, M], h(G) [2^M - 1]) for every nonempty set G of GUs,
    by size (every GU together last), `bound_of(G)` the slot bound of the scenario with G's
    GUs alone."""
    rows, values = [], []
    for size in range(1, num_users + 1):
        for group in itertools.combinations(range(num_users), size):
            row = np.zeros(num_users)
            row[list(group)] = 1.0
            rows.append(row)
            values.append(bound_of(group))
    return np.array(rows), np.array(values)


def min_square_lines(rows: np.ndarray, values: np.ndarray, sigmas) -> np.ndarray:
    """Lines [K, 2] (kappa, c), each m(s) >= kappa s - c at every s (module docstring, (*),
    affine in s): the multipliers those of the QP over (P) = {a >= 0: rows a <= values} at
    each of `sigmas` (cvxpy, Clarabel), where its line is tightest."""
    a, sigma = cp.Variable(rows.shape[1], nonneg=True), cp.Parameter()
    within, total = rows @ a <= values, cp.sum(a) >= sigma
    problem = cp.Problem(cp.Minimize(cp.sum_squares(a)), [within, total])
    lines = []
    for s in sigmas:
        sigma.value = s
        problem.solve(solver=cp.CLARABEL)
        pi, kappa = np.maximum(within.dual_value, 0.0), max(float(total.dual_value), 0.0)
        mu = rows.T @ pi
        lines.append(
            (kappa, float(pi @ values) + 0.25 * float((np.maximum(kappa - mu, 0) ** 2).sum()))
        )
    return np.array(lines)


def hover_rates(own: float, cross: np.ndarray, num_uavs: int) -> np.ndarray:
    """Rate vectors [K, M] (bit/s/Hz) of slots a plan can fly where d_min = 0: every served set
    of at most U GUs, a UAV right above each, every GU's power on the ladder `HOVER_LEVELS`
    (its top levels only, where more would exceed `HOVER_POINTS` vectors). `own` is
    Pmax g(0) / N, `cross[i, j]` Pmax g(D_ij) / N, GU j's interference at a UAV above GU i."""
    m = len(cross)
    sizes = range(1, min(num_uavs, m) + 1)
    levels = len(HOVER_LEVELS)
    while levels > 2 and sum(math.comb(m, k) * levels**k for k in sizes) > HOVER_POINTS:
        levels -= 1
    ladder = np.array(HOVER_LEVELS[-levels:])
    out = []
    for k in sizes:
        powers = ladder[np.array(list(itertools.product(range(levels), repeat=k)))]  # [L^k, k]
        for served in itertools.combinations(range(m), k):
            between = cross[np.ix_(served, served)] * (1.0 - np.eye(k))
            rates = np.zeros((len(powers), m))
            rates[:, served] = np.log2(1.0 + powers * own / (1.0 + powers @ between.T))
            out.append(rates)
    return np.concatenate(out)


def weight_cuts(points: np.ndarray, count: int = CUTS) -> list[np.ndarray]:
    """Weights lambda >= 0 (largest 1) for the rows (W) (module docstring): the normals
    (kappa 1 - 2 a)_+ of the hull of `points` [K, M] at its least-square points a with
    1^T a >= sigma, kappa that constraint's multiplier (cvxpy, Clarabel), at `count` sum
    rates sigma from `CUT_FROM` to `CUT_TO` of the largest. Only where the rows cut is
    decided here: every lambda >= 0 gives a valid row."""
    share = cp.Variable(len(points), nonneg=True)
    sigma, average = cp.Parameter(), points.T @ share
    total = cp.sum(average) >= sigma
    problem = cp.Problem(cp.Minimize(cp.sum_squares(average)), [cp.sum(share) == 1, total])
    top, out = float(points.sum(1).max()), []
    for s in np.linspace(CUT_FROM * top, CUT_TO * top, count):
        sigma.value = s
        try:
            problem.solve(solver=cp.CLARABEL)
        except cp.SolverError:  # no row here: the others, and (P), still hold
            continue
        if problem.status != cp.OPTIMAL:
            continue
        normal = np.maximum(float(total.dual_value) - 2.0 * average.value, 0.0)
        if normal.max() > 0:
            out.append(normal / normal.max())
    return out


def jain_profile(rows: np.ndarray, values: np.ndarray, top: float) -> np.ndarray:
    """`min_square_lines` at `SIGMA_POINTS` sum rates from `SIGMA_FROM` top to top, the bound
    of every GU together."""
    return min_square_lines(rows, values, np.linspace(SIGMA_FROM * top, top, SIGMA_POINTS))


def fairness_weighted_bound(per_slot: np.ndarray, lines: np.ndarray, num_users: int) -> float:
    """max over Z of sum_t psi_t S_t (module docstring), in the units of per_slot [T] (b_t)
    times slots: a bound on Gamma_f / tau. psi_t at Z_t in [j delta, (j + 1) delta) is
    min(1, sigma_hi^2 / (M m(sigma_lo))) with sigma = Z_t / t and m(sigma_lo) bounded below by
    the largest of the `lines` (`jain_profile`) and sigma_lo^2 / M (Cauchy-Schwarz)."""
    delta = float(per_slot.sum()) / CELLS
    cells = np.arange(CELLS + 1)
    z_lo = cells * delta

    def psi(t: int) -> np.ndarray:
        lo, hi = z_lo / t, (z_lo + delta) / t
        square = np.maximum((lines[:, :1] * lo - lines[:, 1:]).max(0), lo * lo / num_users)
        with np.errstate(divide="ignore"):
            return np.minimum(1.0, hi * hi / (num_users * square))

    # A cell above the sum of the slots' bounds so far holds no Z_t: never entered.
    reachable = np.cumsum(per_slot) * (1.0 + 1e-12)
    value = np.where(z_lo <= reachable[0], 0.0, -np.inf)
    now = psi(1)
    for t in range(1, len(per_slot)):
        following = psi(t + 1)
        best = np.full(CELLS + 1, -np.inf)
        for step in range(int(math.floor(per_slot[t] / delta)) + 2):
            i = cells[: CELLS + 1 - step]  # the cell at t; i + step the cell at t + 1
            diff = now[i] - following[i + step]
            z = (i + (diff > 0)) * delta  # Z_t at its cell's worst end for this term
            np.maximum(best[step:], value[i] + z * diff, out=best[step:])
        best[z_lo > reachable[t]] = -np.inf
        value, now = best, following
    return float((value + now * (z_lo + delta)).max())
