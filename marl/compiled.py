"""The on-board executor compiled by numba (the `onboard` extra): an agent's input, built
from its own observation, and its network's step, each one compiled call.

At batch 1 the numpy executor's time is its calls (`marl.deploy`): dozens of numpy calls for an
entity agent's step and its input, each a microsecond or more, around a few tens of thousands
of multiply-adds. Compiled, the arithmetic is what is left, and absent tokens cost nothing. The
kernels read the numpy executor's own arrays (`StackedNetworks`, `OnboardInputs`; dense layers'
weights transposed for `_dot`), so the two compute the same function: the Q-values agree with
torch's to float32 rounding and the inputs with the batched ones bit for bit, each float32
operation done in numpy's order (the executor tests of tests/test_networks.py and
tests/test_interface.py run on both).
"""

from __future__ import annotations

import numpy as np

from marl.networks import MARGIN_CLIP

try:
    import numba
except ImportError:  # the numpy executor serves where numba is not installed
    numba = None

F32 = np.float32
EXECUTORS = ("numpy", "numba")


def available() -> bool:
    return numba is not None


def check_executor(executor: str) -> str:
    """`executor` if it can run here ("auto": numba where installed, else numpy)."""
    if executor == "auto":
        return "numba" if available() else "numpy"
    if executor not in EXECUTORS:
        raise ValueError(f"executor {executor!r}: unknown; allowed auto, numpy, numba")
    if executor == "numba" and not available():
        raise ValueError("executor numba: numba is not installed (pip install '.[onboard]')")
    return executor


# The network may sum in any order (reassociation lets LLVM vectorize the dot products; the
# Q-values stay within float32 rounding of torch's); the inputs are kept to numpy's order.
NETWORK_MATH = {"reassoc", "contract"}


def _jit(fn=None, *, fastmath=NETWORK_MATH, inline="never"):
    if numba is None:
        return fn if fn is not None else (lambda f: f)
    jit = numba.njit(cache=True, fastmath=fastmath, nogil=True, inline=inline)
    return jit(fn) if fn is not None else jit


@_jit
def _affine(x, w, b, out):
    """out = x @ w + b for x [I], w [I, J], b [J] (rows of zero input skipped)."""
    out[:] = b
    for i in range(x.shape[0]):
        xi = x[i]
        if xi != 0.0:
            for j in range(out.shape[0]):
                out[j] += xi * w[i, j]


@_jit
def _dot(x, wt, b, out):
    """out = x @ wt.T + b for x [I], wt [J, I] (the weights transposed), b [J]: each output
    one dot product over contiguous memory, which LLVM vectorizes, four outputs at a time so
    that each load of x serves four rows; for dense inputs, where `_affine`'s updates of
    every output for each input are bound by its stores (1.5-2x slower at the sizes of these
    networks)."""
    n, rest = x.shape[0], out.shape[0] - out.shape[0] % 4
    for j in range(0, rest, 4):
        s0, s1, s2, s3 = b[j], b[j + 1], b[j + 2], b[j + 3]
        for i in range(n):
            xi = x[i]
            s0 += xi * wt[j, i]
            s1 += xi * wt[j + 1, i]
            s2 += xi * wt[j + 2, i]
            s3 += xi * wt[j + 3, i]
        out[j], out[j + 1], out[j + 2], out[j + 3] = s0, s1, s2, s3
    for j in range(rest, out.shape[0]):
        s = b[j]
        for i in range(n):
            s += x[i] * wt[j, i]
        out[j] = s


@_jit
def _relu(v):
    for j in range(v.shape[0]):
        if v[j] < 0.0:
            v[j] = 0.0


@_jit
def _exp(v, bits):
    """v <- exp(v) in place, for v [N] and int32 scratch bits [N]: Cephes' expf (range
    reduction by ln 2 in two parts, a polynomial, 2^k from its exponent bits), within two
    float32 epsilons of the exact value on [-87, 88] and clamped there. libm's scalar call
    does not vectorize; this does, which makes the GRU's gates 4-5x faster."""
    for j in range(v.shape[0]):
        x = min(max(v[j], F32(-87.0)), F32(88.0))
        k = np.floor(x * F32(1.44269504088896341) + F32(0.5))
        r = x - k * F32(0.693359375) - k * F32(-2.12194440e-4)
        p = F32(1.9875691500e-4)
        p = p * r + F32(1.3981999507e-3)
        p = p * r + F32(8.3334519073e-3)
        p = p * r + F32(4.1665795894e-2)
        p = p * r + F32(1.6666665459e-1)
        p = p * r + F32(5.0000001201e-1)
        v[j] = p * r * r + r + F32(1.0)
        bits[j] = (np.int32(k) + np.int32(127)) << np.int32(23)
    scale = bits.view(F32)
    for j in range(v.shape[0]):
        v[j] *= scale[j]


