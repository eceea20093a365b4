"""The local greedy rule: each agent's action from its own observation vector alone.

It reads nothing but one agent's observation (SPEC.md "Observations and state", the leading
features, so opt-in extras appended behind do not disturb it) and, for a UAV, its last move.
- UAV: among the visible GUs that no visible other UAV is closer to, head for the one with
  the lowest average throughput plus a distance term (the Jain index of eq. (8) rewards
  lifting the worst GU; the distance term keeps it from crossing the map for a small gain).
  Moves go along the axis of the larger offset. With no such GU, search: repeat the last move
  (the first towards the area's centre), turning clockwise at the area's edge.
- GU: request the nearest visible UAV at full power; with no UAV in sight, keep the last
  association (UAV 1 at the start).
`marl.teacher` plays it as a policy and a demonstrator; `UplinkEnv(obs_advice=True)` appends
its suggestion to each agent's observation.
"""

from __future__ import annotations

import torch

from env.scenario import Scenario
from env.schemes import Scheme

# Weight of (distance / sense range)^2 against the normalized average throughput. On the paper
# scenario (`python -m marl.evaluate --local-rule --episodes 100 --seed 1000`) 0.2 gave
# 172.5 Gbit, 0 gave 167.1 and 0.6 gave 166.8.
DISTANCE_WEIGHT = 0.2


def greedy_axis_move(dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
    """The direction index (0 +x, 1 +y, 2 -x, 3 -y) along the larger of |dx|, |dy|."""
    along_x = torch.where(dx >= 0, 0, 2)
    along_y = torch.where(dy >= 0, 1, 3)
    return torch.where(dx.abs() >= dy.abs(), along_x, along_y)


class LocalGreedyRule:
    """The rule for one scenario and scheme, on observation tensors of any batch shape."""

    def __init__(self, scenario: Scenario, scheme: Scheme, relative_scale: float) -> None:
        """relative_scale: metres per unit of the relative-position features."""
        s = scenario
        self.scheme = scheme
        self.u, self.m, self.levels = s.num_uavs, s.num_users, s.power_levels
        self.step = s.step_length / s.area  # one move in the units of the own-xy feature
        self.to_sense = relative_scale / s.sense_range

    def uav_actions(self, obs: torch.Tensor, last_move: torch.Tensor) -> torch.Tensor:
        """obs [B, U, D] and last moves [B, U] (-1 = none) -> directions [B, U]."""
        u, m = self.u, self.m
        own = obs[..., 0:2]
        o = 2
        uav_vis = obs[..., o : o + u - 1] > 0
        n = u - 1
        uav_rel = torch.stack([obs[..., o + n : o + 2 * n], obs[..., o + 2 * n : o + 3 * n]], -1)
        o += 3 * (u - 1)
        gu_vis = obs[..., o : o + m] > 0
        gu_rel = torch.stack([obs[..., o + m : o + 2 * m], obs[..., o + 2 * m : o + 3 * m]], -1)
        gu_avg = obs[..., o + 3 * m : o + 4 * m]
        # A GU is left to another UAV when a UAV in sight is strictly closer to it.
        own_sq = (gu_rel**2).sum(-1)  # [B, U, M]
        other_sq = ((gu_rel.unsqueeze(-3) - uav_rel.unsqueeze(-2)) ** 2).sum(-1)  # [B,U,U-1,M]
        claimed = (uav_vis.unsqueeze(-1) & (other_sq < own_sq.unsqueeze(-2))).any(-2)
        candidate = gu_vis & ~claimed
        # Lowest average first, nearer GUs preferred among similar averages.
        score = (gu_avg + DISTANCE_WEIGHT * self.to_sense**2 * own_sq).masked_fill(
            ~candidate, torch.inf
        )
        target = score.argmin(-1, keepdim=True)
        offset = torch.gather(gu_rel, -2, target.unsqueeze(-1).expand(*target.shape, 2))
        chase = greedy_axis_move(offset[..., 0, 0], offset[..., 0, 1])
        towards_centre = greedy_axis_move(0.5 - own[..., 0], 0.5 - own[..., 1])
        last_move = last_move.to(obs.device)
        heading = torch.where(last_move < 0, towards_centre, last_move)
        unit = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]
        steps = torch.tensor(unit, dtype=obs.dtype, device=obs.device) * self.step
        ahead = own + steps[heading]
        leaving = ((ahead < 0) | (ahead > 1)).any(-1)
        heading = torch.where(leaving, (heading + 3) % 4, heading)
        return torch.where(candidate.any(-1), chase, heading)

    def user_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """obs [B, M, D] -> GU actions [B, M] in the scheme's action layout."""
        u, b = self.u, self.levels
        last = obs[..., 2 : 3 + u].argmax(-1)  # 0 = none, else UAV index + 1
        o = 2 + (u + 1) + 1
        vis = obs[..., o : o + u] > 0
        sq = obs[..., o + u : o + 2 * u] ** 2 + obs[..., o + 2 * u : o + 3 * u] ** 2
        nearest = sq.masked_fill(~vis, torch.inf).argmin(-1) + 1
        kept = torch.where(last > 0, last, torch.ones_like(last))
        association = torch.where(vis.any(-1), nearest, kept)
        if self.scheme is Scheme.TAPC:
            return association * b + (b - 1)
        if self.scheme is Scheme.TPC:
            return torch.full_like(association, b - 1)
        return association  # FDMA-TAC
