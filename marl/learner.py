"""The value-decomposition learner (HC-QMIX, per-group QMIX, VDN, IDQN): the mixer is injected.

Loss (eq. (26), squared as in PyMARL): sum over groups g and filled slots of
(Q_g(s_t, a_t) - y_t^g)^2 / (filled slots x groups), with y_t^g = r_t + gamma Q_g^-(s_{t+1},
a*_{t+1}) (double-Q: a* is the online networks' greedy action, valued by the targets), the
final slot terminal, or TD(lambda) targets when `td_lambda` > 0.
The learner's settings are `marl.config.LearnerConfig`.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from env.schemes import ActionLayout
from marl.buffer import EpisodeBatch
from marl.config import LearnerConfig
from marl.inputs import AgentInputs
from marl.mixers import GroupQMixer, IndependentMixer, QMixer, VDNMixer
from marl.networks import AgentQNetwork, EntityQNetwork


def build_mixer(
    algo: str, group_sizes: list[int], state_dim: int, config: LearnerConfig
) -> nn.Module:
    """The mixer that defines each algorithm of the family."""
    n = sum(group_sizes)
    if algo == "hc_qmix":
        return QMixer(n, state_dim, config.mixer_embed, config.hypernet_embed)
    if algo == "qmix":
        return GroupQMixer(group_sizes, state_dim, config.mixer_embed, config.hypernet_embed)
    if algo == "vdn":
        return VDNMixer()
    if algo == "idqn":
        return IndependentMixer()
    raise ValueError(f"--algo: unknown value {algo!r}")


def agent_q_values(agents: nn.ModuleDict, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Q-values [B, L, N, A] of every agent over whole sequences obs [B, L, N, D]."""
    out = {}
    for kind, net in agents.items():
        x = obs[kind]
        b, length, n, d = x.shape
        q, _ = net(x.permute(0, 2, 1, 3).reshape(b * n, length, d))
        out[kind] = q.view(b, n, length, -1).permute(0, 2, 1, 3)
    return out


def td_lambda_targets(
    reward: torch.Tensor, next_value: torch.Tensor, terminal: torch.Tensor, gamma: float, lam: float
) -> torch.Tensor:
    """y_t = r_t + gamma (1 - d_t) [(1 - lam) V_{t+1} + lam y_{t+1}] backwards; lam = 0 is one-step.

    reward, terminal [B, T, 1]; next_value [B, T, G] (the target value of s_{t+1}).
    """
    targets = torch.zeros_like(next_value)
    carry = next_value[:, -1]
    for t in reversed(range(reward.shape[1])):
        bootstrap = (1 - lam) * next_value[:, t] + lam * carry
        targets[:, t] = reward[:, t] + gamma * (1 - terminal[:, t]) * bootstrap
        carry = targets[:, t]
    return targets


