"""The one interface through which any distributed policy is played and timed: the local rule,
every kind of checkpoint (`marl.onboard`), or a user's own (docs/usage.md).

A *policy* says which scheme it plays (`scheme`), optionally the sensing range its agents
observe with (`sense_range`, None = the scenario's), and makes one agent at a time:
`agent(kind, index)` with kind "uav" (index 0..U-1) or "user" (index 0..M-1; GUs are agents
under every scheme but TC). An *agent* acts from what it has on board only:

    agent.reset()                       # a new episode
    action = agent.act(obs, avail, own) # each slot: numpy in, an int out

`obs` is the agent's own observation (float32, docs/model.md "Observations", segments named by
`env.ObsLayout`), `avail` its available actions (bool, all of them in this system), `own` what
it knows of itself that its observation does not say (`own_view`): a GU's average throughput
and whether it was served in the last slot; None for a UAV. A *factory* `make(scenario) ->
policy` is what `--policy MODULE:FACTORY` names; every episode gets agents of their own.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from env.scenario import Scenario

KINDS = ("uav", "user")
# The `own` vector of a GU: its average throughput (normalized as the UAVs' observations
# give it, docs/model.md) and 1.0 if it was served in the last slot (0 after reset).
OWN_SEGMENTS = ("own_average", "own_served")


class PolicyError(ValueError):
    """A policy that cannot be loaded or that breaks the interface; the message names it."""


@runtime_checkable
class Agent(Protocol):
    """One UAV or GU on board."""

    def reset(self) -> None:
        """Forget the last episode."""
        ...

    def act(self, obs: np.ndarray, avail: np.ndarray, own: np.ndarray | None) -> int:
        """The action index for this slot, from this agent's own view only."""
        ...


@runtime_checkable
class DistributedPolicy(Protocol):
    """A team of agents that each decide alone."""

    scheme: str

    def agent(self, kind: str, index: int) -> Agent: ...


def own_view(average: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """Each GU's `own` vector [..., M, 2] from its normalized average throughput [..., M] and
    its rate of the last slot [..., M] (bit/s)."""
    return np.stack([average, (rates > 0).astype(average.dtype)], -1)


def load_factory(target: str):
    """The factory `MODULE:FACTORY` names: MODULE is an importable module (`examples.greedy`)
    or a .py file (`examples/greedy.py`)."""
    module_name, sep, attr = target.rpartition(":")
    if not sep or not module_name or not attr:
        raise PolicyError(
            f"{target!r}: expected MODULE:FACTORY (e.g. examples/greedy.py:make), a checkpoint "
            ".pt or 'rule'"
        )
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.is_file():
            raise PolicyError(f"{target!r}: no file {module_name}")
        name = f"_user_policy_{abs(hash(path.resolve()))}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[name]
            raise PolicyError(f"{target!r}: {module_name} fails to import: {exc!r}") from None
    else:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            raise PolicyError(f"{target!r}: no module {exc.name!r}") from None
        except Exception as exc:
            raise PolicyError(f"{target!r}: {module_name} fails to import: {exc!r}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise PolicyError(f"{target!r}: {module_name} has no callable {attr!r}")
    return factory


def make_policy(name: str, factory, scenario: Scenario) -> DistributedPolicy:
    """`factory(scenario)`, checked to have the interface: a `scheme` the env knows and an
    `agent(kind, index)` method."""
    from env.schemes import Scheme

    try:
        policy = factory(scenario)
    except Exception as exc:
        raise PolicyError(f"policy {name}: its factory failed: {exc!r}") from None
    missing = [a for a in ("scheme", "agent") if not hasattr(policy, a)]
    if missing or not callable(policy.agent):
        raise PolicyError(
            f"policy {name}: {type(policy).__name__} lacks {' and '.join(missing) or 'agent()'}; "
            "a policy has `scheme` and `agent(kind, index)` (policies.interface)"
        )
    try:
        Scheme.parse(policy.scheme)
    except ValueError as exc:
        raise PolicyError(f"policy {name}: {exc}") from None
    sense = getattr(policy, "sense_range", None)
    if sense is not None and not (isinstance(sense, int | float) and sense > 0):
        raise PolicyError(f"policy {name}: sense_range must be None or > 0 m, got {sense!r}")
    return policy
