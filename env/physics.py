"""The physics of docs/model.md as pure, batched functions (batch dimension first).

Every function takes torch tensors whose first dimension is the batch B and returns new
tensors; none keeps state. The batched environment, the plan evaluator and the solver's
final scoring all call these, so the model is written once. Each function also accepts
numpy arrays (through `numpy_compatible`) and then returns numpy arrays in float64.

Shapes: UAV positions q [B,U,2], GU positions w [B,M,2] (horizontal, metres),
association a [B,M] with 0 = none and 1..U a UAV, power p [B,M] in watts.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import torch

F = TypeVar("F", bound=Callable[..., Any])

_LOG2_E = 1.0 / math.log(2.0)

# UAV flight directions phi in {0, pi/2, pi, -pi/2} (docs/model.md "Mobility"), then hover (opt-in).
DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (0.0, 0.0))


def numpy_compatible(fn: F) -> F:
    """Let a torch physics function be called on numpy arrays (float64 in, numpy out)."""

    def to_torch(x: Any) -> Any:
        if isinstance(x, np.ndarray):
            if x.dtype.kind in "iub":
                return torch.from_numpy(x.astype(np.int64) if x.dtype.kind != "b" else x)
            return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float64))
        return x

    def to_numpy(x: Any) -> Any:
        if isinstance(x, torch.Tensor):
            return x.numpy()
        if isinstance(x, tuple):
            return tuple(to_numpy(v) for v in x)
        return x

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        uses_numpy = any(isinstance(a, np.ndarray) for a in (*args, *kwargs.values()))
        if not uses_numpy:
            return fn(*args, **kwargs)
        args = tuple(to_torch(a) for a in args)
        kwargs = {k: to_torch(v) for k, v in kwargs.items()}
        return to_numpy(fn(*args, **kwargs))

    return wrapper  # type: ignore[return-value]


@numpy_compatible
def squared_distance(uav_xy: torch.Tensor, user_xy: torch.Tensor) -> torch.Tensor:
    """|q_u - w_m|^2, horizontal squared distance [B,U,M] (the l_t^{u,m} of eq. (3), squared)."""
    diff = uav_xy.unsqueeze(2) - user_xy.unsqueeze(1)
    return (diff * diff).sum(-1)


@numpy_compatible
def path_gain(squared_distance: torch.Tensor, height: float, rho0: float) -> torch.Tensor:
    """Free-space gain rho0 / (H^2 + d^2) from the horizontal squared distance d^2, eq. (3)."""
    return rho0 / (height * height + squared_distance)


@numpy_compatible
def channel_gain(
    uav_xy: torch.Tensor, user_xy: torch.Tensor, height: float, rho0: float
) -> torch.Tensor:
    """g[u,m] = rho0 / (H^2 + |q_u - w_m|^2), eq. (3) (docs/model.md item 1) [B,U,M]."""
    return path_gain(squared_distance(uav_xy, user_xy), height, rho0)


@numpy_compatible
def schedule(gain: torch.Tensor, association: torch.Tensor, power: torch.Tensor) -> torch.Tensor:
    """Strongest-channel scheduling beta[u,m] (Section 3.1.3), bool [B,U,M].

    UAV u serves, among the GUs with a[m] = u and p[m] > 0, the one with the largest g[u,m],
    the lowest index on ties. A GU at power 0 requests no service.
    """
    num_uavs = gain.shape[1]
    uav_ids = torch.arange(1, num_uavs + 1, device=gain.device).view(1, -1, 1)
    requests = (association.unsqueeze(1) == uav_ids) & (power > 0).unsqueeze(1)
    masked = torch.where(requests, gain, torch.full_like(gain, -1.0))
    # argmax returns the first maximum, which is the lowest GU index on a tie.
    chosen = masked.argmax(dim=-1, keepdim=True)
    served = torch.zeros_like(requests).scatter_(-1, chosen, True)
    return served & requests


@numpy_compatible
def sinr(
    gain: torch.Tensor, served: torch.Tensor, power: torch.Tensor, noise_power: float
) -> torch.Tensor:
    """SINR at each UAV of the GU it serves, eq. (6) as corrected by docs/model.md item 4 [B,U].

    SINR_u = p[m] g[u,m] / (N + sum over GUs m' served by other UAVs of p[m'] g[u,m']):
    the interference at UAV u travels on g[u,m']. Zero for a UAV that serves nobody.
    """
    received = gain * power.unsqueeze(1)
    served_f = served.to(received.dtype)
    signal = (served_f * received).sum(-1)
    transmitting = served.any(dim=1, keepdim=True)
    # The interferers of u are exactly the transmitting GUs u does not serve; summing them
    # directly (not total minus signal) keeps small interference exact.
    interferers = (transmitting & ~served).to(received.dtype)
    interference = (interferers * received).sum(-1)
    return signal / (noise_power + interference)


@numpy_compatible
def shannon_rate(
    gain: torch.Tensor,
    served: torch.Tensor,
    power: torch.Tensor,
    noise_power: float,
    bandwidth: float,
) -> torch.Tensor:
    """gamma[m] = B log2(1 + SINR) for a served GU, 0 otherwise, eq. (7) in bit/s [B,M]."""
    link_rate = bandwidth * _LOG2_E * torch.log1p(sinr(gain, served, power, noise_power))
    return (served.to(link_rate.dtype) * link_rate.unsqueeze(-1)).sum(1)


@numpy_compatible
def fdma_rate(
    gain: torch.Tensor,
    served: torch.Tensor,
    power: torch.Tensor,
    noise_power: float,
    bandwidth: float,
) -> torch.Tensor:
    """FDMA-TAC rate (docs/model.md "Schemes"): UAV u owns band B/U alone, so no interference [B,M].

    gamma[m] = (B/U) log2(1 + p[m] g[u,m] / (N0 B/U)) for the GU u serves; N0 B = noise_power.
    """
    num_uavs = gain.shape[1]
    band = bandwidth / num_uavs
    snr = gain * power.unsqueeze(1) / (noise_power / num_uavs)
    link = band * _LOG2_E * torch.log1p(snr)
    return (served.to(link.dtype) * link).sum(1)


def slot_rates(
    gain: torch.Tensor,
    association: torch.Tensor,
    power: torch.Tensor,
    noise_power: float,
    bandwidth: float,
    spectrum: str = "shared",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Scheduling then rates of one slot: (rates [B,M] bit/s, served [B,U,M]), eqs. (6)-(7)."""
    served = schedule(gain, association, power)
    rate_fn = fdma_rate if spectrum == "fdma" else shannon_rate
    return rate_fn(gain, served, power, noise_power, bandwidth), served


@numpy_compatible
def running_average(cumulative: torch.Tensor, t: Any) -> torch.Tensor:
    """avg_t^m = Gamma_t^m / t, the average throughput per slot including slot t (Section 3.1.3);
    `t` is a number or a tensor that broadcasts (e.g. [1,T,1] for whole episodes)."""
    return cumulative / t


@numpy_compatible
def jain_index(average: torch.Tensor) -> torch.Tensor:
    """Jain's index eta_t = (sum_m avg)^2 / (M sum_m avg^2), eq. (8) as docs/model.md item 7 [B].

    Zero when every average is zero (nobody served yet).
    """
    num_users = average.shape[-1]
    # Scaling by the largest average keeps tiny (even subnormal) averages from underflowing.
    peak = average.amax(-1, keepdim=True)
    scaled = average / torch.where(peak > 0, peak, torch.ones_like(peak))
    total = scaled.sum(-1)
    squares = (scaled * scaled).sum(-1)
    safe = torch.where(squares > 0, squares, torch.ones_like(squares))
    return torch.where(squares > 0, total * total / (num_users * safe), torch.zeros_like(total))


@numpy_compatible
def fairness_weighted_slot(eta: torch.Tensor, rates: torch.Tensor, slot: float) -> torch.Tensor:
    """One slot's term of eq. (9), eta_t sum_m gamma_t^m tau, in bit: eta [...], rates [...,M]."""
    return eta * (rates * slot).sum(-1)


@numpy_compatible
def throughput_over_time(rates: torch.Tensor, slot: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Cumulative throughput Gamma_t^m [B,T,M] (bit) and Jain's index eta_t [B,T] of eq. (8)
    along whole episodes of rates [B,T,M] (bit/s)."""
    horizon = rates.shape[1]
    cumulative = torch.cumsum(rates * slot, dim=1)
    steps = torch.arange(1, horizon + 1, dtype=rates.dtype, device=rates.device).view(1, -1, 1)
    return cumulative, jain_index(running_average(cumulative, steps))


@numpy_compatible
def fairness_weighted_throughput(rates: torch.Tensor, slot: float) -> torch.Tensor:
    """Gamma_f = sum_t eta_t sum_m gamma_t^m tau, eq. (9), in bit [B]; rates are [B,T,M] bit/s."""
    _, eta = throughput_over_time(rates, slot)
    return fairness_weighted_slot(eta, rates, slot).sum(-1)


@numpy_compatible
def count_collisions(uav_xy: torch.Tensor, min_distance: float) -> torch.Tensor:
    """Number of UAV pairs closer than l_min, the violations of eq. (2) [B] (int64)."""
    diff = uav_xy.unsqueeze(2) - uav_xy.unsqueeze(1)
    close = (diff * diff).sum(-1) < min_distance * min_distance
    num_uavs = uav_xy.shape[1]
    upper = torch.ones(num_uavs, num_uavs, dtype=torch.bool, device=uav_xy.device).triu(1)
    return (close & upper).sum((-1, -2))


@numpy_compatible
def move_uavs(
    uav_xy: torch.Tensor, actions: torch.Tensor, step_length: float, area: float
) -> torch.Tensor:
    """Fly each UAV V tau in direction phi (eq. (1)); a move leaving the area stops at its edge.

    actions [B,U] index DIRECTIONS: 0 +x, 1 +y, 2 -x, 3 -y, 4 hover (opt-in).
    """
    table = torch.tensor(DIRECTIONS, dtype=uav_xy.dtype, device=uav_xy.device) * step_length
    return (uav_xy + table[actions]).clamp_(0.0, area)
