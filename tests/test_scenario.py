"""Scenario loading: every file loads, and each kind of bad input names its problem."""

import numpy as np
import pytest
import torch

from env import Scenario, ScenarioError, UplinkEnv, load_scenario
from env.scenario import from_dict

from .conftest import ROOT, SCENARIOS, run_module


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_every_scenario_file_loads_and_runs(path):
    scenario = load_scenario(path)
    env = UplinkEnv(scenario, num_envs=2)
    out = env.reset(seed=0)
    for _ in range(min(scenario.horizon, 5)):
        uav = torch.zeros(2, scenario.num_uavs, dtype=torch.long)
        user = torch.zeros(2, scenario.num_users, dtype=torch.long)
        out = env.step(uav, user)
    assert torch.isfinite(out.state).all()


def test_paper_yaml_holds_table_2():
    s = load_scenario(ROOT / "scenarios" / "paper.yaml")
    assert s == Scenario()  # the defaults are the paper's
    assert s.power_values.tolist() == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.2])


@pytest.mark.parametrize(
    "data, message",
    [
        ({"num_uav": 3}, "unknown key 'num_uav'; did you mean 'num_uavs'?"),
        ({"num_uavs": 2.5}, "num_uavs: expected an integer, got 2.5"),
        ({"area": "big"}, "area: expected a number, got 'big'"),
        ({"hover_action": 1}, "hover_action: expected true or false"),
        ({"num_users": 0}, "num_users: must be in [1, 256], got 0"),
        ({"power_levels": 1}, "power_levels: must be in [2, 256], got 1"),
        ({"horizon": 0}, "horizon: must be in [1, 10000], got 0"),
        ({"speed": 0}, "speed: must be in (0, 10000], got 0.0"),
        ({"p_max": -0.1}, "p_max: must be in (0, 1000]"),
        ({"sense_range": -1}, "sense_range: must be in [0, 1e+07]"),
        # Sizes and magnitudes that overflowed, ran out of memory or ran for minutes before.
        ({"noise_dbm_hz": 1e300}, "noise_dbm_hz: must be in [-300, 0], got 1e+300"),
        ({"area": 1e308}, "area: must be in (0, 1e+06]"),
        ({"num_uavs": 100_000}, "num_uavs: must be in [1, 64], got 100000"),
        ({"num_users": 1_000_000}, "num_users: must be in [1, 256]"),
        ({"power_levels": 1_000_000}, "power_levels: must be in [2, 256]"),
        ({"horizon": 100_000_000}, "horizon: must be in [1, 10000]"),
        ({"bandwidth": float("nan")}, "bandwidth: expected a finite number"),
        ({"num_uavs": 2, "uav_start": [[0, 0]]}, "uav_start: expected shape [2, 2]"),
        ({"num_users": 1, "user_positions": [[0, 2500]]}, "user_positions[0] = [0.0, 2500.0]"),
        (
            {"num_uavs": 2, "uav_start": [[0, 0], [3, 0]]},
            "closer than min_distance = 5 m",
        ),
    ],
)
def test_bad_scenarios_name_the_problem(data, message):
    with pytest.raises(ScenarioError) as info:
        from_dict(data)
    assert message in str(info.value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty; give at least one key"),
        ("# nothing but a comment\n", "empty; give at least one key"),
        ("num_uavs: 4\nhorizon: 10\nnum_uavs: 2\n", "key 'num_uavs' given twice (again on line 3)"),
        ("!!python/object/apply:os.system ['true']\n", "not valid YAML"),
    ],
)
def test_empty_duplicated_and_unsafe_yaml_are_errors(tmp_path, text, message):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_scenario(path)


def test_yaml_exponent_without_sign_is_a_number(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("bandwidth: 20e6\n")  # PyYAML reads this as a string
    assert load_scenario(path).bandwidth == 20e6


def test_layout_is_drawn_from_the_seed_and_explicit_positions_win():
    a, b = Scenario(seed=3).layout(), Scenario(seed=3).layout()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[1], Scenario(seed=4).layout()[1])
    fixed = Scenario(num_users=1, user_positions=[[10.0, 20.0]]).layout()[1]
    assert fixed.tolist() == [[10.0, 20.0]]


def test_cli_reports_a_bad_scenario_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("num_uavs: 4\nhieght: 100\n")
    proc = run_module("env.evaluate", "--scenario", str(bad), "--plan", "x.npz")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown key 'hieght'; did you mean 'height'?" in lines[0]
