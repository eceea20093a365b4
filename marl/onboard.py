"""Checkpoints on board: every kind of trained policy (one training, a seed ensemble, a
distilled network) as agents of the distributed-policy interface (`policies.interface`), in
numpy without torch: each agent builds its own input from its own observations
(`OnboardInputs`, the per-agent twin of `marl.inputs.AgentInputs`) and runs its network with
the executor of `marl.deploy`. They compute the batched torch team's Q-values to float32
rounding and take its decisions (on paper seeds 0-9, the same plans for every shipped
checkpoint; tests/test_interface.py). `MlpPolicy` plays an exported MLP policy (what
`experiments.benchmarl` writes for a BenchMARL training) the same way.

`distributed_policy(target, scenario)` resolves what `--policy` and `--against` name: `rule`,
a checkpoint `.pt`, or a user's `MODULE:FACTORY`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from env import ObsLayout, Scenario
from env.observations import RELATIVE_SEGMENTS
from marl.compiled import CompiledInputs, check_executor
from marl.config import InputConfig
from marl.deploy import NumpyAgent, NumpyEnsemble, gru_cell
from marl.execution import Policy, check_compatible, load_policy, local_rule_plans, rollout_plans
from marl.inputs import cover_cells
from marl.policy import members_of
from policies.interface import KINDS, PolicyError, load_factory, make_policy
from policies.local_rule import LocalRulePolicy
from policies.play import play_policy

RULE = "rule"


class OnboardInputs:
    """One agent's input (`marl.inputs`, in its order) built from its own observations, slot
    after slot: `observe(obs, own)` each slot, `played(move)` after a UAV's move. A UAV's
    memory of the GUs and of the other UAVs is one table of last sights, updated in place."""

    def __init__(self, kind: str, index: int, scenario: Scenario, inputs: InputConfig, moves: int):
        self.kind, self.index, self.inputs, self.moves = kind, index, inputs, moves
        self.scenario, s, f32 = scenario, scenario, np.float32
        self.layout = lay = getattr(ObsLayout.of(s), kind)
        self.relative = f32(s.area / s.sense_range if inputs.relative_scale == "sense" else 1.0)
        self.rescale = (
            np.concatenate([np.arange(lay[n].start, lay[n].stop) for n in RELATIVE_SEGMENTS[kind]])
            if inputs.relative_scale == "sense"
            else None
        )
        count = s.num_uavs if kind == "uav" else s.num_users
        self.agent_id = np.eye(count, dtype=f32)[index]
        self.horizon = f32(s.horizon)
        # The entities a UAV remembers: the GUs (memory) and then the other UAVs (uav_memory).
        wanted = (("gu", inputs.memory), ("uav", inputs.uav_memory)) if kind == "uav" else ()
        self.remembers = [e for e, on in wanted if on]
        if self.remembers:
            cols = lambda seg: np.concatenate(  # noqa: E731
                [np.arange(lay[f"{e}_{seg}"].start, lay[f"{e}_{seg}"].stop) for e in self.remembers]
            )
            self.visible_at, self.dxy_at = cols("visible"), np.stack([cols("dx"), cols("dy")], -1)
            self.gus = s.num_users if inputs.memory else 0
            self.average_at = lay["gu_average"] if inputs.memory else None
        self.own_at = lay["own_xy"] if kind == "uav" else None
        self.cells_x, self.cells_y = cover_cells().astype(f32).T.copy()
        self.near_sq = f32((s.sense_range / s.area) ** 2)
        self.reset()

    def reset(self) -> None:
        self.t = 0
        self.last_move = -1
        self.known = self.covered = None

    def played(self, move: int) -> None:
        self.last_move = move

    def observe(self, obs: np.ndarray, own: np.ndarray | None) -> np.ndarray:
        """This slot's input [D] from the agent's observation [obs] (and a GU's `own`)."""
        inputs, f32 = self.inputs, np.float32
        x = obs.astype(f32, copy=True)
        if self.rescale is not None:
            x[self.rescale] *= self.relative
        parts = [x]
        if inputs.agent_id:
            parts.append(self.agent_id)
        if inputs.time:
            parts.append(np.array([f32(self.t) / self.horizon], f32))
        if self.kind == "uav":
            if inputs.last_action:
                one_hot = np.zeros(self.moves, f32)
                if self.last_move >= 0:
                    one_hot[self.last_move] = 1.0
                parts.append(one_hot)
            xy = obs[self.own_at]
            gus, uavs = self._remember(obs, xy) if self.remembers else ([], [])
            parts += gus
            if inputs.coverage:
                parts.append(self._cover(xy))
            parts += uavs
        elif inputs.own_service:
            parts.append(own.astype(f32))
        self.t += 1
        return np.concatenate(parts)

    def _remember(self, obs: np.ndarray, own: np.ndarray) -> tuple[list, list]:
        """`AgentInputs._remember` and `._remember_uavs` for this UAV: the last sight of
        every remembered entity taken in, and (the GUs' parts, the other UAVs' parts)."""
        f32, m = np.float32, self.gus
        visible = obs[self.visible_at] > 0
        xy = own + obs[self.dxy_at]
        if self.known is None:
            self.known, self.xy, self.at = visible.copy(), xy, np.zeros(len(visible), f32)
            self.average = np.zeros(m, f32)
        self.known |= visible
        np.copyto(self.xy, xy, where=visible[:, None])
        np.copyto(self.at, f32(self.t), where=visible)
        known = self.known.astype(f32)
        offset = (self.xy - own) * known[:, None] * self.relative
        age = (f32(self.t) - self.at) * known / self.horizon
        parts = [known, offset[:, 0], offset[:, 1], age]
        gus, uavs = [p[:m] for p in parts], [p[m:] for p in parts]
        if m:
            np.copyto(self.average, obs[self.average_at], where=visible[:m])
            then = self.average * gus[0]
            gus.append(then)
            if self.inputs.forecast:
                gus.append(then * self.at[:m] / f32(max(self.t, 1)))
        return gus, uavs

    def _cover(self, own: np.ndarray) -> np.ndarray:
        """`AgentInputs._cover` for this UAV."""
        dx, dy = self.cells_x - own[0], self.cells_y - own[1]
        sq = dx * dx + dy * dy
        near = sq <= self.near_sq
        self.covered = near if self.covered is None else np.logical_or(self.covered, near, near)
        sq[self.covered] = np.inf
        nearest, left = sq.argmin(), len(sq) - np.count_nonzero(self.covered)
        to = np.array([dx[nearest], dy[nearest]]) * np.float32(left > 0) * self.relative
        return np.array([np.float32(left) / np.float32(len(sq)), *to], np.float32)


class CheckpointAgent:
    """One agent of a checkpoint: its inputs, its network's hidden state, greedy on the
    available actions (eq. (27))."""

    def __init__(self, inputs: OnboardInputs, net: NumpyAgent | NumpyEnsemble) -> None:
        self.inputs, self.net = inputs, net
        self.reset()

    def reset(self) -> None:
        self.inputs.reset()
        self.hidden = self.net.initial_state()

    def q_values(self, obs: np.ndarray, own: np.ndarray | None) -> np.ndarray:
        """This slot's Q-values [A] (the agent's input and hidden state move on a slot)."""
        q, self.hidden = self.net.step(self.inputs.observe(obs, own), self.hidden)
        return q

    def act(self, obs: np.ndarray, avail: np.ndarray, own: np.ndarray | None) -> int:
        action = int(np.where(avail, self.q_values(obs, own), -np.inf).argmax())
        self.inputs.played(action)
        return action


class CheckpointPolicy:
    """A checkpoint of `marl.train`, `marl.ensemble` or `marl.distill` through the
    interface; it observes with the sensing range it was trained with."""

    def __init__(self, policy: Policy, path: str | None = None, executor: str = "auto") -> None:
        self.policy, self.path = policy, path
        self.executor = check_executor(executor)
        self.scheme = policy.config.run.scheme
        self.sense_range = policy.trained_on.sense_range
        self.inputs = policy.team.inputs
        members, reads = members_of(policy.team)
        self.nets = {
            k: NumpyAgent(members[0][k], self.executor)
            if len(members) == 1
            else NumpyEnsemble([m[k] for m in members], [r[k] for r in reads], self.executor)
            for k in policy.team.kinds
        }

    def agent(self, kind: str, index: int) -> CheckpointAgent:
        sc = self.policy.trained_on
        moves = 5 if sc.hover_action else 4
        inputs = OnboardInputs(kind, index, sc, self.inputs, moves)
        if self.executor == "numba":
            inputs = CompiledInputs(inputs)
        return CheckpointAgent(inputs, self.nets[kind])


# The format of an exported MLP policy (`experiments.benchmarl` writes one).
MLP_FORMAT = "uav-uplink/mlp-policy/1"
# How an exported MLP's agent turns its outputs into an action: the best one (Q-values, or a
# policy's mode) or a draw from the softmax of its logits.
DECISIONS = ("greedy", "sample")
ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
}


