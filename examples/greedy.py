"""A distributed policy of one's own, in 40 lines: each UAV heads for its nearest GU in sight,
each GU asks its nearest UAV in sight at full power (TAPC). Score it against the optimizer:

    ./run.sh main --policy greedy=examples/greedy.py:make
    python -m marl.evaluate --policy examples/greedy.py:make --episodes 100
"""

import numpy as np

from env import ObsLayout


class Uav:
    def __init__(self, layout):
        self.lay = layout.uav

    def reset(self):
        pass

    def act(self, obs, avail, own):
        seen = obs[self.lay["gu_visible"]] > 0
        if not seen.any():
            return 0  # no GU in sight: fly +x (a move at the edge stops there)
        dx, dy = obs[self.lay["gu_dx"]], obs[self.lay["gu_dy"]]
        near = np.where(seen, dx**2 + dy**2, np.inf).argmin()
        if abs(dx[near]) >= abs(dy[near]):  # directions: 0 +x, 1 +y, 2 -x, 3 -y
            return 0 if dx[near] >= 0 else 2
        return 1 if dy[near] >= 0 else 3


class User:
    def __init__(self, layout, levels):
        self.lay, self.levels = layout.user, levels

    def reset(self):
        pass

    def act(self, obs, avail, own):
        seen = obs[self.lay["uav_visible"]] > 0
        sq = obs[self.lay["uav_dx"]] ** 2 + obs[self.lay["uav_dy"]] ** 2
        uav = np.where(seen, sq, np.inf).argmin() + 1 if seen.any() else 0  # 0 = none
        return int(uav * self.levels + self.levels - 1)  # TAPC: index = a b + level


class Greedy:
    scheme = "tapc"

    def __init__(self, scenario):
        self.layout, self.levels = ObsLayout.of(scenario), scenario.power_levels

    def agent(self, kind, index):
        return Uav(self.layout) if kind == "uav" else User(self.layout, self.levels)


def make(scenario):
    return Greedy(scenario)
