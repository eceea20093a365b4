"""The local greedy rule (`env.local_rule`) played as a policy: the demonstrator for
HC-QMIX's optional demonstrations and a baseline of its own ("local_greedy" in the comparison).

It reads nothing but each agent's own observation vector, and remembers each UAV's last move
(what `obs_last_action` shows a learner) and what the UAV has seen before (`UavMemory`, what a
GRU could hold), so it runs under the information pattern of the distributed MARL policies,
and an agent's action never depends on another agent's observation (tested).
"""

from __future__ import annotations

from typing import Any

import torch

from env.uplink_env import UplinkEnv
from marl.buffer import EpisodeBatch
from marl.rollout import explore


class LocalGreedyTeacher:
    """Acts like `marl.rollout.Team` (same `initial_state` and `act`) from local observations."""

    def __init__(self, env: UplinkEnv) -> None:
        self.rule = env.local_rule
        self.opts = {"device": env.device, "dtype": env.dtype}  # where the observations live
        self.kinds = ("uav", "user") if env.num_user_agents else ("uav",)

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, Any]:
        """Each UAV's last move (-1 = none yet) and its empty memory."""
        shape = (batch, counts["uav"])
        last = torch.full(shape, -1, dtype=torch.long, device=self.opts["device"])
        return {"uav": last, "memory": self.rule.initial_memory(shape, **self.opts)}

    @torch.no_grad()
    def act(
        self,
        obs: dict[str, torch.Tensor],
        avail: dict[str, torch.Tensor],
        hidden: dict[str, Any],
        epsilon: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        uav, memory = self.rule.uav_actions(obs["uav"], hidden["uav"], hidden["memory"])
        actions = {"uav": explore(uav, avail["uav"], epsilon, generator)}
        if "user" in self.kinds:
            user = self.rule.user_actions(obs["user"])
            actions["user"] = explore(user, avail["user"], epsilon, generator)
        return actions, {"uav": actions["uav"], "memory": memory}

    @torch.no_grad()
    def label(self, batch: EpisodeBatch) -> dict[str, torch.Tensor]:
        """The teacher's action [B, T, N] at every slot of recorded episodes (DAgger's labels),
        replaying each UAV's memory along the episode, its last move being the one it
        actually made."""
        played = batch.actions["uav"]
        b, t, n = played.shape
        obs = batch.obs["uav"]
        last = torch.full((b, n), -1, dtype=torch.long, device=obs.device)
        memory = self.rule.initial_memory((b, n), device=obs.device, dtype=obs.dtype)
        uav = []
        for step in range(t):
            action, memory = self.rule.uav_actions(obs[:, step], last, memory)
            uav.append(action)
            last = played[:, step]
        labels = {"uav": torch.stack(uav, 1)}
        if "user" in self.kinds:
            flat = batch.obs["user"][:, :-1].reshape(b * t, *batch.obs["user"].shape[2:])
            labels["user"] = self.rule.user_actions(flat).view(b, t, -1)
        return labels
