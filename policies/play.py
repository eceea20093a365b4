"""Playing a distributed policy (`policies.interface`) on evaluation layouts, and timing it.

Each agent gets its own row of the batched env's output, as numpy, and answers with one
action; the episode is recorded as a plan and scored by `env.evaluate_plan`, like every other
method. `decision_latency` times every policy one way: each `act` call alone, batch 1, one
CPU thread, whatever the agent does to build its inputs included.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence

import numpy as np
import torch

from env.plan import Metrics, Plan, evaluate_plan
from env.scenario import Scenario
from env.uplink_env import EnvStep, UplinkEnv
from policies.interface import DistributedPolicy, PolicyError, own_view


def policy_env(policy: DistributedPolicy, scenario: Scenario, num_envs: int) -> UplinkEnv:
    """The env `policy` plays `scenario` in: its agents observe with the policy's sensing range
    (`sense_range`, e.g. full sensing; None: the scenario's); physics and scoring stay the
    scenario's."""
    sense = getattr(policy, "sense_range", None)
    sensing = scenario if sense is None else scenario.replace(sense_range=float(sense))
    return UplinkEnv(sensing, num_envs=num_envs, scheme=policy.scheme)


def _views(env: UplinkEnv, out: EnvStep) -> dict[str, tuple]:
    """Per agent kind: (obs [B, N, D] float32, avail [B, N, A] bool, own [B, N, 2] or None)."""
    views = {"uav": (out.uav_obs.numpy(), (out.uav_avail > 0).numpy(), None)}
    if env.num_user_agents:
        average = out.state[:, env.obs_layout.state["average"]].numpy()
        own = own_view(average, out.info["rates"].numpy())
        views["user"] = (out.user_obs.numpy(), (out.user_avail > 0).numpy(), own)
    return views


def _checked(name: str, kind: str, index: int, t: int, action, avail: np.ndarray) -> int:
    """The action as an int, or a PolicyError naming the policy, the agent and the problem."""
    who = f"policy {name}: {kind} {index} at slot {t}"
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action[()]
    if isinstance(action, bool | np.bool_) or not isinstance(action, int | np.integer):
        raise PolicyError(f"{who} returned {action!r} ({type(action).__name__}); expected an int")
    if not 0 <= action < len(avail):
        raise PolicyError(f"{who} returned action {action}; allowed: 0..{len(avail) - 1}")
    if not avail[action]:
        raise PolicyError(f"{who} returned action {action}, which is not available")
    return int(action)


def run_policy(
    policy: DistributedPolicy,
    env: UplinkEnv,
    seeds: Sequence[int],
    name: str = "policy",
    times: dict[str, list] | None = None,
) -> None:
    """One episode of `env` (built with len(seeds) envs) on each seed's layout (eval stream),
    every agent acting alone; with `times`, each act's seconds go to times[kind] and each
    slot's sum over one episode's agents to times["slot"]."""
    counts = {"uav": env.num_uavs, "user": env.num_user_agents}
    kinds = [k for k in counts if counts[k]]
    try:
        agents = [{k: [policy.agent(k, i) for i in range(counts[k])] for k in kinds} for _ in seeds]
        for team in agents:
            for k in kinds:
                for agent in team[k]:
                    agent.reset()
    except Exception as exc:
        raise PolicyError(f"policy {name}: making or resetting its agents raised {exc!r}") from None
    out = env.reset(seed=list(seeds), split="eval")
    clock = time.perf_counter
    for t in range(env.scenario.horizon):
        views = _views(env, out)
        actions = {k: np.zeros((len(seeds), counts[k]), np.int64) for k in kinds}
        for b, team in enumerate(agents):
            slot = 0.0
            for k in kinds:
                obs, avail, own = views[k]
                for i, agent in enumerate(team[k]):
                    mine = None if own is None else own[b, i]
                    start = clock()
                    try:
                        action = agent.act(obs[b, i], avail[b, i], mine)
                    except PolicyError:
                        raise
                    except Exception as exc:
                        raise PolicyError(
                            f"policy {name}: {k} {i}.act raised {exc!r} at slot {t}"
                        ) from None
                    spent = clock() - start
                    actions[k][b, i] = _checked(name, k, i, t, action, avail[b, i])
                    if times is not None:
                        times[k].append(spent)
                        slot += spent
            if times is not None:
                times["slot"].append(slot)
        user = torch.from_numpy(actions["user"]) if "user" in actions else None
        out = env.step(torch.from_numpy(actions["uav"]), user)


def play_policy(
    policy: DistributedPolicy, scenario: Scenario, seeds: Sequence[int], name: str = "policy"
) -> list[tuple[Scenario, Plan, Metrics]]:
    """`policy` on the layouts of `seeds`; each (seed's scenario, plan, metrics), the plan
    scored against the seed's scenario."""
    env = policy_env(policy, scenario, len(seeds))
    run_policy(policy, env, seeds, name)
    out = []
    for b, seed in enumerate(seeds):
        sc = scenario.replace(seed=seed)
        plan = env.plan(b)
        out.append((sc, plan, evaluate_plan(sc, plan)))
    return out


def decision_latency(
    policy: DistributedPolicy,
    scenario: Scenario,
    episodes: int = 2,
    seed: int = 0,
    name: str = "policy",
) -> dict[str, float]:
    """Median microseconds of one agent's decision per kind (`uav_agent_us`, `user_agent_us`),
    of the slower kind's (`agent_us`) and of a team slot (every agent's decision one after
    another, `team_slot_us`), over `episodes` whole episodes played one at a time (batch 1)
    on one CPU thread, each `act` timed alone."""
    env = policy_env(policy, scenario, 1)
    times: dict[str, list] = {"uav": [], "user": [], "slot": []}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for e in range(episodes):
            run_policy(policy, env, [seed + e], name, times)
    finally:
        torch.set_num_threads(threads)
    out = {f"{k}_agent_us": statistics.median(times[k]) * 1e6 for k in ("uav", "user") if times[k]}
    out["agent_us"] = max(out.values())
    out["team_slot_us"] = statistics.median(times["slot"]) * 1e6
    return out
