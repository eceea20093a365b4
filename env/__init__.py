"""The paper's system model (docs/model.md): scenario, layouts, physics, the batched env and
its observation layout, plans and the one evaluator. It knows no policy."""

from env.layouts import Split, draw_layout, sample_layouts
from env.observations import ObsLayout
from env.plan import Metrics, Plan, PlanError, evaluate_plan, load_plan
from env.scenario import Scenario, ScenarioError, load_scenario
from env.schemes import Scheme, action_layout
from env.uplink_env import EnvStep, UplinkEnv

__all__ = [
    "EnvStep",
    "Metrics",
    "ObsLayout",
    "Plan",
    "PlanError",
    "Scenario",
    "ScenarioError",
    "Scheme",
    "Split",
    "UplinkEnv",
    "action_layout",
    "draw_layout",
    "evaluate_plan",
    "load_plan",
    "load_scenario",
    "sample_layouts",
]
