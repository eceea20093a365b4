"""Environment throughput: slots per second of `UplinkEnv` against per-episode Python loops.

Prints one JSON object; every figure includes observations and state. Two loops are measured
in the same run: `per_episode_loop` steps one episode at a time through the same physics
functions (the env at B = 1), and `pure_python_loop` writes the same physics per slot and
agent with lists and `math` (checked to give the env's Gamma_f on the same actions). The
adapters for outside trainers are measured too, with random actions: the PettingZoo adapter
(one episode at a time) and the TorchRL env at B = 64 and 512 (when the `torchrl` extra is
installed).

    python benchmarks/env_throughput.py [--scenario scenarios/paper.yaml] [--compile]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time

import torch

from env import Scenario, UplinkEnv, load_scenario


def python_loop_episode(s: Scenario, uav_start, users, uav_actions, user_actions):
    """One TAPC episode with lists and `math`; returns (Gamma_f in bit, last observations)."""
    u_n, m_n, b = s.num_uavs, s.num_users, s.power_levels
    dirs = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (0.0, 0.0)]
    levels = [s.p_max * k / (b - 1) for k in range(b)]
    q = [list(p) for p in uav_start]
    cum = [0.0] * m_n
    last_a, last_p = [0] * m_n, [0.0] * m_n
    gamma_f = 0.0
    obs = None
    for t in range(s.horizon):
        for i in range(u_n):
            dx, dy = dirs[uav_actions[t][i]]
            q[i][0] = min(max(q[i][0] + dx * s.step_length, 0.0), s.area)
            q[i][1] = min(max(q[i][1] + dy * s.step_length, 0.0), s.area)
        gain = [
            [s.rho0 / (s.height**2 + (q[i][0] - w[0]) ** 2 + (q[i][1] - w[1]) ** 2) for w in users]
            for i in range(u_n)
        ]
        assoc = [a // b for a in user_actions[t]]
        power = [levels[a % b] for a in user_actions[t]]
        served = [-1] * u_n
        for i in range(u_n):
            best = -1.0
            for m in range(m_n):
                if assoc[m] == i + 1 and power[m] > 0 and gain[i][m] > best:
                    best, served[i] = gain[i][m], m
        rates = [0.0] * m_n
        for i in range(u_n):
            m = served[i]
            if m < 0:
                continue
            interference = sum(
                power[served[j]] * gain[i][served[j]]
                for j in range(u_n)
                if j != i and served[j] >= 0
            )
            sinr = power[m] * gain[i][m] / (s.noise_power + interference)
            rates[m] = s.bandwidth * math.log2(1.0 + sinr)
        for m in range(m_n):
            cum[m] += rates[m] * s.slot
        avg = [c / (t + 1) for c in cum]
        total, squares = sum(avg), sum(a * a for a in avg)
        eta = total * total / (m_n * squares) if squares > 0 else 0.0
        gamma_f += eta * sum(rates) * s.slot
        last_a, last_p = assoc, power
        # Observations and state, as the env builds them.
        r2 = s.sense_range**2
        obs = []
        for i in range(u_n):
            o = [q[i][0] / s.area, q[i][1] / s.area]
            for j in range(u_n):
                if j != i:
                    dx, dy = q[j][0] - q[i][0], q[j][1] - q[i][1]
                    v = 1.0 if dx * dx + dy * dy <= r2 else 0.0
                    o += [v, v * dx / s.area, v * dy / s.area]
            for m, w in enumerate(users):
                dx, dy = w[0] - q[i][0], w[1] - q[i][1]
                v = 1.0 if dx * dx + dy * dy <= r2 else 0.0
                o += [v, v * dx / s.area, v * dy / s.area]
                o += [v * avg[m] / s.throughput_norm, v * last_p[m] / s.p_max]
            obs.append(o)
        for m, w in enumerate(users):
            o = [w[0] / s.area, w[1] / s.area] + [float(k == last_a[m]) for k in range(u_n + 1)]
            o.append(last_p[m] / s.p_max)
            for i in range(u_n):
                dx, dy = q[i][0] - w[0], q[i][1] - w[1]
                v = 1.0 if dx * dx + dy * dy <= r2 else 0.0
                o += [v, v * dx / s.area, v * dy / s.area]
            obs.append(o)
        state = [c / s.area for p in q for c in p] + [c / s.area for w in users for c in w]
        state += [float(k == a) for a in last_a for k in range(u_n + 1)]
        state += [p / s.p_max for p in last_p] + [a / s.throughput_norm for a in avg]
        obs.append(state)
    return gamma_f, obs


def batched_slots_per_second(s: Scenario, num_envs: int, compile: bool, repeats: int) -> float:
    env = UplinkEnv(s, num_envs=num_envs, compile=compile)
    gen = torch.Generator().manual_seed(0)
    uav = torch.randint(4, (s.horizon, num_envs, s.num_uavs), generator=gen)
    user = torch.randint(
        env.layout.num_user_actions, (s.horizon, num_envs, s.num_users), generator=gen
    )
    env.reset(seed=0)
    env.step(uav[0], user[0])  # warm-up (and compile)
    best = math.inf
    for r in range(repeats):
        env.reset(seed=r)
        start = time.perf_counter()
        for t in range(s.horizon):
            env.step(uav[t], user[t])
        best = min(best, time.perf_counter() - start)
    return num_envs * s.horizon / best


def adapters_slots_per_second(s: Scenario, episodes: int = 2) -> dict[str, float]:
    """Slots per second through the outside trainers' adapters, random actions included."""
    from env.pettingzoo_env import parallel_env

    zoo = parallel_env(s, "tapc")
    spaces = {a: zoo.action_space(a) for a in zoo.possible_agents}
    start = time.perf_counter()
    for e in range(episodes):
        zoo.reset(seed=e)
        while zoo.agents:
            zoo.step({a: spaces[a].sample() for a in zoo.agents})
    out = {"pettingzoo_one_episode": episodes * s.horizon / (time.perf_counter() - start)}
    try:
        from env.torchrl_env import UplinkTorchRLEnv
    except ImportError:
        return out
    for b in (64, 512):
        env = UplinkTorchRLEnv(s, num_envs=b)
        env.rollout(2, break_when_any_done=False)  # warm-up
        start = time.perf_counter()
        env.rollout(s.horizon, break_when_any_done=False)
        out[f"torchrl_B={b}"] = b * s.horizon / (time.perf_counter() - start)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--compile", action="store_true", help="also measure compile=True")
    parser.add_argument("--loop-episodes", type=int, default=4)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    s = load_scenario(args.scenario)

    # The loop, on the same actions as a float64 env, which checks they compute one model.
    env = UplinkEnv(s, num_envs=args.loop_episodes, dtype=torch.float64)
    gen = torch.Generator().manual_seed(1)
    uav = torch.randint(4, (s.horizon, args.loop_episodes, s.num_uavs), generator=gen)
    user = torch.randint(
        env.layout.num_user_actions, (s.horizon, args.loop_episodes, s.num_users), generator=gen
    )
    env.reset(seed=1)
    for t in range(s.horizon):
        env.step(uav[t], user[t])
    start = time.perf_counter()
    loop_values = []
    for b in range(args.loop_episodes):
        value, _ = python_loop_episode(
            s,
            env.uav_start[b].tolist(),
            env.user_xy[b].tolist(),
            uav[:, b].tolist(),
            user[:, b].tolist(),
        )
        loop_values.append(value)
    loop_rate = args.loop_episodes * s.horizon / (time.perf_counter() - start)
    agree = all(
        math.isclose(v, float(env.fairness_weighted[b]), rel_tol=1e-9)
        for b, v in enumerate(loop_values)
    )

    result: dict = {
        "scenario": args.scenario,
        "scheme": "tapc",
        "threads": torch.get_num_threads(),
        "machine": platform.processor() or platform.machine(),
        "pure_python_loop_slots_per_s": round(loop_rate),
        "pure_python_loop_matches_env": agree,
        "batched": {},
    }
    modes = [False, True] if args.compile else [False]
    for compile in modes:
        key = "compiled" if compile else "eager"
        figures = {}
        for b in (1, 64, 1024):
            figures[b] = batched_slots_per_second(s, b, compile, repeats=3)
        result["batched"][key] = {
            f"B={b}": {
                "slots_per_s": round(rate),
                "x_per_episode_loop": round(rate / figures[1], 1),
                "x_pure_python_loop": round(rate / loop_rate, 1),
            }
            for b, rate in figures.items()
        }
    adapters = adapters_slots_per_second(s)
    zoo = adapters["pettingzoo_one_episode"]
    result["adapters"] = {
        k: {"slots_per_s": round(v), "x_pettingzoo": round(v / zoo, 1)} for k, v in adapters.items()
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
