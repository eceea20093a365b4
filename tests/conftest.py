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