@_jit
def _gru_gates(gi, gh, h, new, scratch, bits):
    """new = GRU(h) from the input's and the hidden state's gate pre-activations gi, gh [3H]
    (torch's gate order r, z, n), the sigmoids and the tanh (1 - 2 / (e^2x + 1)) through
    `_exp`; scratch [3H] and bits [2H] are its work space."""
    hid = h.shape[0]
    e = scratch[: 2 * hid]
    for j in range(2 * hid):
        e[j] = -(gi[j] + gh[j])
    _exp(e, bits[: 2 * hid])
    t = scratch[2 * hid :]
    for j in range(hid):
        r = F32(1.0) / (F32(1.0) + e[j])
        t[j] = F32(2.0) * (gi[2 * hid + j] + r * gh[2 * hid + j])
    _exp(t, bits[:hid])
    for j in range(hid):
        z = F32(1.0) / (F32(1.0) + e[hid + j])
        n = F32(1.0) - F32(2.0) / (t[j] + F32(1.0))
        new[j] = n + z * (h[j] - n)


@_jit(inline="always")
def _f1(flat, table, k):
    o = table[k, 0]
    return flat[o : o + table[k, 1]]


@_jit(inline="always")
def _f2(flat, table, k):
    o, d0, d1 = table[k, 0], table[k, 1], table[k, 2]
    return flat[o : o + d0 * d1].reshape((d0, d1))


@_jit(inline="always")
def _f3(flat, table, k):
    o, d0, d1, d2 = table[k, 0], table[k, 1], table[k, 2], table[k, 3]
    return flat[o : o + d0 * d1 * d2].reshape((d0, d1, d2))


@_jit(inline="always")
def _f4(flat, table, k):
    o, d0, d1, d2, d3 = table[k, 0], table[k, 1], table[k, 2], table[k, 3], table[k, 4]
    return flat[o : o + d0 * d1 * d2 * d3].reshape((d0, d1, d2, d3))


_i1, _i2 = _f1, _f2


def _pack(arrays, dtype) -> tuple[np.ndarray, np.ndarray]:
    """(one buffer of `arrays` laid end to end, the table [K, 5] of each one's offset and
    shape): a compiled call takes two arguments instead of one per array, since the call's
    cost grows with its arguments (about 0.15 us each) and the network has fifty."""
    arrays = [np.asarray(a, dtype) for a in arrays]
    offsets = np.cumsum([0] + [a.size for a in arrays])
    table = [(o, *a.shape, *(1,) * (4 - a.ndim)) for o, a in zip(offsets, arrays, strict=False)]
    flat = np.concatenate([a.reshape(-1) for a in arrays]) if arrays else np.zeros(0, dtype)
    return flat, np.array(table, np.int64).reshape(-1, 5)


@_jit
def _fill(x, grid, raw_dst, raw_src, counts, features, related, uav_g, clip, square):
    """`_Tokens.fill`: the grid [G, n, W] from input x, and the squared distances [G, n]."""
    flat = grid.reshape(-1)
    for k in range(raw_dst.shape[0]):
        flat[raw_dst[k]] = x[raw_src[k]]
    g_, n_ = grid.shape[0], grid.shape[1]
    for g in range(g_):
        for i in range(n_):
            dx, dy = grid[g, i, 1], grid[g, i, 2]
            square[g, i] = dx * dx + dy * dy
        for i in range(counts[g]):
            grid[g, i, features[g]] = np.sqrt(square[g, i])
    inf = F32(np.inf)
    for g in related:
        for i in range(counts[g]):
            best = inf
            for j in range(n_):
                if grid[uav_g, j, 0] > 0:
                    ex = grid[g, i, 1] - grid[uav_g, j, 1]
                    ey = grid[g, i, 2] - grid[uav_g, j, 2]
                    best = min(best, ex * ex + ey * ey)
            margin = np.sqrt(best) - grid[g, i, features[g]]
            grid[g, i, features[g] + 1] = min(max(margin, -clip), clip)


