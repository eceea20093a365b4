"""A TorchRL environment over the batched `UplinkEnv`, for outside MARL libraries (TorchRL's
own losses, BenchMARL): B episodes at once, with agent groups.

    from env.torchrl_env import UplinkTorchRLEnv
    env = UplinkTorchRLEnv("scenarios/paper.yaml", scheme="tapc", num_envs=64)  # train layouts
    td = env.rollout(150)

Groups `uav` (U agents) and `user` (M agents; none under TC, where GUs do not decide), each
with `(group, "observation")` [B, n, D] and a Categorical `(group, "action")` [B, n]; the
global `state` [B, S] (eq. (14)); one team `reward` [B, 1] (the paper's shared reward);
`done` and `terminated` at slot T for every episode together (the task ends there: nothing to
bootstrap from), `truncated` never. Layouts come from `env.layouts`' `train` stream unless
asked (`layouts`), K + b for episode b of the reset that starts at layout K (the env's seed,
then the next B each reset); `layout_seeds` plays the same B layouts on every reset. A
partial reset (some episodes only) is refused: all B episodes run in step. Needs the
`torchrl` extra: `pip install -e ".[torchrl]"`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from env.layouts import Split
from env.plan import Plan
from env.scenario import Scenario, load_scenario
from env.schemes import Scheme
from env.uplink_env import EnvStep, UplinkEnv


class UplinkTorchRLEnv(EnvBase):
    """The paper's Dec-POMDP (Section 4) as a batched TorchRL `EnvBase`."""

    def __init__(
        self,
        scenario: Scenario | str = "scenarios/paper.yaml",
        scheme: Scheme | str = Scheme.TAPC,
        num_envs: int = 64,
        layouts: Split | str = Split.TRAIN,
        layout_seeds: Sequence[int] | None = None,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        try:
            self.layouts = Split(layouts)
        except ValueError:
            allowed = ", ".join(s.value for s in Split)
            raise ValueError(f"layouts: unknown value {layouts!r}; allowed: {allowed}") from None
        if layout_seeds is not None and len(layout_seeds) != num_envs:
            raise ValueError(
                f"layout_seeds: {len(layout_seeds)} seeds for num_envs = {num_envs} episodes"
            )
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.scenario = scenario
        self.uplink = UplinkEnv(scenario, num_envs, scheme, device=device)
        self.layout_seeds = None if layout_seeds is None else [int(s) for s in layout_seeds]
        self.groups = {"uav": scenario.num_uavs}
        if self.uplink.num_user_agents:
            self.groups["user"] = self.uplink.num_user_agents
        self._next_seed = seed
        self._episode_seeds: list[int] = []
        self._make_specs()

    def _make_specs(self) -> None:
        b, env = self.batch_size[0], self.uplink
        dims = {"uav": env.uav_obs_dim, "user": env.user_obs_dim}
        actions = {"uav": env.layout.num_uav_actions, "user": env.layout.num_user_actions}
        observation, action = {}, {}
        for group, n in self.groups.items():
            shape = (b, n)
            observation[group] = Composite(
                observation=Unbounded((*shape, dims[group]), device=self.device),
                shape=shape,
            )
            action[group] = Composite(
                action=Categorical(actions[group], shape, device=self.device), shape=shape
            )
        self.observation_spec = Composite(
            **observation,
            state=Unbounded((b, env.state_dim), device=self.device),
            shape=(b,),
        )
        self.action_spec = Composite(**action, shape=(b,))
        self.reward_spec = Composite(reward=Unbounded((b, 1), device=self.device), shape=(b,))
        flag = Categorical(2, (b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=(b,)
        )

    def _set_seed(self, seed: int | None) -> None:
        """The first layout of the next reset (episode b plays layout seed + b)."""
        self._next_seed = 0 if seed is None else int(seed)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        if tensordict is not None and "_reset" in tensordict.keys():
            if not bool(tensordict["_reset"].all()):
                raise ValueError(
                    "a partial reset is not supported: the B episodes of this env run in step "
                    "(every one ends at slot T)"
                )
        if self.layout_seeds is not None:
            seeds = self.layout_seeds
        else:
            b = self.batch_size[0]
            seeds = list(range(self._next_seed, self._next_seed + b))
            self._next_seed += b
        self._episode_seeds = seeds
        out = self.uplink.reset(seed=seeds, split=self.layouts)
        return self._output(out, done=False).exclude("reward")

    def _step(self, tensordict: TensorDict) -> TensorDict:
        uav = tensordict["uav", "action"]
        user = tensordict["user", "action"] if "user" in self.groups else None
        out = self.uplink.step(uav, user)
        return self._output(out, done=bool(out.done[0]))

    def _output(self, out: EnvStep, done: bool) -> TensorDict:
        b = self.batch_size[0]
        data = {
            "uav": TensorDict({"observation": out.uav_obs}, batch_size=(b, self.groups["uav"])),
            "state": out.state,
            "reward": out.reward.view(b, 1).to(torch.float32),
            "done": torch.full((b, 1), done, device=self.device),
            "terminated": torch.full((b, 1), done, device=self.device),
            "truncated": torch.zeros((b, 1), dtype=torch.bool, device=self.device),
        }
        if "user" in self.groups:
            data["user"] = TensorDict(
                {"observation": out.user_obs}, batch_size=(b, self.groups["user"])
            )
        return TensorDict(data, batch_size=(b,), device=self.device)

    def plans(self) -> list[Plan]:
        """Each finished episode as a `Plan`; score it with
        `env.evaluate_plan(scenario, plan)` against `episode_scenarios()`'s scenario."""
        return [self.uplink.plan(b) for b in range(self.batch_size[0])]

    def episode_scenarios(self) -> list[Scenario]:
        """The scenario of each episode's layout, against which its plan is checked."""
        return [self.uplink.episode_scenario(b) for b in range(self.batch_size[0])]

    @property
    def episode_seeds(self) -> list[int]:
        """The layout seeds of the episodes now running (of the `layouts` stream)."""
        return list(self._episode_seeds)
