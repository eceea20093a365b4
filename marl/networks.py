"""Local Q-networks (Section 5.1): FC -> GRU -> FC, one network per agent type (the paper's,
`--agent fc`), or the same GRU and head behind an entity encoder (`--agent entity`).

Agents of one type share the parameters; they differ through their own observations and
their own GRU states. Training runs the fused `nn.GRU` over whole episodes (1.7x faster
than a GRUCell loop in a prototype); acting runs it one step at a time.
"""

from __future__ import annotations

import torch
from torch import nn

from env.physics import DIRECTIONS
from marl.inputs import COVERAGE_SEGMENTS, FORECAST_SEGMENT, MEMORY_SEGMENTS, UAV_MEMORY_SEGMENTS


class AgentQNetwork(nn.Module):
    """Q^{xi}(o, .): obs [..., obs_dim] -> Q-values [..., num_actions], eq. (20)."""

    def __init__(
        self, obs_dim: int, num_actions: int, hidden: int = 128, encoder: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.obs_dim, self.num_actions, self.hidden = obs_dim, num_actions, hidden
        # The paper's FC input layer, or an encoder [..., obs_dim] -> [..., hidden] in its place.
        self.fc_in = nn.Linear(obs_dim, hidden) if encoder is None else None
        self.gru = nn.GRU(hidden, hidden, batch_first=True)
        self.fc_out = nn.Linear(hidden, num_actions)
        self.encoder = encoder

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """The GRU's input [..., hidden] for obs [..., obs_dim]."""
        return torch.relu(self.fc_in(obs)) if self.encoder is None else self.encoder(obs)

    def initial_state(self, batch: int, device: torch.device | str | None = None) -> torch.Tensor:
        """All-zero hidden state [1, batch, hidden] (Algorithm 1, line 5), on the network's
        device unless one is given."""
        device = self.fc_out.weight.device if device is None else device
        return torch.zeros(1, batch, self.hidden, device=device)

    def forward(self, obs: torch.Tensor, h: torch.Tensor | None = None):
        """obs [N, L, obs_dim] (N sequences of length L) -> (Q [N, L, A], h [1, N, hidden])."""
        x, h = self.gru(self.encode(obs), h)
        return self.fc_out(x), h

    def step(self, obs: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One decision: obs [N, obs_dim], h [1, N, hidden] -> (Q [N, A], new h)."""
        q, h = self.forward(obs.unsqueeze(1), h)
        return q.squeeze(1), h


# The entities of each agent type's input (`marl.inputs.AgentInputs.layouts`): token groups of
# per-entity segments, the first a visibility flag, the next two a relative x and y (a segment
# past the first three that the input lacks is left out of the token). How the
# group is pooled: "attend" (a set: attention from the agent's own features, plus a masked max)
# or "ordered" (a GU's UAVs stay in UAV order, since its action names one).
ENTITY_GROUPS = {
    "uav": (
        ("uavs", ("uav_visible", "uav_dx", "uav_dy"), "attend"),
        ("gus", ("gu_visible", "gu_dx", "gu_dy", "gu_average", "gu_power"), "attend"),
        ("memory", (*MEMORY_SEGMENTS, FORECAST_SEGMENT), "attend"),
        ("uav_memory", UAV_MEMORY_SEGMENTS, "attend"),
    ),
    "user": (("uavs", ("uav_visible", "uav_dx", "uav_dy"), "ordered"),),
}  # fmt: skip
# The GU groups of a UAV's input that `relations` adds the other UAVs' margin to, and its
# clip, in the input's units of relative position.
RELATED_GROUPS = ("gus", "memory")
MARGIN_CLIP = 2.0


def entity_indices(layout, kind: str) -> tuple[list[tuple[str, torch.Tensor, str]], torch.Tensor]:
    """([(group, index [n, f] into the input, pooling)], index of the own features): a group's
    tokens are input[..., index], the own features every segment no group takes."""
    taken, groups = set(), []
    for name, segments, pooling in ENTITY_GROUPS[kind]:
        if segments[0] not in layout.names:
            continue  # e.g. no memory input
        segments = [s for s in segments if s in layout.names]  # e.g. no forecast
        columns = [torch.arange(layout[s].start, layout[s].stop) for s in segments]
        groups.append((name, torch.stack(columns, -1), pooling))
        taken.update(segments)
    own = [torch.arange(layout[s].start, layout[s].stop) for s in layout.names if s not in taken]
    return groups, torch.cat(own)


class EntityEncoder(nn.Module):
    """One step's input [..., D] -> embedding [..., hidden]: each entity a token (its features
    and its distance, by one MLP per group), sets pooled by attention whose query is the
    agent's own features (plus a masked max), ordered groups concatenated.

    With `relations`, a UAV's GU tokens (seen and remembered) also hold how much nearer to
    the GU the nearest other UAV in sight is than the agent itself (`gu_margin`)."""

    def __init__(
        self,
        layout,
        kind: str,
        hidden: int,
        embed: int = 32,
        heads: int = 2,
        relations: bool = False,
    ) -> None:
        super().__init__()
        groups, own = entity_indices(layout, kind)
        self.names = [name for name, _, _ in groups]
        self.pooling = {name: pooling for name, _, pooling in groups}
        self.embed, self.heads = embed, heads
        self.related = [n for n in RELATED_GROUPS if n in self.names] if relations else []
        for name, index, _ in groups:
            self.register_buffer(f"index_{name}", index, persistent=False)
        self.register_buffer("own_index", own, persistent=False)
        self.own = nn.Sequential(nn.Linear(len(own), embed), nn.ReLU())
        extra = {name: 1 + (name in self.related) for name in self.names}
        self.tokens = nn.ModuleDict(
            {
                name: nn.Sequential(
                    nn.Linear(index.shape[1] + extra[name], embed),
                    nn.ReLU(),
                    nn.Linear(embed, embed),
                )
                for name, index, _ in groups
            }
        )
        self.query = nn.ModuleDict(
            {n: nn.Linear(embed, embed) for n, _, p in groups if p == "attend"}
        )
        width = embed + sum(
            2 * embed if p == "attend" else embed * index.shape[0] for _, index, p in groups
        )
        self.out = nn.Linear(width, hidden)

    def embed_tokens(self, x: torch.Tensor, name: str) -> tuple[torch.Tensor, torch.Tensor]:
        """(tokens [..., n, embed], zero where absent; present [..., n]) of one group."""
        raw = x[..., getattr(self, f"index_{name}")]  # [..., n, f]
        features = [raw, raw[..., 1:3].square().sum(-1, keepdim=True).sqrt()]
        if name in self.related:
            others = x[..., self.index_uavs]  # [..., U-1, 3]: visible, dx, dy
            features.append(gu_margin(raw[..., 1:3], others[..., 1:3], others[..., 0] > 0))
        token = self.tokens[name](torch.cat(features, -1))
        present = raw[..., 0] > 0
        return token * present.unsqueeze(-1), present

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encode(x)[0]

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(embedding [..., hidden], each group's tokens [..., n, embed]) of input x [..., D]."""
        own = self.own(x[..., self.own_index])
        parts, tokens = [own], {}
        for name in self.names:
            token, present = self.embed_tokens(x, name)
            tokens[name] = token
            if self.pooling[name] == "ordered":
                parts.append(token.flatten(-2))
                continue
            parts.extend(self._attend(self.query[name](own), token, present))
        return torch.relu(self.out(torch.cat(parts, -1))), tokens

    def _attend(self, query: torch.Tensor, token: torch.Tensor, present: torch.Tensor):
        """Multi-head attention over the present tokens (keys = values = tokens) and their max;
        zeros where none is present."""
        h, d = self.heads, self.embed // self.heads
        q = query.unflatten(-1, (h, d))  # [..., h, d]
        k = token.unflatten(-1, (h, d))  # [..., n, h, d]
        logits = (k * q.unsqueeze(-3)).sum(-1) / d**0.5  # [..., n, h]
        logits = logits.masked_fill(~present.unsqueeze(-1), -torch.inf)
        any_present = present.any(-1, keepdim=True)  # [..., 1]
        weights = torch.softmax(logits, -2).nan_to_num(0.0)  # [..., n, h]
        pooled = (weights.unsqueeze(-1) * k).sum(-3).flatten(-2)  # [..., e]
        peak = token.masked_fill(~present.unsqueeze(-1), -torch.inf).amax(-2)
        peak = torch.where(any_present, peak, torch.zeros_like(peak))
        return pooled, peak


class EntityQNetwork(AgentQNetwork):
    """Q^{xi}(o, .) with an entity encoder in place of the FC input layer: the other UAVs, the
    GUs and the remembered GUs of an agent's own input become tokens (`EntityEncoder`), then
    the GRU and the FC head as in `AgentQNetwork`. One network per agent type, as eq. (20).

    With `per_uav_levels` (a GU whose action is (association, level), index a * levels +
    level), the Q-values of associating with UAV u come from the GRU's output and UAV u's
    token by one MLP shared across the UAVs, so that "the nearest UAV" is the same function
    of every token; the FC head gives those of no association.

    With `toward_reach` > 0 (a UAV; one move's length in the input's units of relative
    position), each move's Q-value also gets, from every token of the attended groups and from
    the nearest never-sensed spot of the coverage input, a weight times how far the move heads
    toward it (`heading`): the weight of a token from the GRU's output and the token by one
    MLP per group, that of the spot from the GRU's output alone. "Fly to the GU I care about
    most" is then one weight per GU, not a direction recovered from pooled coordinates."""

    def __init__(
        self,
        layout,
        kind: str,
        num_actions: int,
        hidden: int = 128,
        relations: bool = False,
        per_uav_levels: int = 0,
        toward_reach: float = 0.0,
    ) -> None:
        encoder = EntityEncoder(layout, kind, hidden, relations=relations)
        head_actions = per_uav_levels or num_actions
        super().__init__(layout.dim, head_actions, hidden, encoder)
        self.num_actions = num_actions
        self.per_uav = None
        if per_uav_levels:
            self.per_uav = nn.Sequential(
                nn.Linear(hidden + encoder.embed, hidden),
                nn.ReLU(),
                nn.Linear(hidden, per_uav_levels),
            )
        self.toward, self.toward_spot, self.reach = None, None, toward_reach
        if toward_reach > 0:
            attended = [n for n in encoder.names if encoder.pooling[n] == "attend"]
            # Per group: relu(A x + B token) -> 1, the MLP of [x, token] with its first layer
            # split, so that A x is computed once for all the tokens.
            self.toward = nn.ModuleDict(
                {
                    n: nn.ModuleList(
                        [
                            nn.Linear(hidden, encoder.embed),
                            nn.Linear(encoder.embed, encoder.embed, bias=False),
                            nn.Linear(encoder.embed, 1),
                        ]
                    )
                    for n in attended
                }
            )
            if COVERAGE_SEGMENTS[0] in layout.names:
                self.toward_spot = nn.Linear(hidden, 1)
                spot = [layout[s].start for s in COVERAGE_SEGMENTS[1:]]
                self.register_buffer("spot_index", torch.tensor(spot), persistent=False)
            moves = torch.tensor(DIRECTIONS[:num_actions], dtype=torch.float32)
            self.register_buffer("moves", moves, persistent=False)  # [A, 2]

    def forward(self, obs: torch.Tensor, h: torch.Tensor | None = None):
        embedding, tokens = self.encoder.encode(obs)
        x, h = self.gru(embedding, h)
        q = self.head(x, tokens)
        if self.toward is not None:
            q = q + self.toward_q(obs, x, tokens)
        return q, h

    def toward_q(self, obs: torch.Tensor, x: torch.Tensor, tokens: dict[str, torch.Tensor]):
        """[..., A]: the sum over the targets of weight x `heading` (see the class)."""
        weighted = torch.zeros_like(x[..., :2])  # [..., 2]: the weighted sum of the headings
        for name, (from_x, from_token, out) in self.toward.items():
            raw = obs[..., getattr(self.encoder, f"index_{name}")]  # [..., n, f]
            hidden = torch.relu(from_x(x).unsqueeze(-2) + from_token(tokens[name]))
            weight = out(hidden) * (raw[..., :1] > 0)  # [..., n, 1]
            weighted = weighted + (weight * heading(raw[..., 1:3], self.reach)).sum(-2)
        if self.toward_spot is not None:
            spot = heading(obs[..., self.spot_index], self.reach)  # zeros once all is sensed
            weighted = weighted + self.toward_spot(x) * spot
        return weighted @ self.moves.T

    def head(self, x: torch.Tensor, tokens: dict[str, torch.Tensor]) -> torch.Tensor:
        """Q-values [..., A] from the GRU's output x [..., hidden] and the encoder's tokens
        (without `toward_q`)."""
        if self.per_uav is None:
            return self.fc_out(x)
        token = tokens["uavs"]  # [..., U, embed], the GU's UAVs in order
        paired = torch.cat([x.unsqueeze(-2).expand(*token.shape[:-1], -1), token], -1)
        per_uav = self.per_uav(paired)  # [..., U, levels]
        return torch.cat([self.fc_out(x).unsqueeze(-2), per_uav], -2).flatten(-2)


def heading(offset: torch.Tensor, reach: float) -> torch.Tensor:
    """offset [..., 2] to a target -> [..., 2]: its direction, shrunk within about one move
    of the target (offset / sqrt(|offset|^2 + reach^2)), so that no move is preferred once
    the UAV is over it; a move's projection on it is how far the move heads toward it."""
    return offset / (offset.square().sum(-1, keepdim=True) + reach**2).sqrt()


def gu_margin(gu: torch.Tensor, uav: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """gu [..., M, 2], uav [..., U-1, 2] relative positions, visible [..., U-1] ->
    [..., M, 1]: distance from the nearest visible other UAV to each GU minus the agent's
    own, clipped to [-MARGIN_CLIP, MARGIN_CLIP] (the clip with no other UAV in sight)."""
    gap = (gu.unsqueeze(-2) - uav.unsqueeze(-3)).square().sum(-1).sqrt()  # [..., M, U-1]
    gap = gap.masked_fill(~visible.unsqueeze(-2), torch.inf).amin(-1)
    own = gu.square().sum(-1).sqrt()
    return (gap - own).clamp(-MARGIN_CLIP, MARGIN_CLIP).unsqueeze(-1)
