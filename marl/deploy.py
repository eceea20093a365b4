"""A deployed agent: one local Q-network's decision in plain numpy, without PyTorch.

On board a UAV or a GU only eq. (27) runs: FC -> GRU step -> FC -> argmax on the agent's
own observation and hidden state. PyTorch's per-call overhead dominates at batch 1, so the
latency the comparison reports is measured on both this executor and on torch; both compute
the same Q-values (tested). An agent advised by the local rule runs `policies.local_rule`
on board beside it (numpy already).
"""

from __future__ import annotations

import numpy as np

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
