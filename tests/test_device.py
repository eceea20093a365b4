"""`--device`: a training's tensors are made on the configured device, never on the CPU by
default. Without a GPU the device is spelt `cpu:0`, which a call can tell from the CPU default
(`torch.device("cpu:0") != torch.device("cpu")`) while its tensors run on the CPU: every
tensor the project's code creates during a run (networks, buffer, collection, updates,
evaluation) must be asked for on that device or on one taken from a tensor."""

from __future__ import annotations

import traceback
from pathlib import Path

import torch
from torch.overrides import TorchFunctionMode

from marl.checkpoint import load_checkpoint, save_checkpoint
from marl.trainer import Trainer

from .conftest import small_config

ROOT = Path(__file__).resolve().parents[1]
FACTORIES = {
    torch.zeros, torch.ones, torch.full, torch.empty, torch.arange, torch.rand, torch.randn,
    torch.randint, torch.randperm, torch.tensor, torch.as_tensor, torch.eye, torch.linspace,
}  # fmt: skip


class FactoryAudit(TorchFunctionMode):
    """Records each tensor factory call the project makes (directly, or through a torch.nn
    module it builds) whose device is missing or a string other than `device`."""

    def __init__(self, device: str) -> None:
        super().__init__()
        self.device, self.fallbacks = torch.device(device), {}

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in FACTORIES and not self._on_device(kwargs.get("device")):
            where = self._caller()
            if where:
                self.fallbacks.setdefault(where, f"{func.__name__}(device={kwargs.get('device')})")
        return func(*args, **kwargs)

    def _on_device(self, given) -> bool:
        if given is None:
            return False
        # A device read from a tensor is normalized ("cpu" for a tensor made on "cpu:0").
        taken = isinstance(given, torch.device) and given.type == self.device.type
        return taken or torch.device(given) == self.device

    @staticmethod
    def _caller() -> str | None:
        """The project line behind the call: the caller itself, or the line that built the
        torch.nn module whose parameters are allocated (torch's own internals, e.g. the
        optimizer's CPU step counter, are torch's choice)."""
        through_module = False
        for frame in reversed(traceback.extract_stack()):
            if frame.name in ("_caller", "__torch_function__"):
                continue  # the audit's own frames
            path = Path(frame.filename).resolve()
            if "torch" in path.parts:
                through_module |= "nn" in path.parts and "modules" in path.parts
                if not through_module:
                    return None
                continue
            if path.is_relative_to(ROOT) and ".venv" not in path.parts:
                return f"{path.relative_to(ROOT)}:{frame.lineno}"
            return None
        return None


def audited_run(config) -> dict[str, str]:
    audit = FactoryAudit(config.run.device)
    with audit:
        Trainer(config, overwrite=True).run()
    return audit.fallbacks


def test_a_training_makes_every_tensor_on_its_device(tmp_path):
    for name, settings in {
        "fc": {"agent": "fc"},
        "entity": {"agent": "entity"},
        "maddpg": {"algo": "maddpg"},
        "averaged": {"average_from_slots": 80, "chunk_slots": 8, "burn_in_slots": 2},
    }.items():
        config = small_config(tmp_path / name, device="cpu:0", episodes=12, **settings)
        assert audited_run(config) == {}, name


def test_the_audit_finds_a_tensor_made_on_the_default_device(tmp_path, monkeypatch):
    # The check itself: a hidden state made without a device is named by its line.
    from marl import networks

    def initial_state(self, batch, device=None):
        return torch.zeros(1, batch, self.hidden)

    monkeypatch.setattr(networks.AgentQNetwork, "initial_state", initial_state)
    found = audited_run(small_config(tmp_path, device="cpu:0", episodes=4))
    line = initial_state.__code__.co_firstlineno + 1
    assert found == {f"tests/test_device.py:{line}": "zeros(device=None)"}


def test_a_run_resumes_on_another_kind_of_device(tmp_path):
    # Each kind of device has its own generator: a resume elsewhere reseeds it and goes on.
    config = small_config(tmp_path, episodes=8)
    Trainer(config).run()
    path = Path(config.run.run_dir) / "checkpoint.pt"
    data = load_checkpoint(path)
    data["config"]["run"]["device"] = "cuda"
    save_checkpoint(path, data)
    resumed = small_config(tmp_path, episodes=12)
    summary = Trainer(resumed, resume=True).run()
    assert summary["episodes"] >= 12
