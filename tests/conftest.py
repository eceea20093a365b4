import subprocess
import sys
from pathlib import Path

import pytest

from env import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))


@pytest.fixture(scope="session")
def paper():
    return load_scenario(ROOT / "scenarios" / "paper.yaml")


@pytest.fixture(scope="session")
def tiny():
    return load_scenario(ROOT / "scenarios" / "tiny.yaml")


def run_module(module: str, *args) -> subprocess.CompletedProcess:
    """Run `python -m module args...` from the repository root, as a user would."""
    command = [sys.executable, "-m", module, *map(str, args)]
    return subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
