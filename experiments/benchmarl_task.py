"""The paper's system as a BenchMARL task (`experiments.benchmarl` trains on it): a module of
its own, since BenchMARL pickles the task by its class's name and this one imports BenchMARL."""

from __future__ import annotations

import time

from benchmarl.environments.common import TaskClass
from benchmarl.experiment.callback import Callback
from torchrl.data import Composite
from torchrl.envs import RewardScaling, RewardSum

from env.torchrl_env import UplinkTorchRLEnv


class UplinkTask(TaskClass):
    """`env.torchrl_env.UplinkTorchRLEnv` of `config["scenario"]` under `config["scheme"]`:
    groups uav and user, the global state, discrete actions, one team reward (times
    `config["reward_scale"]` where a recipe sets it)."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        config = dict(self.config)
        return lambda: UplinkTorchRLEnv(
            config["scenario"], config["scheme"], num_envs, device=device, seed=seed or 0
        )

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def max_steps(self, env) -> int:
        return env.scenario.horizon

    def has_render(self, env) -> bool:
        return False

    def group_map(self, env) -> dict[str, list[str]]:
        return {group: [f"{group}_{i}" for i in range(n)] for group, n in env.groups.items()}

    def observation_spec(self, env):
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        return spec

    def info_spec(self, env):
        return None

    def state_spec(self, env):
        return Composite(state=env.full_observation_spec_unbatched["state"].clone())

    def action_spec(self, env):
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env):
        return None

    def get_env_transforms(self, env):
        # A recipe's reward scale (`task.reward_scale`): what the learner sees, not the scores.
        scale = self.config.get("reward_scale")
        return [] if scale is None else [RewardScaling(0.0, scale, in_keys=["reward"])]

    def get_reward_sum_transform(self, env):
        # One team reward at the root, reset with every episode (BenchMARL's default pairs one
        # reset key per group with the reward keys, which a single reward does not have).
        return RewardSum(in_keys=["reward"], reset_keys=["_reset"])

    @staticmethod
    def env_name() -> str:
        return "uav_uplink"


class TimeUp(Exception):
    """Raised by `Deadline` to end BenchMARL's training loop."""


class Deadline(Callback):
    """Ends training at the first collected batch after `at` (time.perf_counter seconds)."""

    def __init__(self, at: float | None) -> None:
        super().__init__()
        self.at = at

    def on_batch_collected(self, batch) -> None:
        if self.at is not None and time.perf_counter() > self.at:
            raise TimeUp
