"""Decision latency: how long one agent's decision and one team slot take, batch 1, one CPU
thread, with the torch networks and with the numpy executor a deployed agent runs
(`marl.deploy`)."""

from __future__ import annotations

import statistics
import time

import torch

from env import Scenario
from marl.deploy import NumpyAgent, NumpyEnsemble
from marl.execution import Policy
from marl.inputs import AgentInputs
from marl.policy import members_of


def _median_us(step, repeats: int) -> float:
    for _ in range(20):
        step()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6


def decision_latency(policy: Policy, scenario: Scenario, repeats: int = 300) -> dict[str, float]:
    """Median microseconds of one agent's decision (batch 1, one CPU thread) and of a whole
    team's slot (every agent's decision, one after another), for the torch networks and for
    the numpy executor a deployed agent would run (`marl.deploy`), on inputs already built."""
    env = policy.make_env(scenario, 1)
    out = env.reset(seed=0)
    inputs = AgentInputs(env, policy.team.inputs)
    obs, _ = inputs.observe(out)
    # An ensemble's agent runs every member's network (`marl.ensemble`).
    team, kinds = policy.team, policy.team.kinds
    members, reads = members_of(team)
    deployed = {
        k: NumpyAgent(members[0][k])
        if len(members) == 1
        else NumpyEnsemble([m[k] for m in members], [r[k] for r in reads])
        for k in kinds
    }
    obs = {k: obs[k][0] for k in kinds}
    obs_np = {k: obs[k].numpy() for k in kinds}
    one = team.initial_state(1, dict.fromkeys(kinds, 1))

    def torch_step(kind: str, i: int):
        return lambda: team.q_step(kind, obs[kind][i : i + 1], one[kind])[0].argmax(-1)

    def numpy_step(kind: str, i: int):
        agent = deployed[kind]
        return lambda: agent.act(obs_np[kind][i], agent.initial_state())

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    result: dict[str, float] = {}
    try:
        with torch.inference_mode():
            for name, make in (("torch", torch_step), ("numpy", numpy_step)):
                per_agent = {k: _median_us(make(k, 0), repeats) for k in kinds}
                steps = [make(k, i) for k in kinds for i in range(obs[k].shape[0])]
                slot = _median_us(lambda steps=steps: [f() for f in steps], max(repeats // 5, 20))
                prefix = "" if name == "torch" else "numpy_"
                result.update({f"{prefix}{k}_agent_us": v for k, v in per_agent.items()})
                result[f"{prefix}agent_us"] = max(per_agent.values())
                result[f"{prefix}team_slot_us"] = slot
    finally:
        torch.set_num_threads(threads)
    return result
