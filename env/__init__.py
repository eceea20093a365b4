"""The paper's system model (SPEC.md): scenario, physics, batched env, plans and evaluator."""

from env.plan import Metrics, Plan, PlanError, evaluate_plan, load_plan
from env.scenario import Scenario, ScenarioError, load_scenario
from env.schemes import Scheme, action_layout
from env.uplink_env import EnvStep, UplinkEnv

__all__ = [
    "EnvStep",
    "Metrics",
    "Plan",
    "PlanError",
    "Scenario",
    "ScenarioError",
    "Scheme",
    "UplinkEnv",
    "action_layout",
    "evaluate_plan",
    "load_plan",
    "load_scenario",
]
