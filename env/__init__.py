"""The paper's system model (docs/model.md): scenario, layouts, physics, the batched env and
its observation layout, plans and the one evaluator. It knows no policy.

Names are imported on first use (PEP 562), so a command line's --help does not load torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Split": "env.layouts",
    "draw_layout": "env.layouts",
    "sample_layouts": "env.layouts",
    "ObsLayout": "env.observations",
    "Metrics": "env.plan",
    "Plan": "env.plan",
    "PlanError": "env.plan",
    "evaluate_plan": "env.plan",
    "load_plan": "env.plan",
    "Scenario": "env.scenario",
    "ScenarioError": "env.scenario",
    "load_scenario": "env.scenario",
    "Scheme": "env.schemes",
    "action_layout": "env.schemes",
    "EnvStep": "env.uplink_env",
    "UplinkEnv": "env.uplink_env",
    "physics": "env.physics",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'env' has no attribute {name!r}")
    module = importlib.import_module(_EXPORTS[name])
    value = module if name == "physics" else getattr(module, name)
    globals()[name] = value
    return value