class ValueDecompositionLearner:
    """Online and target agent networks and mixer, Adam, double-Q TD updates."""

    def __init__(self, agents: nn.ModuleDict, mixer: nn.Module, config: LearnerConfig) -> None:
        self.agents = agents
        self.mixer = mixer
        self.config = config
        self.target_agents = copy.deepcopy(agents)
        self.target_mixer = copy.deepcopy(mixer)
        # The policy's weights with --average-from-slots: the mean of the online agents after
        # each update since (snapshots of one run swing by several Gbit; their mean less).
        self.average_agents = copy.deepcopy(agents) if config.average_from_slots else None
        self.averaged = 0  # updates in that mean; the policy is the online agents until one
        self.params = list(agents.parameters()) + list(mixer.parameters())
        self.optimizer = torch.optim.Adam(self.params, lr=config.lr)
        self.updates = 0

    def update_targets(self) -> None:
        self.target_agents.load_state_dict(self.agents.state_dict())
        self.target_mixer.load_state_dict(self.mixer.state_dict())

    def set_learning_rate(self, lr: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    @torch.no_grad()
    def add_to_average(self) -> None:
        """Stochastic weight averaging: average <- average + (online - average) / n after the
        n-th update averaged, so that it is the mean of the n online snapshots."""
        self.averaged += 1
        _lerp(self.average_agents, self.agents, 1.0 / self.averaged)

    def loss(self, batch: EpisodeBatch) -> tuple[torch.Tensor, dict[str, float]]:
        """The TD loss of eq. (26) on the batch's filled slots."""
        cfg = self.config
        kinds = list(self.agents)
        q = agent_q_values(self.agents, batch.obs)
        chosen = torch.cat(
            [q[k][:, :-1].gather(-1, batch.actions[k].unsqueeze(-1)).squeeze(-1) for k in kinds], -1
        )  # [B, T, N]
        with torch.no_grad():
            target_q = agent_q_values(self.target_agents, batch.obs)
            next_values = []
            for k in kinds:
                avail = batch.avail[k][:, 1:]
                if cfg.double_q:
                    greedy = (
                        q[k][:, 1:]
                        .detach()
                        .masked_fill(~avail, -torch.inf)
                        .argmax(-1, keepdim=True)
                    )
                    next_values.append(target_q[k][:, 1:].gather(-1, greedy).squeeze(-1))
                else:
                    next_values.append(target_q[k][:, 1:].masked_fill(~avail, -torch.inf).amax(-1))
            next_value = self.target_mixer(torch.cat(next_values, -1), batch.state[:, 1:])
            # The slot after the last filled one ends the episode: no bootstrap from it. A
            # window cut before its episode's end bootstraps from the step after it.
            filled = batch.filled
            after = torch.zeros_like(filled[:, :1])
            if batch.truncated is not None:
                after = batch.truncated.to(filled.dtype).unsqueeze(-1)
            nxt = torch.cat([filled[:, 1:], after], 1)
            terminal = (filled * (1 - nxt)).unsqueeze(-1)
            targets = td_lambda_targets(
                batch.reward.unsqueeze(-1), next_value, terminal, cfg.gamma, cfg.td_lambda
            )
        mixed = self.mixer(chosen, batch.state[:, :-1])  # [B, T, G]
        mask = batch.trained.unsqueeze(-1).expand_as(mixed)
        td = (mixed - targets) * mask
        loss = (td**2).sum() / mask.sum()
        info = {
            "q_taken_mean": float((mixed.detach() * mask).sum() / mask.sum()),
            "target_mean": float((targets * mask).sum() / mask.sum()),
            "td_abs_mean": float(td.detach().abs().sum() / mask.sum()),
        }
        return loss, info

    def state_dict(self) -> dict:
        data = {
            "agents": self.agents.state_dict(),
            "target_agents": self.target_agents.state_dict(),
            "mixer": self.mixer.state_dict(),
            "target_mixer": self.target_mixer.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
        }
        if self.averaged:
            data.update(average_agents=self.average_agents.state_dict(), averaged=self.averaged)
        return data

    def load_state_dict(self, data: dict) -> None:
        self.agents.load_state_dict(data["agents"])
        self.target_agents.load_state_dict(data["target_agents"])
        self.mixer.load_state_dict(data["mixer"])
        self.target_mixer.load_state_dict(data["target_mixer"])
        if "average_agents" in data:
            self.average_agents.load_state_dict(data["average_agents"])
            self.averaged = int(data["averaged"])
        self.optimizer.load_state_dict(data["optimizer"])
        self.updates = int(data["updates"])

    def train_step(self, batch: EpisodeBatch) -> dict[str, float]:
        loss, info = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, self.config.grad_clip)
        self.optimizer.step()
        self.updates += 1
        return {"loss": float(loss.detach()), "grad_norm": float(grad_norm), **info}


def _lerp(average: nn.Module, online: nn.Module, tau: float) -> None:
    """average <- (1 - tau) average + tau online, parameter by parameter (1 = a copy)."""
    for p, q in zip(online.parameters(), average.parameters(), strict=True):
        q.lerp_(p, tau)


def build_agents(inputs: AgentInputs, layout: ActionLayout, config: LearnerConfig) -> nn.ModuleDict:
    """One Q-network per agent type present in the scheme (TC has no GU agents), sized for
    the agents' inputs: the paper's FC agent or the entity agent (`LearnerConfig.agent`)."""
    counts = {"uav": layout.num_uav_actions, "user": layout.num_user_actions}
    kinds = ("uav", "user") if layout.user_agents else ("uav",)
    if config.agent == "fc":
        nets = {k: AgentQNetwork(inputs.layouts[k].dim, counts[k], config.hidden) for k in kinds}
        return nn.ModuleDict(nets)
    nets = {}
    for k in kinds:
        # A GU's actions per UAV: its power levels (TAPC) or one (FDMA-TAC); TPC names none.
        levels = 0
        if k == "user" and config.gu_head == "per_uav":
            levels = counts[k] // (inputs.scenario.num_uavs + 1)
        # One move's length in the input's units of relative position (`marl.inputs`).
        reach = 0.0
        if k == "uav" and config.uav_head == "toward":
            s = inputs.scenario
            reach = s.step_length / s.area * (inputs.relative or 1.0)
        nets[k] = EntityQNetwork(
            inputs.layouts[k], k, counts[k], config.hidden, config.token_relations, levels, reach
        )
    return nn.ModuleDict(nets)
