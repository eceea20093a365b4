"""A deployed agent: one local Q-network's decision (or a seed ensemble's) in plain numpy,
without PyTorch.

On board a UAV or a GU only eq. (27) runs: FC (or the entity encoder) -> GRU step -> FC ->
argmax on the agent's own observation and hidden state. At batch 1 the time of such a tiny
network is the calls around its arithmetic, so the executor is laid out for few numpy calls:
every group of entity tokens sits in one padded grid [groups, tokens, features] that is filled
by one indexed write and passed through each layer by one matmul against weights stacked per
group; the members of a seed ensemble that share an architecture are stacked on a leading
axis and run as one network. It computes torch's Q-values (tests/test_networks.py,
tests/test_ensemble.py); `marl.onboard` serves it through the distributed-policy interface.
An executor keeps scratch buffers, so one instance serves one agent at a time. `executor=
"numba"` runs the same arrays through the compiled kernel of `marl.compiled`.
"""

from __future__ import annotations

import numpy as np

from marl.compiled import CompiledNetworks, check_executor
from marl.networks import MARGIN_CLIP, AgentQNetwork, EntityQNetwork

F32 = np.float32


def _arr(t) -> np.ndarray:
    return t.detach().cpu().numpy().astype(F32)


def _weight(layer) -> tuple[np.ndarray, np.ndarray]:
    """(W [in, out], b [out]) of a torch Linear (zero bias where it has none)."""
    w = _arr(layer.weight).T
    b = np.zeros(w.shape[1], F32) if layer.bias is None else _arr(layer.bias)
    return w, b


def _stack(weights) -> np.ndarray:
    """[M, in, out] from each member's W [in, out]."""
    return np.ascontiguousarray(np.stack(weights))


def _stack_bias(biases) -> np.ndarray:
    """[M, 1, out] from each member's b [out], broadcast over the rows of a matmul."""
    return np.stack(biases)[:, None]


def _linears(layers) -> tuple[np.ndarray, np.ndarray]:
    """(W [M, in, out], b [M, 1, out]) of one torch Linear per member."""
    w, b = zip(*map(_weight, layers), strict=True)
    return _stack(w), _stack_bias(b)