# The network's arrays, in the order of `CompiledNetworks`' float and int packs.
(W_IN, B_IN, GRID, SQUARE, W_OWN, B_OWN, T_W1, T_B1, T_W2, T_B2, W_Q, B_Q, W_EMB, B_EMB,
 W_IH, B_IH, W_HH, B_HH, W_OUT, B_OUT, PU_WH, PU_WT, PU_B1, PU_W2, PU_B2,
 TW_X, TB_X, TW_TOKEN, TW_OUT, TB_OUT, MOVES_T, TS_W, TS_B, REALS) = range(34)  # fmt: skip
RAW_DST, RAW_SRC, COUNTS, FEATURES, RELATED, OWN_INDEX, ATTEND, ORDERED, SPOT, FLAGS = range(10)
# FLAGS: entity, uav_g, heads, per_uav, pu_group, toward, spot; REALS: clip, reach2.


@_jit
def _network(x, h, out_h, wf, wt, wi, it):
    """`StackedNetworks.step` for every member m, on the arrays packed in (wf, wt) and
    (wi, it): the members' summed Q-values; out_h [M, 1, H] the new hidden states."""
    flags, reals = _i1(wi, it, FLAGS), _f1(wf, wt, REALS)
    entity, uav_g, heads, per_uav = flags[0], flags[1], flags[2], flags[3]
    pu_group, toward, spot = flags[4], flags[5], flags[6]
    clip, reach2 = reals[0], reals[1]
    w_in, b_in = _f3(wf, wt, W_IN), _f3(wf, wt, B_IN)
    grid, square = _f3(wf, wt, GRID), _f2(wf, wt, SQUARE)
    raw_dst, raw_src = _i1(wi, it, RAW_DST), _i1(wi, it, RAW_SRC)
    counts, features, related = _i1(wi, it, COUNTS), _i1(wi, it, FEATURES), _i1(wi, it, RELATED)
    own_index, w_own, b_own = _i1(wi, it, OWN_INDEX), _f3(wf, wt, W_OWN), _f3(wf, wt, B_OWN)
    t_w1, t_b1 = _f4(wf, wt, T_W1), _f4(wf, wt, T_B1)
    t_w2, t_b2 = _f4(wf, wt, T_W2), _f4(wf, wt, T_B2)
    attend, ordered = _i1(wi, it, ATTEND), _i1(wi, it, ORDERED)
    w_q, b_q, w_emb, b_emb = (
        _f3(wf, wt, W_Q),
        _f3(wf, wt, B_Q),
        _f3(wf, wt, W_EMB),
        _f3(wf, wt, B_EMB),
    )
    w_ih, b_ih, w_hh, b_hh = (
        _f3(wf, wt, W_IH),
        _f3(wf, wt, B_IH),
        _f3(wf, wt, W_HH),
        _f3(wf, wt, B_HH),
    )
    w_out, b_out = _f3(wf, wt, W_OUT), _f3(wf, wt, B_OUT)
    pu_wh, pu_wt, pu_b1 = _f3(wf, wt, PU_WH), _f3(wf, wt, PU_WT), _f3(wf, wt, PU_B1)
    pu_w2, pu_b2 = _f3(wf, wt, PU_W2), _f3(wf, wt, PU_B2)
    tw_x, tb_x, tw_token = _f3(wf, wt, TW_X), _f3(wf, wt, TB_X), _f4(wf, wt, TW_TOKEN)
    tw_out, tb_out, moves_t = _f4(wf, wt, TW_OUT), _f4(wf, wt, TB_OUT), _f2(wf, wt, MOVES_T)
    ts_w, ts_b, spot_index = _f3(wf, wt, TS_W), _f3(wf, wt, TS_B), _i1(wi, it, SPOT)
    m_, hid = h.shape[0], h.shape[2]
    a0 = w_out.shape[1]
    levels = pu_w2.shape[1] if per_uav else 0
    n_pu = grid.shape[1] if per_uav else 0
    q_sum = np.zeros(a0 + n_pu * levels, F32)
    emb = np.empty(hid, F32)
    # The entity encoder's scratch (of size one for the FC agent, which uses none of it).
    g_, n_, e = grid.shape[0], grid.shape[1], t_w2.shape[2]
    own_x = np.empty(own_index.shape[0], F32)
    tokens = np.zeros((g_, n_, e), F32)
    hidden_t = np.empty(e, F32)
    own = np.empty(e, F32)
    a_ = attend.shape[0]
    d = e // heads if heads else 0
    query = np.empty(w_q.shape[1], F32)
    # [own, pooled and max of each attended group, each ordered token]: the embedding's input
    ordered_tokens = 0
    for g in ordered:
        ordered_tokens += counts[g]
    concat = np.empty(e * (1 + 2 * a_ + ordered_tokens), F32)
    logits = np.empty(n_, F32)
    # Each group's present tokens, listed once for every member: the loops below run over
    # them alone, without a branch per token.
    seen = np.zeros((g_, n_), np.int64)
    n_seen = np.zeros(g_, np.int64)
    if entity:
        _fill(x, grid, raw_dst, raw_src, counts, features, related, uav_g, clip, square)
        for k in range(own_index.shape[0]):
            own_x[k] = x[own_index[k]]
        for g in range(g_):
            for i in range(n_):
                if grid[g, i, 0] > 0:
                    seen[g, n_seen[g]] = i
                    n_seen[g] += 1
    gi = np.empty(3 * hid, F32)
    gh = np.empty(3 * hid, F32)
    gates = np.empty(3 * hid, F32)
    bits = np.empty(2 * hid, np.int32)
    q = np.empty(a0, F32)
    # The heads' scratch, made once for every member.
    weighted = np.zeros(2, F32)
    e_t = tw_token.shape[2]
    from_x = np.empty(tw_x.shape[1], F32)
    hid_t = np.empty(e_t, F32)
    e2 = pu_wh.shape[1]
    base_u = np.empty(e2, F32)
    hidden_u = np.empty(e2, F32)
    out_u = np.empty(levels, F32)
    # Toward a token: its offset over its softened distance, the same for every member.
    heading = np.zeros((g_, n_, 2), F32)
    if toward:
        for g in range(g_):
            for k in range(n_seen[g]):
                i = seen[g, k]
                inv = F32(1.0) / np.sqrt(square[g, i] + reach2)
                heading[g, i, 0], heading[g, i, 1] = grid[g, i, 1] * inv, grid[g, i, 2] * inv
    for m in range(m_):
        if not entity:
            _affine(x, w_in[m], b_in[m, 0], emb)
            _relu(emb)
        else:
            _dot(own_x, w_own[m], b_own[m, 0], own)
            _relu(own)
            for g in range(g_):
                w1, b1, w2, b2 = t_w1[m, g], t_b1[m, g, 0], t_w2[m, g], t_b2[m, g, 0]
                rows, out = grid[g], tokens[g]
                for k in range(n_seen[g]):  # an absent token's row stays zeros
                    i = seen[g, k]
                    _dot(rows[i], w1, b1, hidden_t)
                    _relu(hidden_t)
                    _dot(hidden_t, w2, b2, out[i])
            concat[:e] = own
            at = e
            if a_:
                _dot(own, w_q[m], b_q[m, 0], query)
            for a in range(a_):
                g = attend[a]
                k_, rows_g, tok = n_seen[g], seen[g], tokens[g]
                for head in range(heads):
                    lo = head * d
                    top = F32(-1e30)
                    for k in range(k_):
                        s = F32(0.0)
                        for c in range(lo, lo + d):
                            s += tok[rows_g[k], c] * query[a * e + c]
                        logits[k] = s
                        top = max(top, s)
                    total = F32(0.0)
                    for k in range(k_):
                        logits[k] = np.exp(logits[k] - top)
                        total += logits[k]
                    total = max(total, F32(1.0))
                    pooled = concat[at + a * e + lo : at + a * e + lo + d]
                    pooled[:] = 0.0
                    for k in range(k_):  # each c summed over the tokens in their order
                        wk, row = logits[k] / total, tok[rows_g[k]]
                        for c in range(d):
                            pooled[c] += wk * row[lo + c]
                peak = concat[at + (a_ + a) * e : at + (a_ + a + 1) * e]
                if k_ == 0:
                    peak[:] = 0.0
                else:
                    peak[:] = tok[rows_g[0]]
                    for k in range(1, k_):
                        row = tok[rows_g[k]]
                        for c in range(e):
                            peak[c] = max(peak[c], row[c])
            at += 2 * a_ * e
            for g in ordered:
                for i in range(counts[g]):
                    concat[at : at + e] = tokens[g, i]
                    at += e
            if ordered.shape[0]:  # absent tokens leave zeros in concat: skipped
                _affine(concat, w_emb[m], b_emb[m, 0], emb)
            else:
                _dot(concat, w_emb[m], b_emb[m, 0], emb)
            _relu(emb)
        hm = h[m, 0]
        _dot(emb, w_ih[m], b_ih[m, 0], gi)
        _dot(hm, w_hh[m], b_hh[m, 0], gh)
        new = out_h[m, 0]
        _gru_gates(gi, gh, hm, new, gates, bits)
        _dot(new, w_out[m], b_out[m, 0], q)
        if toward:
            weighted[:] = 0.0
            _dot(new, tw_x[m], tb_x[m, 0], from_x)
            for a in range(attend.shape[0]):
                g = attend[a]
                keys, w, wo = tokens[g], tw_token[m, a], tw_out[m, a]
                base = from_x[a * e_t : (a + 1) * e_t]
                for k in range(n_seen[g]):
                    i = seen[g, k]
                    _dot(keys[i], w, base, hid_t)
                    _relu(hid_t)
                    wgt = tb_out[m, a, 0, 0]
                    for c in range(e_t):
                        wgt += hid_t[c] * wo[c, 0]
                    weighted[0] += wgt * heading[g, i, 0]
                    weighted[1] += wgt * heading[g, i, 1]
            if spot:
                tx, ty = x[spot_index[0]], x[spot_index[1]]
                norm = np.sqrt(tx * tx + ty * ty + reach2)
                s = ts_b[m, 0, 0]
                for c in range(hid):
                    s += new[c] * ts_w[m, c, 0]
                weighted[0] += s * (tx / norm)
                weighted[1] += s * (ty / norm)
            for j in range(a0):
                q[j] += weighted[0] * moves_t[0, j] + weighted[1] * moves_t[1, j]
        for j in range(a0):
            q_sum[j] += q[j]
        if per_uav:
            _dot(new, pu_wh[m], pu_b1[m, 0], base_u)
            keys, w1, w2, b2 = tokens[pu_group], pu_wt[m], pu_w2[m], pu_b2[m, 0]
            for u in range(n_pu):
                _dot(keys[u], w1, base_u, hidden_u)
                _relu(hidden_u)
                _dot(hidden_u, w2, b2, out_u)
                for j in range(levels):
                    q_sum[a0 + u * levels + j] += out_u[j]
    return q_sum


