"""A centralized method of one's own that writes plans: each UAV flies to the centre of a
k-means cluster of GUs and serves its cluster's GUs in turn (round robin, Pmax). Score it
against BCD/SCA on the same layouts:

    python examples/my_optimizer.py --seeds 0-9 --out plans/mine
    ./run.sh main --plans mine=plans/mine
    python -m env.evaluate --scenario scenarios/paper.yaml --plans plans/mine
"""

import argparse

import numpy as np

from cli import parse_seeds
from env import Plan, load_scenario
from policies.reference import centre_trajectory, cluster_users


def round_robin_plan(scenario) -> Plan:
    """UAVs hover at their cluster's centre; UAV u serves its GUs one slot each, in turn."""
    uav_start, users = scenario.layout()
    owner = cluster_users(scenario, uav_start, users)
    uav_xy = centre_trajectory(scenario, uav_start, users, owner)
    t, m = scenario.horizon, len(users)
    association, power = np.zeros((t, m), int), np.zeros((t, m))
    for u in range(len(uav_start)):
        mine = np.flatnonzero(owner == u)
        if len(mine):
            turn = mine[np.arange(t) % len(mine)]
            association[np.arange(t), turn] = u + 1
            power[np.arange(t), turn] = scenario.p_max
    return Plan(uav_start, users, uav_xy, association, power)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--seeds", default="0-9")
    parser.add_argument("--out", default="plans/mine")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    for seed in parse_seeds(args.seeds):
        round_robin_plan(scenario.replace(seed=seed)).save(f"{args.out}/plan_seed{seed}.npz")


if __name__ == "__main__":
    main()
