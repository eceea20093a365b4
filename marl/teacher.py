"""The local greedy rule (`env.local_rule`) played as a policy: the demonstrator for
HC-QMIX's optional demonstrations and a baseline of its own ("local_greedy" in the comparison).

It reads nothing but each agent's own observation vector and remembers each UAV's last move
(what `obs_last_action` shows a learner), so it runs under the information pattern of the
distributed MARL policies, and an agent's action never depends on another agent's
observation (tested).
"""

from __future__ import annotations

import torch

from env.uplink_env import UplinkEnv
from marl.buffer import EpisodeBatch
from marl.rollout import explore


class LocalGreedyTeacher:
    """Acts like `marl.rollout.Team` (same `initial_state` and `act`) from local observations."""

    def __init__(self, env: UplinkEnv) -> None:
        self.rule = env.local_rule
        self.kinds = ("uav", "user") if env.num_user_agents else ("uav",)

    def initial_state(self, batch: int, counts: dict[str, int]) -> dict[str, torch.Tensor]:
        """Each UAV's last move, -1 = none yet."""
        return {"uav": torch.full((batch, counts["uav"]), -1, dtype=torch.long)}

    @torch.no_grad()
    def act(
        self,
        obs: dict[str, torch.Tensor],
        avail: dict[str, torch.Tensor],
        hidden: dict[str, torch.Tensor],
        epsilon: float = 0.0,
        generator: torch.Generator | None = None,
    ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        uav = self.rule.uav_actions(obs["uav"], hidden["uav"])
        actions = {"uav": explore(uav, avail["uav"], epsilon, generator)}
        if "user" in self.kinds:
            user = self.rule.user_actions(obs["user"])
            actions["user"] = explore(user, avail["user"], epsilon, generator)
        return actions, {"uav": actions["uav"]}

    @torch.no_grad()
    def label(self, batch: EpisodeBatch) -> dict[str, torch.Tensor]:
        """The teacher's action [B, T, N] at every slot of recorded episodes (DAgger's labels),
        its search heading being the move each UAV actually made in the slot before."""
        played = batch.actions["uav"]
        b, t, _ = played.shape
        previous = torch.cat([torch.full_like(played[:, :1], -1), played[:, :-1]], 1)
        flat = {k: v[:, :-1].reshape(b * t, *v.shape[2:]) for k, v in batch.obs.items()}
        uav = self.rule.uav_actions(flat["uav"], previous.reshape(b * t, -1))
        labels = {"uav": uav.view(b, t, -1)}
        if "user" in self.kinds:
            labels["user"] = self.rule.user_actions(flat["user"]).view(b, t, -1)
        return labels