def save_mlp_policy(
    path,
    scenario: Scenario,
    scheme: str,
    groups: dict,
    activation: str,
    training: dict,
    decide: str = "greedy",
) -> None:
    """Write an MLP policy: per agent group ("uav", "user") its layers [(W [out, in], b)],
    one network for the group (`shared`) or a leading agent axis, then `decide` on the output
    (DECISIONS). A group with `gru` (W_ih [3H, in], W_hh [3H, H], b_ih, b_hh: torch's GRU
    cell) runs each observation through it first, its hidden state the MLP's input."""
    import torch

    from env.scenario import to_dict

    if activation not in ACTIVATIONS:
        raise ValueError(f"activation {activation!r}: allowed {', '.join(ACTIVATIONS)}")
    if decide not in DECISIONS:
        raise ValueError(f"decide {decide!r}: allowed {', '.join(DECISIONS)}")
    tensors = {
        g: {
            "layers": [(torch.as_tensor(w), torch.as_tensor(b)) for w, b in v["layers"]],
            "shared": v["shared"],
            **({"gru": [torch.as_tensor(a) for a in v["gru"]]} if v.get("gru") else {}),
        }
        for g, v in groups.items()
    }
    payload = {
        "format": MLP_FORMAT,
        "scheme": scheme,
        "scenario": to_dict(scenario),
        "activation": activation,
        "decide": decide,
        "groups": tensors,
        "training": training,
    }
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(path).with_name(f".{Path(path).name}.tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def read_mlp_policy(path) -> dict | None:
    """The payload of an exported MLP policy at `path`, or None for anything else (a
    checkpoint of `marl.train` is read by `marl.checkpoint`, which names what is wrong)."""
    import torch

    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:
        return None
    return data if isinstance(data, dict) and data.get("format") == MLP_FORMAT else None


class _MlpAgent:
    def __init__(self, layers, activation, rng: np.random.Generator | None = None, gru=None):
        self.layers = [
            (np.asarray(w, np.float32).T.copy(), np.asarray(b, np.float32)) for w, b in layers
        ]
        self.activation, self.rng = activation, rng
        self.gru = None  # (W_ih^T, W_hh^T, b_ih, b_hh) of a recurrent agent
        if gru is not None:
            w_ih, w_hh, b_ih, b_hh = (np.asarray(a, np.float32) for a in gru)
            self.gru = (w_ih.T.copy(), w_hh.T.copy(), b_ih, b_hh)
        self.reset()

    def reset(self) -> None:
        self.hidden = None if self.gru is None else np.zeros(self.gru[1].shape[0], np.float32)

    def outputs(self, obs: np.ndarray) -> np.ndarray:
        """The network's outputs (logits or Q-values) for this slot's observation; a recurrent
        agent's state moves on a slot."""
        x = obs
        if self.gru is not None:
            w_ih, w_hh, b_ih, b_hh = self.gru
            x = self.hidden = gru_cell(x @ w_ih + b_ih, self.hidden @ w_hh + b_hh, self.hidden)
        for k, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if k < len(self.layers) - 1:
                x = self.activation(x)
        return x

    def act(self, obs: np.ndarray, avail: np.ndarray, own) -> int:
        x = self.outputs(obs)
        x = np.where(avail, x, -np.inf)
        if self.rng is None:
            return int(x.argmax())
        # A draw from softmax(logits) over the available actions, by its inverse CDF.
        p = np.cumsum(np.exp(x - x.max()))
        return int(min(np.searchsorted(p, self.rng.random() * p[-1], side="right"), len(p) - 1))


class MlpPolicy:
    """An exported MLP policy (`save_mlp_policy`): each agent decides on its network's output
    for its own observation, greedy or by a draw from the softmax of its logits (`decide`,
    DECISIONS: a policy-gradient actor's trained policy is the stochastic one); it observes
    with the sensing range it was trained with. Each agent draws from a generator of its own,
    seeded by `seed`, its kind, its index and its episode count, so a run of episodes plays
    the same every time."""

    def __init__(self, payload: dict, path: str | None = None, seed: int = 0) -> None:
        from env.scenario import from_dict

        self.path, self.scheme = path, payload["scheme"]
        self.trained_on = from_dict(payload["scenario"])
        self.sense_range = self.trained_on.sense_range
        self.groups, self.training = payload["groups"], payload.get("training", {})
        self.activation = ACTIVATIONS[payload["activation"]]
        self.decide = payload.get("decide", "greedy")
        if self.decide not in DECISIONS:
            raise ValueError(f"decide {self.decide!r}: allowed {', '.join(DECISIONS)}")
        self.seed, self.episodes = seed, {}

    def agent(self, kind: str, index: int) -> _MlpAgent:
        group = self.groups[kind]
        layers, gru = group["layers"], group.get("gru")
        if not group["shared"]:
            layers = [(w[index], b[index]) for w, b in layers]
            gru = None if gru is None else [a[index] for a in gru]
        rng = None
        if self.decide == "sample":
            episode = self.episodes[kind, index] = self.episodes.get((kind, index), -1) + 1
            rng = np.random.default_rng([self.seed, KINDS.index(kind), index, episode])
        return _MlpAgent(layers, self.activation, rng, gru)


def distributed_policy(
    target: str, scenario: Scenario, name: str | None = None, executor: str = "auto"
):
    """The policy `target` names, for `scenario`: `rule` (the local rule), a checkpoint `.pt`
    (checked to fit the scenario; its agents run on `executor`, `marl.compiled`) or
    `MODULE:FACTORY` (a factory `make(scenario)`); a problem is one PolicyError naming it."""
    name = name or target
    try:
        executor = check_executor(executor)
    except ValueError as exc:
        raise PolicyError(f"policy {name}: {exc}") from None
    if target == RULE:
        return make_policy(name, LocalRulePolicy, scenario)
    if target.endswith(".pt"):
        try:
            exported = read_mlp_policy(target)
            policy = MlpPolicy(exported, target) if exported else load_policy(target)
            check_compatible(policy, scenario)
        except ValueError as exc:
            raise PolicyError(f"policy {name}: {exc}") from None
        return policy if exported else CheckpointPolicy(policy, target, executor)
    try:
        factory = load_factory(target)
    except PolicyError as exc:
        raise PolicyError(f"policy {name}: {exc}") from None
    return make_policy(name, factory, scenario)


def policy_specs(specs: list[str] | None) -> list[tuple[str, str]]:
    """`--policy [NAME=]TARGET` options as (name, target) pairs; a name defaults to the
    target's stem (`examples/greedy.py:make` -> greedy) and names must differ."""
    out: dict[str, str] = {}
    for spec in specs or []:
        name, sep, target = spec.partition("=")
        if not sep:
            target, name = spec, default_name(spec)
        if not name or not target:
            raise PolicyError(f"--policy {spec!r}: expected [NAME=]TARGET")
        if name in out:
            raise PolicyError(f"--policy {spec!r}: a row named {name!r} is already given")
        out[name] = target
    return list(out.items())


def default_name(target: str) -> str:
    """A row's name from its target: `rule`, a checkpoint's stem, a factory's module (its
    file's stem, or the last part of its dotted name)."""
    if target == RULE or target.endswith(".pt"):
        return Path(target).stem
    module = target.rpartition(":")[0]
    return Path(module).stem if module.endswith(".py") else module.rpartition(".")[-1]


def play(policy, scenario: Scenario, seeds, name: str = "policy"):
    """`policy` (of `distributed_policy`) on the layouts of `seeds`: each (scenario, plan,
    metrics). A checkpoint is played by its batched torch team and the rule by its batched
    form, which take the decisions of their agents here (tests/test_interface.py) in a
    fraction of the time; any other policy agent by agent (`policies.play`)."""
    if isinstance(policy, CheckpointPolicy):
        return rollout_plans(policy.policy, scenario, seeds)
    if type(policy) is LocalRulePolicy:
        return local_rule_plans(scenario, seeds, policy.sense_range, policy.scheme)
    return play_policy(policy, scenario, seeds, name)


def algorithm_of(policy) -> str:
    """What made `policy`: `local_rule`, a checkpoint's algorithm (hc_qmix, ...), an exported
    library policy's (`benchmarl mappo`), or `own` for a user's policy."""
    if isinstance(policy, LocalRulePolicy):
        return "local_rule"
    if isinstance(policy, CheckpointPolicy):
        return policy.policy.config.run.algo
    if isinstance(policy, MlpPolicy):
        library = policy.training.get("library", "").split(" ")[0]
        return f"{library} {policy.training.get('algorithm', '')}".strip()
    return "own"


def chosen_policies(args, scenario: Scenario) -> list[tuple[str, object]]:
    """The (name, policy) pairs of `cli.add_policy_and_layouts`' options, every one loaded and
    checked before anything is played."""
    if args.checkpoint:
        specs = [(default_name(args.checkpoint), args.checkpoint)]
    elif args.local_rule:
        specs = [("local_rule", RULE)]
    else:
        specs = policy_specs(args.policy)
    return [(name, distributed_policy(target, scenario, name)) for name, target in specs]
