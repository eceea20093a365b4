"""Which side of one slot's bound is loose: the interference-aware slot bound
(`solvers.bound.interference_slot_bound`, every slot once the UAVs can reach every GU) beside
the best slot found that a plan can fly there: a UAV right above each served GU, powers on a
ladder, the served set grown greedily and then improved by swaps (a lower bound on the slot's
optimum, so the two bracket it). Where they are far apart the bound, not the plans, holds most
of a certified gap. Prints one JSON object.

    python benchmarks/slot_sides.py [--scenarios scenarios/u8m16.yaml ...]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from env import Scenario, load_scenario
from solvers.bound import _hover_values, _snr_gain, interference_slot_bound
from solvers.fairness_bound import HOVER_LEVELS

PASSES = 3  # rounds of coordinate ascent over each GU's power


def best_powers(own: float, cross: np.ndarray, served: list[int]) -> float:
    """The sum rate (bit/s/Hz) of coordinate ascent over `HOVER_LEVELS` from full power, a UAV
    right above each served GU (`solvers.bound._hover_values`, every level of one GU at once)."""
    k, levels = len(served), np.array(HOVER_LEVELS)
    own_s, cross_s = np.full((1, k), own), cross[np.ix_(served, served)][None]
    weight, one_set = np.ones((1, k)), np.zeros(len(levels), np.int64)
    power = np.ones(k)
    for _ in range(PASSES):
        for i in range(k):
            trials = np.tile(power, (len(levels), 1))
            trials[:, i] = levels
            power = trials[_hover_values(own_s, cross_s, weight, one_set, trials).argmax()]
    return float(_hover_values(own_s, cross_s, weight, one_set[:1], power[None])[0])


def best_hover_slot(scenario: Scenario) -> tuple[float, list[int]]:
    """The best hovering slot found (bit/s/Hz, its served GUs): GUs added one at a time while
    the sum rate grows (up to one per UAV), then single swaps until none helps."""
    _, users = scenario.layout()
    pair = np.linalg.norm(users[:, None, :] - users[None, :, :], axis=-1)
    own, cross = float(_snr_gain(scenario, 0.0)), _snr_gain(scenario, pair)
    np.fill_diagonal(cross, 0.0)
    everyone = range(scenario.num_users)
    served: list[int] = []
    value = 0.0
    while len(served) < scenario.num_uavs:
        grown = max((best_powers(own, cross, served + [m]), m) for m in everyone if m not in served)
        if grown[0] <= value:
            break
        value, served = grown[0], served + [grown[1]]
    improved = True
    while improved:
        improved = False
        for i in range(len(served)):
            for m in everyone:
                if m in served:
                    continue
                trial = served[:i] + [m] + served[i + 1 :]
                found = best_powers(own, cross, trial)
                if found > value * (1.0 + 1e-9):
                    value, served, improved = found, trial, True
    return value, sorted(served)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenarios",
        nargs="+",
        default=["scenarios/paper.yaml", "scenarios/u8m16.yaml", "scenarios/u6m20.yaml"],
    )
    args = parser.parse_args()
    rows = []
    for path in args.scenarios:
        scenario = load_scenario(path)
        unit = scenario.bandwidth / 1e6
        start = time.perf_counter()
        found = interference_slot_bound(scenario)
        bound_s = time.perf_counter() - start
        hover, served = best_hover_slot(scenario)
        row = {"scenario": path, "seed": scenario.seed, "bound_s": round(bound_s, 1)}
        row |= {"hover_slot_mbps": round(hover * unit, 1), "hover_served": served}
        if found is not None:
            bound = found[0] / 1e6
            row |= {"slot_bound_mbps": round(bound, 1), "sets_of": found[1]}
            row["bound_over_hover"] = round(bound / (hover * unit), 3)
        rows.append(row)
    print(json.dumps({"rows": rows}, indent=2))


if __name__ == "__main__":
    main()
