"""A deployed agent: one local Q-network's decision in plain numpy, without PyTorch.

On board a UAV or a GU only eq. (27) runs: FC -> GRU step -> FC -> argmax on the agent's
own observation and hidden state. PyTorch's per-call overhead dominates at batch 1, so the
latency the comparison reports is measured on both this executor and on torch; both compute
the same Q-values (tested). An advised agent (`obs_advice`) also runs the local rule on
board: `NumpyRule` is that rule in numpy, for the same reason.
"""

from __future__ import annotations

import numpy as np

from env.local_rule import (
    DISTANCE_WEIGHT,
    EXPLORE_MARGIN,
    EXPLORE_SLOTS,
    LocalGreedyRule,
)
from env.physics import DIRECTIONS
from env.schemes import Scheme
from marl.networks import AgentQNetwork


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


class NumpyAgent:
    """The weights of an `AgentQNetwork`, evaluated with numpy (float32) one step at a time."""

    def __init__(self, net: AgentQNetwork) -> None:
        def arr(t):
            return t.detach().cpu().numpy().astype(np.float32)

        self.w_in, self.b_in = arr(net.fc_in.weight).T.copy(), arr(net.fc_in.bias)
        self.w_ih, self.b_ih = arr(net.gru.weight_ih_l0).T.copy(), arr(net.gru.bias_ih_l0)
        self.w_hh, self.b_hh = arr(net.gru.weight_hh_l0).T.copy(), arr(net.gru.bias_hh_l0)
        self.w_out, self.b_out = arr(net.fc_out.weight).T.copy(), arr(net.fc_out.bias)
        self.hidden = net.hidden

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.hidden, dtype=np.float32)

    def step(self, obs: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Q-values [A], new hidden [H]) for one observation [D] and hidden state [H]."""
        x = np.maximum(obs @ self.w_in + self.b_in, 0.0)
        gi = x @ self.w_ih + self.b_ih
        gh = h @ self.w_hh + self.b_hh
        size = self.hidden
        r = _sigmoid(gi[:size] + gh[:size])
        z = _sigmoid(gi[size : 2 * size] + gh[size : 2 * size])
        n = np.tanh(gi[2 * size :] + r * gh[2 * size :])
        h = (1.0 - z) * n + z * h
        return h @ self.w_out + self.b_out, h

    def act(self, obs: np.ndarray, h: np.ndarray) -> tuple[int, np.ndarray]:
        """The greedy action of eq. (27) and the new hidden state."""
        q, h = self.step(obs, h)
        return int(q.argmax()), h


def _axis_move(dx: float, dy: float) -> int:
    """`env.local_rule.greedy_axis_move` for one offset."""
    if abs(dx) >= abs(dy):
        return 0 if dx >= 0 else 2
    return 1 if dy >= 0 else 3


class NumpyRule:
    """The local greedy rule (`env.local_rule`) for one agent in plain numpy: what an advised
    agent runs on board beside its network (the same actions, tested)."""

    def __init__(self, rule: LocalGreedyRule) -> None:
        self.rule = rule
        self.u, self.m, self.levels, self.scheme = rule.u, rule.m, rule.levels, rule.scheme
        self.sense, self.too_close = rule.sense, rule.too_close
        self.steps = np.array(DIRECTIONS, np.float32) * np.float32(rule.step)
        self.cells = rule.cells.numpy().astype(np.float32)

    def initial_memory(self) -> dict[str, np.ndarray]:
        """`UavMemory` of one UAV, as arrays."""
        m, f = self.m, np.float32
        return {
            "slots": np.zeros((), f),
            "known": np.zeros(m, bool),
            "position": np.zeros((m, 2), f),
            "average": np.zeros(m, f),
            "seen_at": np.zeros(m, f),
            "claimed": np.zeros(m, bool),
            "met": np.zeros(self.u - 1, bool),
            "covered": np.zeros(len(self.cells), bool),
        }

    def uav_action(
        self, obs: np.ndarray, last_move: int, memory: dict[str, np.ndarray]
    ) -> tuple[int, dict[str, np.ndarray]]:
        """One UAV's direction and its updated memory (`LocalGreedyRule.uav_actions`)."""
        m, n = self.m, self.u - 1
        own, uav_vis, uav_rel, gu_vis, gu_rel, gu_avg = self.rule.uav_fields(obs)
        own_sq = (gu_rel**2).sum(-1)
        other_sq = ((gu_rel[None] - uav_rel[:, None]) ** 2).sum(-1)  # [U-1, M]
        claimed = (uav_vis[:, None] & (other_sq < own_sq[None])).any(0)
        cell_sq = ((self.cells - own) ** 2).sum(-1)
        slots = memory["slots"] + np.float32(1)
        mem = {
            "slots": slots,
            "known": memory["known"] | gu_vis,
            "position": np.where(gu_vis[:, None], own + gu_rel, memory["position"]),
            "average": np.where(gu_vis, gu_avg, memory["average"]),
            "seen_at": np.where(gu_vis, slots, memory["seen_at"]),
            "claimed": np.where(gu_vis, claimed, memory["claimed"]),
            "met": memory["met"] | uav_vis,
            "covered": memory["covered"] | (cell_sq <= np.float32(self.sense**2)),
        }
        remembered = mem["known"] & ~gu_vis & ~mem["claimed"]
        predicted = mem["average"] * mem["seen_at"] / slots
        offset = mem["position"] - own
        score = np.where(gu_vis, gu_avg, predicted)
        score = score + np.float32(DISTANCE_WEIGHT) * (offset**2).sum(-1) / np.float32(
            self.sense**2
        )
        candidate = (gu_vis & ~claimed) | remembered
        unsensed = ~mem["covered"]
        unseen = m - int(mem["known"].sum())
        unmet = n - int(mem["met"].sum())
        if unsensed.any():
            spot = self.cells[np.where(unsensed, cell_sq, np.inf).argmin()] - own
            explore = _axis_move(float(spot[0]), float(spot[1]))
        if unsensed.any() and unseen - unmet >= EXPLORE_MARGIN and slots <= EXPLORE_SLOTS:
            action = explore
        elif candidate.any():
            target = int(np.where(candidate, score, np.inf).argmin())
            action = _axis_move(float(offset[target, 0]), float(offset[target, 1]))
        elif unsensed.any():
            action = explore
        else:
            action = last_move
            if action < 0:
                action = _axis_move(0.5 - float(own[0]), 0.5 - float(own[1]))
            ahead = own + self.steps[action]
            if ((ahead < 0) | (ahead > 1)).any():
                action = (action + 3) % 4
        return self.avoid_collisions(own, uav_rel, uav_vis, action), mem

    def avoid_collisions(
        self, own: np.ndarray, uav_rel: np.ndarray, uav_vis: np.ndarray, action: int
    ) -> int:
        """`LocalGreedyRule.avoid_collisions` for one UAV."""
        if not uav_vis.any():
            return action
        reach = np.clip((own + uav_rel[uav_vis])[:, None] + self.steps, 0.0, 1.0).reshape(-1, 2)
        for turn in range(4):
            move = (action + turn) % 4
            mine = np.clip(own + self.steps[move], 0.0, 1.0)
            if not (((reach - mine) ** 2).sum(-1) < np.float32(self.too_close**2)).any():
                return move
        return action

    def user_action(self, obs: np.ndarray) -> int:
        """One GU's action (`LocalGreedyRule.user_actions`)."""
        b = self.levels
        last, vis, sq = self.rule.user_fields(obs)
        if vis.any():
            association = int(np.where(vis, sq, np.inf).argmin()) + 1
        else:
            association = int(last) if last > 0 else 1
        if self.scheme is Scheme.TAPC:
            return association * b + (b - 1)
        if self.scheme is Scheme.TPC:
            return b - 1
        return association
