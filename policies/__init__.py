"""Policies that are not learned: the local rule on each agent's own observations and the
reference plans every method is compared with. They know the env's observation layout
(`env.ObsLayout`), never its internals; `marl/` and `solvers/` build on them."""

from policies.local_rule import LocalRule, UavMemory
from policies.reference import hover_at_centres_plan, hover_at_start_plan

__all__ = ["LocalRule", "UavMemory", "hover_at_centres_plan", "hover_at_start_plan"]