def _wt(w: np.ndarray) -> np.ndarray:
    """A dense layer's weights [.., in, out] as `_dot` reads them, [.., out, in]."""
    return np.swapaxes(w, -1, -2)


class CompiledNetworks:
    """A `StackedNetworks` run by one compiled call a step: same arrays, same interface."""

    def __init__(self, stack) -> None:
        check_executor("numba")
        s, none3, none4, no = stack, np.zeros((1, 1, 1)), np.zeros((1, 1, 1, 1)), []
        self.size, self.hidden = s.size, s.hidden
        t = s.tokens if s.entity else None
        attended = s.entity and len(s.attend) > 0
        floats = [
            none3 if s.entity else s.w_in,
            none3 if s.entity else s.b_in,
            t.grid if t else none3,
            np.zeros(t.grid.shape[:2]) if t else np.zeros((1, 1)),
            *((_wt(s.w_own), s.b_own) if t else (none3, none3)),
            *((_wt(s.t_w1), s.t_b1, _wt(s.t_w2), s.t_b2) if t else (none4,) * 4),
            _wt(s.w_q) if attended else none3,
            s.b_q if attended else none3,
            # An ordered token's absent rows are zeros that `_affine` skips (see `_network`).
            *(((s.w_emb if s.ordered else _wt(s.w_emb)), s.b_emb) if t else (none3,) * 2),
            _wt(s.w_ih), s.b_ih, _wt(s.w_hh), s.b_hh, _wt(s.w_out), s.b_out,
            *((_wt(s.pu_wh), _wt(s.pu_wt), s.pu_b1, _wt(s.pu_w2), s.pu_b2) if s.per_uav
              else (none3,) * 5),
            *((_wt(s.tw_x), s.tb_x, _wt(s.tw_token), s.tw_out, s.tb_out, s.moves_t) if s.toward
              else (none3, none3, none4, none4, none4, np.zeros((2, 1)))),
            *((s.ts_w, s.ts_b) if s.toward and s.spot else (none3, none3)),
            [MARGIN_CLIP, s.reach2 if s.toward else 0.0],
        ]  # fmt: skip
        ints = [
            *((t.raw_dst, t.raw_src, t.counts, t.features, t.related) if t else (no,) * 5),
            s.own_index if t else no,
            s.attend if t else no,
            s.ordered if t else no,
            s.spot_index if s.toward and s.spot else no,
            [
                s.entity,
                -1 if not t or t.uav_g is None else t.uav_g,
                s.heads if t else 0,
                s.per_uav,
                s.uav_group if s.per_uav else 0,
                s.toward,
                s.toward and s.spot,
            ],
        ]
        self.floats, self.ints = _pack(floats, F32), _pack(ints, np.int64)

    def initial_state(self) -> np.ndarray:
        return np.zeros((self.size, 1, self.hidden), F32)

    def step(self, x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the members' summed Q-values [A], new hidden [M, 1, H]) for input x [D]."""
        out = np.empty_like(h)
        return _network(x, h, out, *self.floats, *self.ints), out


# An input's arrays, in the order of `CompiledInputs`' float and int packs (KNOWN, COVERED
# and the memory are the agent's state, written in place).
AGENT_ID, CELLS_X, CELLS_Y, XY, AT, AVERAGE, KNOWN, COVERED, IN_REALS = range(9)
RESCALE, OWN_AT, VISIBLE_AT, DXY_AT, AVERAGE_AT, IN_FLAGS = range(6)
# IN_FLAGS: size, use_time, uav, moves, gus, forecast, coverage; IN_REALS: relative,
# horizon, near_sq.


@_jit(fastmath=False)
def _observe(obs, own_service, t, last_move, fresh, wf, wt, wi, it):
    """`OnboardInputs.observe`: this slot's input, the memory (KNOWN, XY, AT, AVERAGE) and
    coverage (COVERED) updated in place, each float32 operation in numpy's order."""
    flags, reals = _i1(wi, it, IN_FLAGS), _f1(wf, wt, IN_REALS)
    size, use_time, uav, moves = flags[0], flags[1], flags[2], flags[3]
    gus, forecast, coverage = flags[4], flags[5], flags[6]
    relative, horizon, near_sq = reals[0], reals[1], reals[2]
    agent_id, cells_x, cells_y = _f1(wf, wt, AGENT_ID), _f1(wf, wt, CELLS_X), _f1(wf, wt, CELLS_Y)
    xy, at, average = _f2(wf, wt, XY), _f1(wf, wt, AT), _f1(wf, wt, AVERAGE)
    known, covered = _f1(wf, wt, KNOWN), _f1(wf, wt, COVERED)
    rescale, own_at = _i1(wi, it, RESCALE), _i1(wi, it, OWN_AT)
    visible_at, dxy_at = _i1(wi, it, VISIBLE_AT), _i2(wi, it, DXY_AT)
    average_at = _i1(wi, it, AVERAGE_AT)
    out = np.empty(size, F32)
    k = obs.shape[0]
    out[:k] = obs
    for i in rescale:
        out[i] *= relative
    out[k : k + agent_id.shape[0]] = agent_id
    k += agent_id.shape[0]
    if use_time:
        out[k] = F32(t) / horizon
        k += 1
    if not uav:
        out[k : k + own_service.shape[0]] = own_service
        return out[: k + own_service.shape[0]]
    if moves:
        out[k : k + moves] = 0.0
        if last_move >= 0:
            out[k + last_move] = 1.0
        k += moves
    ox, oy = obs[own_at[0]], obs[own_at[1]]
    tf = F32(t)
    entities = visible_at.shape[0]
    if fresh:
        known[:] = 0.0
        at[:] = 0.0
        average[:] = 0.0
        covered[:] = 0.0
    for e in range(entities):
        px, py = ox + obs[dxy_at[e, 0]], oy + obs[dxy_at[e, 1]]
        if fresh:
            xy[e, 0], xy[e, 1] = px, py
        if obs[visible_at[e]] > 0:
            known[e] = 1.0
            xy[e, 0], xy[e, 1] = px, py
            at[e] = tf
            if e < gus:
                average[e] = obs[average_at[e]]

    def memory(first, last, k):
        n = last - first
        for e in range(first, last):
            kf = known[e]
            j = k + e - first
            out[j] = kf
            out[j + n] = (xy[e, 0] - ox) * kf * relative
            out[j + 2 * n] = (xy[e, 1] - oy) * kf * relative
            out[j + 3 * n] = (tf - at[e]) * kf / horizon
        return k + 4 * n

    k = memory(0, gus, k)
    if gus:
        for e in range(gus):
            then = average[e] * known[e]
            out[k + e] = then
            if forecast:
                out[k + gus + e] = then * at[e] / F32(max(t, 1))
        k += gus * (2 if forecast else 1)
    if coverage:
        cells = cells_x.shape[0]
        best, nearest, left = F32(np.inf), 0, cells
        for c in range(cells):
            dx, dy = cells_x[c] - ox, cells_y[c] - oy
            sq = dx * dx + dy * dy
            if sq <= near_sq:
                covered[c] = 1.0
            if covered[c] > 0:
                left -= 1
            elif sq < best:
                best, nearest = sq, c
        seen_all = F32(1.0) if left > 0 else F32(0.0)
        out[k] = F32(left) / F32(cells)
        out[k + 1] = (cells_x[nearest] - ox) * seen_all * relative
        out[k + 2] = (cells_y[nearest] - oy) * seen_all * relative
        k += 3
    k = memory(gus, entities, k)
    return out[:k]


class CompiledInputs:
    """An `OnboardInputs` whose `observe` is one compiled call (the same input, bit for bit)."""

    def __init__(self, inputs) -> None:
        check_executor("numba")
        cfg, uav = inputs.inputs, inputs.kind == "uav"
        remembered = bool(uav and inputs.remembers)
        entities = len(inputs.visible_at) if remembered else 0
        gus = inputs.gus if remembered else 0
        moves = inputs.moves if uav and cfg.last_action else 0
        agent_id = inputs.agent_id if cfg.agent_id else []
        own_at, average_at = inputs.own_at, inputs.average_at if gus else None
        size = inputs.layout.dim + len(agent_id) + 1 + moves + 6 * entities + 5
        floats = [
            agent_id, inputs.cells_x, inputs.cells_y, np.zeros((entities, 2)),
            np.zeros(entities), np.zeros(gus), np.zeros(entities), np.zeros(len(inputs.cells_x)),
            [inputs.relative, inputs.horizon, inputs.near_sq],
        ]  # fmt: skip
        ints = [
            [] if inputs.rescale is None else inputs.rescale,
            range(own_at.start, own_at.stop) if uav else [],
            inputs.visible_at if remembered else [],
            inputs.dxy_at if remembered else np.zeros((0, 2)),
            range(average_at.start, average_at.stop) if gus else [],
            [size, cfg.time, uav, moves, gus, cfg.forecast, uav and cfg.coverage],
        ]
        self.floats, self.ints = _pack(floats, F32), _pack(ints, np.int64)
        self.own_service = bool(not uav and cfg.own_service)
        self.reset()

    def reset(self) -> None:
        self.t, self.last_move, self.fresh = 0, -1, True

    def played(self, move: int) -> None:
        self.last_move = move

    def observe(self, obs: np.ndarray, own: np.ndarray | None) -> np.ndarray:
        """This slot's input [D] from the agent's observation [obs] (and a GU's `own`)."""
        own = np.asarray(own, F32) if self.own_service else _EMPTY
        x = _observe(
            np.asarray(obs, F32), own, self.t, self.last_move, self.fresh, *self.floats, *self.ints
        )
        self.t, self.fresh = self.t + 1, False
        return x


_EMPTY = np.zeros(0, F32)
