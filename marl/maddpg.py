"""MADDPG for discrete actions (Section 6.2's baseline), on the same buffer and agent networks.

- Actors: one FC -> GRU -> FC network per agent type (parameters shared within the type, the
  agent id appended to each observation), whose outputs are action logits; deployed greedily
  (argmax), explored epsilon-greedily like the value-based family.
- Critic: centralized, one network with the agent id as input: Q_i(s, a_1, ..., a_N) from the
  state and every agent's one-hot action.
- Actor update: the agent's own action is replaced by a straight-through Gumbel-softmax sample
  of its masked logits (a valid one-hot action), the others' come from the buffer, and the
  actor ascends Q_i. Targets: soft updates with rate `tau`.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn import functional as F

from marl.buffer import EpisodeBatch
from marl.config import LearnerConfig
from marl.learner import agent_q_values


def masked_gumbel_softmax(
    logits: torch.Tensor, avail: torch.Tensor, temperature: float = 1.0
) -> torch.Tensor:
    """A one-hot sample over the available actions, with straight-through gradients."""
    return F.gumbel_softmax(logits.masked_fill(~avail, -1e9), tau=temperature, hard=True)


class CentralCritic(nn.Module):
    """Q_i(s, a): state, all agents' one-hot actions and agent i's id -> a scalar per agent."""

    def __init__(self, state_dim: int, action_dims: list[int], hidden: int) -> None:
        super().__init__()
        self.num_agents = len(action_dims)
        width = state_dim + sum(action_dims) + self.num_agents
        self.net = nn.Sequential(
            nn.Linear(width, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def forward(self, state: torch.Tensor, joint_action: torch.Tensor) -> torch.Tensor:
        """state [B,T,S], joint_action [B,T,sum A] -> Q [B,T,N]."""
        b, t, _ = state.shape
        ids = torch.eye(self.num_agents, device=state.device).expand(b, t, -1, -1)
        shared = (
            torch.cat([state, joint_action], -1).unsqueeze(2).expand(-1, -1, self.num_agents, -1)
        )
        return self.net(torch.cat([shared, ids], -1)).squeeze(-1)


class MADDPGLearner:
    """Centralized critic, decentralized actors; `agents` are the actors `Team` deploys."""

    def __init__(
        self,
        agents: nn.ModuleDict,
        state_dim: int,
        counts: dict[str, int],
        config: LearnerConfig,
        tau: float = 0.01,
    ) -> None:
        self.agents, self.config, self.tau = agents, config, tau
        self.kinds = list(agents)
        self.counts = counts
        action_dims = [agents[k].num_actions for k in self.kinds for _ in range(counts[k])]
        self.critic = CentralCritic(state_dim, action_dims, config.hidden)
        self.target_agents = copy.deepcopy(agents)
        self.target_critic = copy.deepcopy(self.critic)
        self.actor_optimizer = torch.optim.Adam(agents.parameters(), lr=config.lr)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=config.lr)
        self.updates = 0

    def _joint(self, per_kind: dict[str, torch.Tensor]) -> torch.Tensor:
        """Per-type one-hot actions [B,T,N,A] -> the joint action vector [B,T,sum A]."""
        return torch.cat([per_kind[k].flatten(2) for k in self.kinds], -1)

    def update_targets(self) -> None:
        """Hard copies are not used: MADDPG's targets follow by soft updates."""

    def _soft_update(self) -> None:
        with torch.no_grad():
            for online, target in (
                (self.agents, self.target_agents),
                (self.critic, self.target_critic),
            ):
                for p, tp in zip(online.parameters(), target.parameters(), strict=True):
                    tp.lerp_(p, self.tau)

    def train_step(self, batch: EpisodeBatch) -> dict[str, float]:
        cfg = self.config
        taken = {
            k: F.one_hot(batch.actions[k], self.agents[k].num_actions).float() for k in self.kinds
        }
        with torch.no_grad():
            target_logits = agent_q_values(self.target_agents, batch.obs)
            next_actions = {
                k: F.one_hot(
                    target_logits[k][:, 1:]
                    .masked_fill(~batch.avail[k][:, 1:], -torch.inf)
                    .argmax(-1),
                    self.agents[k].num_actions,
                ).float()
                for k in self.kinds
            }
            next_q = self.target_critic(batch.state[:, 1:], self._joint(next_actions))
            filled = batch.filled
            nxt = torch.cat([filled[:, 1:], torch.zeros_like(filled[:, :1])], 1)
            terminal = (filled * (1 - nxt)).unsqueeze(-1)
            target = batch.reward.unsqueeze(-1) + cfg.gamma * (1 - terminal) * next_q
        mask = filled.unsqueeze(-1).expand_as(next_q)
        q = self.critic(batch.state[:, :-1], self._joint(taken))
        critic_loss = (((q - target) * mask) ** 2).sum() / mask.sum()
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.grad_clip)
        self.critic_optimizer.step()

        logits = agent_q_values(self.agents, batch.obs)
        sampled = {
            k: masked_gumbel_softmax(logits[k][:, :-1], batch.avail[k][:, :-1]) for k in self.kinds
        }
        # Agent i's critic sees its own sampled action and the others' buffered ones.
        actor_terms = []
        offset = 0
        for k in self.kinds:
            for i in range(self.counts[k]):
                joint = {j: taken[j] for j in self.kinds}
                mixed = joint[k].clone()
                mixed[:, :, i] = sampled[k][:, :, i]
                joint[k] = mixed
                q_i = self.critic(batch.state[:, :-1], self._joint(joint))[..., offset]
                actor_terms.append((q_i * filled).sum() / filled.sum())
                offset += 1
        regularizer = sum((logits[k][:, :-1] ** 2).mean() for k in self.kinds)
        actor_loss = -torch.stack(actor_terms).mean() + 1e-3 * regularizer
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.agents.parameters(), cfg.grad_clip)
        self.actor_optimizer.step()
        self._soft_update()
        self.updates += 1
        return {
            "loss": float(critic_loss.detach()),
            "actor_loss": float(actor_loss.detach()),
            "grad_norm": float(grad_norm),
            "q_taken_mean": float((q.detach() * mask).sum() / mask.sum()),
        }

    def state_dict(self) -> dict:
        return {
            "agents": self.agents.state_dict(),
            "target_agents": self.target_agents.state_dict(),
            "critic": self.critic.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, data: dict) -> None:
        self.agents.load_state_dict(data["agents"])
        self.target_agents.load_state_dict(data["target_agents"])
        self.critic.load_state_dict(data["critic"])
        self.target_critic.load_state_dict(data["target_critic"])
        self.actor_optimizer.load_state_dict(data["actor_optimizer"])
        self.critic_optimizer.load_state_dict(data["critic_optimizer"])
        self.updates = int(data["updates"])
