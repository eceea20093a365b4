"""A deployed agent: one local Q-network's decision (or a seed ensemble's) in plain numpy,
without PyTorch.

On board a UAV or a GU only eq. (27) runs: FC (or the entity encoder) -> GRU step -> FC ->
argmax on the agent's own observation and hidden state. PyTorch's per-call overhead dominates
at batch 1, so a deployed agent (`marl.onboard`, the latency every command reports) runs this
executor; it computes torch's Q-values (tested).
"""

from __future__ import annotations

import numpy as np

from marl.networks import MARGIN_CLIP, AgentQNetwork, EntityQNetwork


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _arr(t) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float32)


def _heading(offset: np.ndarray, reach: float) -> np.ndarray:
    """`marl.networks.heading` in numpy."""
    return offset / np.sqrt((offset**2).sum(-1, keepdims=True) + reach**2)


class NumpyLinear:
    def __init__(self, layer) -> None:
        self.w = _arr(layer.weight).T.copy()
        self.b = np.zeros(len(self.w.T), np.float32) if layer.bias is None else _arr(layer.bias)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return x @ self.w + self.b


class NumpyEntityEncoder:
    """`marl.networks.EntityEncoder` for one input vector [D] -> [hidden], in numpy."""

    def __init__(self, encoder) -> None:
        self.names, self.pooling = encoder.names, encoder.pooling
        self.heads, self.embed, self.related = encoder.heads, encoder.embed, encoder.related
        self.index = {n: getattr(encoder, f"index_{n}").numpy() for n in self.names}
        self.own_index = encoder.own_index.numpy()
        self.own = NumpyLinear(encoder.own[0])
        self.tokens = {n: (NumpyLinear(m[0]), NumpyLinear(m[2])) for n, m in encoder.tokens.items()}
        self.query = {n: NumpyLinear(m) for n, m in encoder.query.items()}
        self.out = NumpyLinear(encoder.out)

    def embed_tokens(self, x: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
        raw = x[self.index[name]]  # [n, f]
        features = [raw, np.sqrt((raw[:, 1:3] ** 2).sum(-1, keepdims=True))]
        if name in self.related:
            others = x[self.index["uavs"]]
            gap = np.sqrt(((raw[:, None, 1:3] - others[None, :, 1:3]) ** 2).sum(-1))
            gap = np.where(others[None, :, 0] > 0, gap, np.inf).min(-1)
            margin = np.clip(gap - features[1][:, 0], -MARGIN_CLIP, MARGIN_CLIP)
            features.append(margin[:, None].astype(np.float32))
        first, second = self.tokens[name]
        token = second(np.maximum(first(np.concatenate(features, -1)), 0.0))
        present = raw[:, 0] > 0
        return token * present[:, None], present

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(embedding [hidden], each group's tokens [n, embed]), as `EntityEncoder.encode`."""
        own = np.maximum(self.own(x[self.own_index]), 0.0)
        parts, tokens = [own], {}
        for name in self.names:
            token, present = self.embed_tokens(x, name)
            tokens[name] = token
            if self.pooling[name] == "ordered":
                parts.append(token.reshape(-1))
                continue
            if not present.any():
                parts.append(np.zeros(2 * self.embed, np.float32))
                continue
            h, d = self.heads, self.embed // self.heads
            q = self.query[name](own).reshape(h, d)
            k = token[present].reshape(-1, h, d)
            logits = (k * q).sum(-1) / np.float32(d**0.5)  # [n, h]
            weights = np.exp(logits - logits.max(0))
            weights /= weights.sum(0)
            parts.append((weights[..., None] * k).sum(0).reshape(-1))
            parts.append(token[present].max(0))
        return np.maximum(self.out(np.concatenate(parts)), 0.0), tokens


class NumpyAgent:
    """The weights of an `AgentQNetwork` (or `EntityQNetwork`), evaluated with numpy (float32)
    one step at a time."""

    def __init__(self, net: AgentQNetwork) -> None:
        self.per_uav, self.toward, self.toward_spot = None, None, None
        if isinstance(net, EntityQNetwork):
            self.encode = NumpyEntityEncoder(net.encoder)
            if net.per_uav is not None:
                self.per_uav = (NumpyLinear(net.per_uav[0]), NumpyLinear(net.per_uav[2]))
            if net.toward is not None:
                self.toward = {n: [NumpyLinear(m) for m in ms] for n, ms in net.toward.items()}
                self.reach, self.moves = net.reach, net.moves.numpy()
                if net.toward_spot is not None:
                    self.toward_spot = NumpyLinear(net.toward_spot)
                    self.spot_index = net.spot_index.numpy()
        else:
            fc_in = NumpyLinear(net.fc_in)
            self.encode = lambda x: (np.maximum(fc_in(x), 0.0), {})
        self.w_ih, self.b_ih = _arr(net.gru.weight_ih_l0).T.copy(), _arr(net.gru.bias_ih_l0)
        self.w_hh, self.b_hh = _arr(net.gru.weight_hh_l0).T.copy(), _arr(net.gru.bias_hh_l0)
        self.fc_out = NumpyLinear(net.fc_out)
        self.hidden = net.hidden

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.hidden, dtype=np.float32)

    def step(self, obs: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Q-values [A], new hidden [H]) for one observation [D] and hidden state [H]."""
        x, tokens = self.encode(obs)
        gi = x @ self.w_ih + self.b_ih
        gh = h @ self.w_hh + self.b_hh
        size = self.hidden
        r = _sigmoid(gi[:size] + gh[:size])
        z = _sigmoid(gi[size : 2 * size] + gh[size : 2 * size])
        n = np.tanh(gi[2 * size :] + r * gh[2 * size :])
        h = (1.0 - z) * n + z * h
        q = self.head(h, tokens)
        if self.toward is not None:
            q = q + self.toward_q(obs, h, tokens)
        return q, h

    def toward_q(self, obs: np.ndarray, h: np.ndarray, tokens: dict[str, np.ndarray]):
        """`EntityQNetwork.toward_q`: each target's weight x how far each move heads there."""
        weighted = np.zeros(2, np.float32)
        for name, (from_x, from_token, out) in self.toward.items():
            raw = obs[self.encode.index[name]]
            hidden = np.maximum(from_x(h) + from_token(tokens[name]), 0.0)
            weight = out(hidden) * (raw[:, :1] > 0)
            weighted += (weight * _heading(raw[:, 1:3], self.reach)).sum(0)
        if self.toward_spot is not None:
            weighted += self.toward_spot(h) * _heading(obs[self.spot_index], self.reach)
        return (weighted @ self.moves.T).astype(np.float32)

    def head(self, h: np.ndarray, tokens: dict[str, np.ndarray]) -> np.ndarray:
        """`EntityQNetwork.head`: the FC head, or per UAV from its token (and no association
        from the FC head)."""
        if self.per_uav is None:
            return self.fc_out(h)
        token = tokens["uavs"]  # [U, e]
        first, second = self.per_uav
        paired = np.concatenate([np.broadcast_to(h, (len(token), len(h))), token], -1)
        per_uav = second(np.maximum(first(paired), 0.0))
        return np.concatenate([self.fc_out(h)[None], per_uav]).reshape(-1)

    def act(self, obs: np.ndarray, h: np.ndarray) -> tuple[int, np.ndarray]:
        """The greedy action of eq. (27) and the new hidden state."""
        q, h = self.step(obs, h)
        return int(q.argmax()), h


class NumpyEnsemble:
    """A seed ensemble's agent (`marl.ensemble`) in numpy: every member's network on its own
    columns of the input (`reads`, as `marl.policy.EnsembleTeam`'s; None: all of them), each
    with its own hidden state, and the greedy action on their mean Q-values."""

    def __init__(self, nets, reads=None) -> None:
        self.members = [NumpyAgent(net) for net in nets]
        self.reads = [None if r is None else r.numpy() for r in reads or [None] * len(nets)]

    def initial_state(self) -> list[np.ndarray]:
        return [m.initial_state() for m in self.members]

    def step(self, obs: np.ndarray, h: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
        """(mean Q-values [A], each member's new hidden [H])."""
        steps = [
            m.step(obs if r is None else obs[r], hi)
            for m, r, hi in zip(self.members, self.reads, h, strict=True)
        ]
        return np.mean([q for q, _ in steps], 0), [hi for _, hi in steps]

    def act(self, obs: np.ndarray, h: list[np.ndarray]) -> tuple[int, list[np.ndarray]]:
        q, h = self.step(obs, h)
        return int(q.argmax()), h
