"""The one layout sampler: where the UAVs start and where the GUs stand, for every consumer.

A layout seed names one layout. The env (training and evaluation), the solver, the reference
plans, the evaluators and the comparison all draw layouts here, so "seed 1000" is the same
layout everywhere. UAV starts and GU positions are uniform in the area (Section 6.1); UAV
starts are redrawn until every pair is at least `min_distance` apart (eq. (2) at slot 0).
Explicit `uav_start` / `user_positions` of the scenario win over the draw.

Layouts come in three disjoint streams (`Split`):
- `eval`: the seeds a user names (`--seed`, `--seeds`, `Scenario.seed`): `default_rng(seed)`;
- `train`: the layouts training episodes are played on;
- `validation`: the layouts training scores its snapshots on.
Each stream seeds numpy's `SeedSequence` with the seed and, for `train` and `validation`, a
spawn key of its own. Seeds are below 2^63 (at most two 32-bit words), which a spawn key pads
to four words and then extends, so no seed of one stream gives the entropy of another: the
training layouts never include an evaluation layout, by construction.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

import numpy as np

from env.scenario import Scenario, ScenarioError, closest_pair

MAX_SEED = 2**63 - 1
# Redraws of the UAV starts before a layout is declared infeasible (the chance that U uniform
# points have a pair closer than l_min is tiny at every sensible density; at a density where
# 1000 draws all fail, the scenario asks for the impossible).
MAX_REDRAWS = 1000


class Split(str, enum.Enum):
    """The disjoint streams of layout seeds."""

    EVAL = "eval"
    TRAIN = "train"
    VALIDATION = "validation"


_SPAWN_KEYS = {Split.EVAL: (), Split.TRAIN: (1,), Split.VALIDATION: (2,)}


def layout_rng(seed: int, split: Split | str = Split.EVAL) -> np.random.Generator:
    """The generator of layout `seed` in stream `split` (`eval` = `default_rng(seed)`)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed: expected an integer, got {seed!r}")
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed: must be in [0, 2^63 - 1], got {seed}")
    sequence = np.random.SeedSequence(int(seed), spawn_key=_SPAWN_KEYS[Split(split)])
    return np.random.default_rng(sequence)


def draw_layout(
    scenario: Scenario, seed: int, split: Split | str = Split.EVAL
) -> tuple[np.ndarray, np.ndarray]:
    """UAV starts [U,2] and GU positions [M,2] (m) of layout `seed` of `scenario`."""
    s = scenario
    rng = layout_rng(seed, split)
    uav = rng.uniform(0.0, s.area, (s.num_uavs, 2))
    redraws = 0
    while s.uav_start is None and closest_pair(uav) < s.min_distance:
        redraws += 1
        if redraws > MAX_REDRAWS:
            raise ScenarioError(
                f"no layout of {s.num_uavs} UAVs at least min_distance = {s.min_distance:g} m "
                f"apart in area = {s.area:g} m found in {MAX_REDRAWS} draws; lower num_uavs or "
                "min_distance, or enlarge the area"
            )
        uav = rng.uniform(0.0, s.area, (s.num_uavs, 2))
    users = rng.uniform(0.0, s.area, (s.num_users, 2))
    if s.uav_start is not None:
        uav = np.asarray(s.uav_start, dtype=float)
    if s.user_positions is not None:
        users = np.asarray(s.user_positions, dtype=float)
    return uav, users


def sample_layouts(
    scenario: Scenario, seeds: Sequence[int], split: Split | str = Split.EVAL
) -> tuple[np.ndarray, np.ndarray]:
    """The layouts of `seeds`: UAV starts [N,U,2] and GU positions [N,M,2] (m)."""
    if len(seeds) == 0:
        raise ValueError("seeds: expected at least one layout seed")
    drawn = [draw_layout(scenario, seed, split) for seed in seeds]
    return np.stack([d[0] for d in drawn]), np.stack([d[1] for d in drawn])