class _Tokens:
    """Where an entity encoder's token groups live in the grid [G, n, W] of the executor:
    which input column fills which cell, and the columns of distance and margin."""

    def __init__(self, encoder) -> None:
        self.names, related_names = list(encoder.names), list(encoder.related)
        index = [getattr(encoder, f"index_{n}").numpy() for n in self.names]
        self.counts = [len(i) for i in index]
        self.features = [i.shape[1] for i in index]  # raw features of each group
        self.widths = [
            f + 1 + (n in related_names) for f, n in zip(self.features, self.names, strict=True)
        ]
        self.n, self.w = max(self.counts), max(self.widths)
        g_, n_, w_ = len(self.names), self.n, self.w

        def cell(g, i, j):
            return (g * n_ + i) * w_ + j

        self.raw_dst = np.array(
            [
                cell(g, i, j)
                for g, ix in enumerate(index)
                for i in range(len(ix))
                for j in range(ix.shape[1])
            ]
        )
        self.raw_src = np.concatenate([ix.reshape(-1) for ix in index])
        real = [(g, i) for g, c in enumerate(self.counts) for i in range(c)]
        self.dist_dst = np.array([cell(g, i, self.features[g]) for g, i in real])
        self.dist_src = np.array([g * n_ + i for g, i in real])
        related = [self.names.index(n) for n in related_names]
        rel = [(k, g, i) for k, g in enumerate(related) for i in range(self.counts[g])]
        self.margin_dst = np.array([cell(g, i, self.features[g] + 1) for _, g, i in rel], int)
        self.margin_src = np.array([k * n_ + i for k, _, i in rel], int)
        self.related = related  # the related groups' indices
        self.uav_g = self.names.index("uavs") if related else None
        # The related groups' rows of the grid: a slice where they are consecutive (a view).
        self.related_rows = np.array(related) if related else None
        if related and related == list(range(related[0], related[-1] + 1)):
            self.related_rows = slice(related[0], related[-1] + 1)
        self.grid = np.zeros((g_, n_, w_), F32)  # cells no group uses stay zero

    def fill(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(the grid [G, n, W] of token features for input x, present [G, n], squared
        distance [G, n]): raw features, |(dx, dy)| and, for the related groups, `gu_margin`."""
        grid, flat = self.grid, self.grid.reshape(-1)
        flat[self.raw_dst] = x[self.raw_src]
        xy = grid[:, :, 1:3]
        square = (xy * xy).sum(-1)
        dist = np.sqrt(square)
        flat[self.dist_dst] = dist.reshape(-1)[self.dist_src]
        if self.related_rows is not None:
            uav = grid[self.uav_g]  # [n, W]: the other UAVs' visible, dx, dy
            diff = xy[self.related_rows][:, :, None, :] - uav[:, 1:3]  # [R, n, n, 2]
            # sqrt is monotone: the nearest visible UAV's distance from the squares' minimum.
            unseen = np.where(uav[:, 0] > 0, F32(0.0), F32(np.inf))
            gap = np.sqrt(((diff * diff).sum(-1) + unseen).min(-1))
            margin = np.minimum(
                np.maximum(gap - dist[self.related_rows], -MARGIN_CLIP), MARGIN_CLIP
            )
            flat[self.margin_dst] = margin.reshape(-1)[self.margin_src]
        return grid, grid[:, :, 0] > 0, square


class StackedNetworks:
    """M local Q-networks of one architecture (`AgentQNetwork` or `EntityQNetwork`), their
    weights stacked on a leading axis, one step at a time on one input: (summed Q-values [A],
    hidden [M, 1, H]). One network is M = 1."""

    def __init__(self, nets) -> None:
        first = nets[0]
        self.size, self.hidden = len(nets), first.hidden
        self.entity = isinstance(first, EntityQNetwork)
        if not self.entity:
            self.w_in, self.b_in = _linears([n.fc_in for n in nets])
        else:
            self._encoder([n.encoder for n in nets])
        gru = [n.gru for n in nets]
        self.w_ih = _stack([_arr(g.weight_ih_l0).T for g in gru])
        self.b_ih = _stack_bias([_arr(g.bias_ih_l0) for g in gru])
        self.w_hh = _stack([_arr(g.weight_hh_l0).T for g in gru])
        self.b_hh = _stack_bias([_arr(g.bias_hh_l0) for g in gru])
        self.w_out, self.b_out = _linears([n.fc_out for n in nets])
        self.per_uav = getattr(first, "per_uav", None) is not None
        if self.per_uav:
            w1, self.pu_b1 = _linears([n.per_uav[0] for n in nets])
            # Its first layer on [h, token] split in two, so that h's part is computed once.
            self.pu_wh, self.pu_wt = w1[:, : self.hidden], w1[:, self.hidden :]
            self.pu_w2, self.pu_b2 = _linears([n.per_uav[2] for n in nets])
            self.uav_group = self.tokens.names.index("uavs")
        self.toward = getattr(first, "toward", None) is not None
        if self.toward:
            self._toward(nets)

    def _encoder(self, encoders) -> None:
        enc = encoders[0]
        self.tokens = t = _Tokens(enc)
        self.own_index = enc.own_index.numpy()
        self.w_own, self.b_own = _linears([x.own[0] for x in encoders])
        m, g, e = len(encoders), len(t.names), enc.embed
        # Each group's token MLP, padded to the grid's width and stacked: [M, G, W, e].
        w1, w2 = np.zeros((m, g, t.w, e), F32), np.zeros((m, g, e, e), F32)
        b1, b2 = np.zeros((m, g, 1, e), F32), np.zeros((m, g, 1, e), F32)
        for i, encoder in enumerate(encoders):
            for k, name in enumerate(t.names):
                first, second = encoder.tokens[name][0], encoder.tokens[name][2]
                w, b = _weight(first)
                w1[i, k, : len(w)], b1[i, k, 0] = w, b
                w2[i, k], b2[i, k, 0] = _weight(second)
        self.t_w1, self.t_b1, self.t_w2, self.t_b2 = w1, b1, w2, b2
        self.attend = np.array([k for k, n in enumerate(t.names) if enc.pooling[n] == "attend"])
        self.ordered = [k for k, n in enumerate(t.names) if enc.pooling[n] == "ordered"]
        self.heads, self.head_dim = enc.heads, e // enc.heads
        self.all_attend = len(self.attend) == g
        # The queries of the attended groups side by side, with attention's 1/sqrt(d) in them.
        scale = F32(1.0 / self.head_dim**0.5)
        if len(self.attend):
            q = [[_weight(x.query[t.names[k]]) for k in self.attend] for x in encoders]
            self.w_q = _stack([np.concatenate([w for w, _ in x], 1) * scale for x in q])
            self.b_q = _stack_bias([np.concatenate([b for _, b in x]) * scale for x in q])
        # The embedding's layer reads [own, pooled of each attended, max of each, ordered
        # tokens]: its rows are permuted from the torch order to that one.
        rows, at = {}, e
        rows["own"] = list(range(e))
        for k, name in enumerate(t.names):
            if enc.pooling[name] == "attend":
                rows[("pool", k)], rows[("max", k)] = range(at, at + e), range(at + e, at + 2 * e)
                at += 2 * e
            else:
                rows[("ordered", k)] = range(at, at + e * t.counts[k])
                at += e * t.counts[k]
        order = [*rows["own"]]
        order += [r for k in self.attend for r in rows[("pool", k)]]
        order += [r for k in self.attend for r in rows[("max", k)]]
        order += [r for k in self.ordered for r in rows[("ordered", k)]]
        w, b = zip(*(_weight(x.out) for x in encoders), strict=True)
        self.w_emb, self.b_emb = _stack([x[order] for x in w]), _stack_bias(b)

    def _toward(self, nets) -> None:
        attended = [self.tokens.names[k] for k in self.attend]
        fx, bx, ft, wo, bo = [], [], [], [], []
        for net in nets:
            layers = [net.toward[n] for n in attended]
            w, b = zip(*(_weight(ms[0]) for ms in layers), strict=True)
            fx.append(np.concatenate(w, 1))
            bx.append(np.concatenate(b))
            ft.append(np.stack([_weight(ms[1])[0] for ms in layers]))
            o = [_weight(ms[2]) for ms in layers]
            wo.append(np.stack([w for w, _ in o]))
            bo.append(np.stack([b for _, b in o])[:, None])
        self.tw_x, self.tb_x = _stack(fx), _stack_bias(bx)  # [M, H, A*e], [M, 1, A*e]
        self.tw_token, self.tw_out = np.stack(ft), np.stack(wo)  # [M, A, e, e], [M, A, e, 1]
        self.tb_out = np.stack(bo)  # [M, A, 1, 1]
        self.reach2 = F32(nets[0].reach ** 2)
        self.moves_t = nets[0].moves.numpy().T.copy()
        self.spot = nets[0].toward_spot is not None
        if self.spot:
            self.ts_w, self.ts_b = _linears([n.toward_spot for n in nets])
            self.spot_index = nets[0].spot_index.numpy()

    def initial_state(self) -> np.ndarray:
        return np.zeros((self.size, 1, self.hidden), F32)

    def step(self, x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the members' summed Q-values [A], new hidden [M, 1, H]) for input x [D]."""
        if self.entity:
            emb, tokens, attended, square = self._encode(x)
        else:
            emb = np.maximum(x[None] @ self.w_in + self.b_in, 0.0)  # [M, 1, H]
        h = gru_cell(emb @ self.w_ih + self.b_ih, h @ self.w_hh + self.b_hh, h)  # [M, 1, H]
        q = h @ self.w_out + self.b_out  # [M, 1, A]
        if self.per_uav:
            token = tokens[:, self.uav_group]  # [M, U, e], in UAV order
            hidden = np.maximum(h @ self.pu_wh + token @ self.pu_wt + self.pu_b1, 0.0)
            q = np.concatenate([q, hidden @ self.pu_w2 + self.pu_b2], 1).reshape(self.size, -1)
        else:
            q = q[:, 0]
        if self.toward:
            q = q + self._toward_q(x, h, attended, square)
        return (q[0] if self.size == 1 else q.sum(0)), h

    def _encode(self, x: np.ndarray):
        """`EntityEncoder.encode` for every member: (embedding [M, 1, H], tokens [M, G, n, e]
        zero where absent, the attended groups' (tokens [M, A, n, e], present [A, n]) or None,
        squared distance [G, n])."""
        grid, present, square = self.tokens.fill(x)
        own = np.maximum(x[None, self.own_index] @ self.w_own + self.b_own, 0.0)  # [M, 1, e]
        hidden = np.maximum(grid @ self.t_w1 + self.t_b1, 0.0)  # [M, G, n, e]
        tokens = (hidden @ self.t_w2 + self.t_b2) * present[..., None]
        parts, attended = [own], None
        if len(self.attend):
            m, a, n = self.size, len(self.attend), self.tokens.n
            seen = present if self.all_attend else present[self.attend]  # [A, n]
            keys = tokens if self.all_attend else tokens[:, self.attend]  # [M, A, n, e]
            attended = (keys, seen)
            k = keys.reshape(m, a, n, self.heads, self.head_dim)
            q = (own @ self.w_q + self.b_q).reshape(m, a, 1, self.heads, self.head_dim)
            logits = np.where(seen[..., None], (k * q).sum(-1), -np.inf)  # [M, A, n, heads]
            # Softmax over the present tokens; a group with none gets weights 0.
            weights = np.exp(logits - np.maximum(logits.max(2, keepdims=True), -1e30))
            weights /= np.maximum(weights.sum(2, keepdims=True), 1.0)
            pooled = (weights[..., None] * k).sum(2)  # [M, A, heads, d]
            peak = np.where(seen[..., None], keys, -np.inf).max(2)  # [M, A, e]
            peak = np.where(seen.any(1)[:, None], peak, 0.0)
            parts += [pooled.reshape(m, 1, -1), peak.reshape(m, 1, -1)]
        for k in self.ordered:
            parts.append(tokens[:, k, : self.tokens.counts[k]].reshape(self.size, 1, -1))
        emb = np.maximum(np.concatenate(parts, -1) @ self.w_emb + self.b_emb, 0.0)
        return emb, tokens, attended, square

    def _toward_q(self, x, h, attended, square) -> np.ndarray:
        """`EntityQNetwork.toward_q` for every member: [M, A]."""
        (keys, seen), m, a = attended, self.size, len(self.attend)
        xy = self.tokens.grid[:, :, 1:3]  # this step's token offsets
        heading = xy / np.sqrt(square + self.reach2)[..., None]  # [G, n, 2], `heading`
        heading = heading if self.all_attend else heading[self.attend]
        from_x = (h @ self.tw_x + self.tb_x).reshape(m, a, 1, -1)
        weight = np.maximum(from_x + keys @ self.tw_token, 0.0) @ self.tw_out + self.tb_out
        weighted = ((weight * seen[..., None]) * heading).sum((1, 2))  # [M, 2]
        if self.spot:
            to = x[self.spot_index]
            to = to / np.sqrt(to @ to + self.reach2)
            weighted = weighted + (h @ self.ts_w + self.ts_b)[:, 0] * to
        return weighted @ self.moves_t


def gru_cell(gi: np.ndarray, gh: np.ndarray, h: np.ndarray) -> np.ndarray:
    """torch's GRU cell (gates r, z, n in that order): the new hidden state [..., H] from the
    input's and the hidden state's affine maps gi, gh [..., 3H] and the hidden state h."""
    size = h.shape[-1]
    rz = 1.0 / (1.0 + np.exp(-(gi[..., : 2 * size] + gh[..., : 2 * size])))
    r, z = rz[..., :size], rz[..., size:]
    n = np.tanh(gi[..., 2 * size :] + r * gh[..., 2 * size :])
    return n + z * (h - n)


def _executor(stack: StackedNetworks, executor: str):
    """The stack itself ("numpy") or the compiled kernel over its arrays ("numba"; "auto":
    numba where installed)."""
    return stack if check_executor(executor) == "numpy" else CompiledNetworks(stack)


def _signature(net, reads) -> tuple:
    """What members must share to be stacked: every weight's shape, the encoder's layout
    and the input columns they read."""
    shapes = tuple((k, tuple(v.shape)) for k, v in net.state_dict().items())
    layout = ()
    if isinstance(net, EntityQNetwork):
        enc = net.encoder
        layout = (
            tuple(enc.names),
            tuple(enc.related),
            tuple(getattr(enc, f"index_{n}").numpy().tobytes() for n in enc.names),
            enc.own_index.numpy().tobytes(),
            getattr(net, "reach", 0.0),
        )
    return (type(net).__name__, shapes, layout, None if reads is None else reads.tobytes())


class NumpyAgent:
    """The weights of an `AgentQNetwork` (or `EntityQNetwork`), evaluated with numpy (float32)
    one step at a time."""

    def __init__(self, net: AgentQNetwork, executor: str = "numpy") -> None:
        self.net = _executor(StackedNetworks([net]), executor)

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.net.hidden, dtype=F32)

    def step(self, obs: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Q-values [A], new hidden [H]) for one observation [D] and hidden state [H]."""
        q, h = self.net.step(obs, h.reshape(1, 1, -1))
        return q, h.reshape(-1)

    def act(self, obs: np.ndarray, h: np.ndarray) -> tuple[int, np.ndarray]:
        """The greedy action of eq. (27) and the new hidden state."""
        q, h = self.step(obs, h)
        return int(q.argmax()), h


class NumpyEnsemble:
    """A seed ensemble's agent (`marl.ensemble`) in numpy: every member's network on its own
    columns of the input (`reads`, as `marl.policy.EnsembleTeam`'s; None: all of them), each
    with its own hidden state, and the greedy action on their mean Q-values. Members of one
    architecture reading the same columns run as one stacked network."""

    def __init__(self, nets, reads=None, executor: str = "numpy") -> None:
        reads = [None if r is None else r.numpy() for r in reads or [None] * len(nets)]
        groups: dict[tuple, list[int]] = {}
        for i, (net, r) in enumerate(zip(nets, reads, strict=True)):
            groups.setdefault(_signature(net, r), []).append(i)
        self.members = len(nets)
        self.stacks = [
            (_executor(StackedNetworks([nets[i] for i in ix]), executor), reads[ix[0]])
            for ix in groups.values()
        ]

    def initial_state(self) -> list[np.ndarray]:
        return [s.initial_state() for s, _ in self.stacks]

    def step(self, obs: np.ndarray, h: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
        """(mean Q-values [A], each stack's new hidden [M, 1, H])."""
        total, states = 0.0, []
        for (stack, r), hi in zip(self.stacks, h, strict=True):
            q, hi = stack.step(obs if r is None else obs[r], hi)
            total, states = total + q, [*states, hi]
        return total / F32(self.members), states

    def act(self, obs: np.ndarray, h: list[np.ndarray]) -> tuple[int, list[np.ndarray]]:
        q, h = self.step(obs, h)
        return int(q.argmax()), h
