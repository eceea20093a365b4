"""Recipes are files (`configs/*.yaml`, `marl.config.load_recipe`): each gives the settings its
shipped checkpoint was trained with, a flag overrides it, a bad one is one line; checkpoints
written before a setting was removed still load (`marl.checkpoint.settings_of`)."""

import pytest

from marl.checkpoint import CheckpointError, load_checkpoint, settings_of
from marl.config import TrainConfig, flat_settings, load_recipe

from .conftest import ROOT, run_module

RECIPES = sorted((ROOT / "configs").glob("*.yaml"))
# Recipes of a budget rather than of a shipped checkpoint (docs/results.md, "Time to quality",
# "The four schemes at one budget").
UNSHIPPED = {"hc_qmix_tapc_30min"}
SHIPPED = [p for p in RECIPES if p.stem not in UNSHIPPED]


def resolved(path) -> dict:
    recipe = load_recipe(path)
    return TrainConfig.flat(**flat_settings(recipe)).to_dict()


def test_every_shipped_checkpoint_has_a_recipe():
    shipped = {p.stem for p in (ROOT / "checkpoints").glob("*.pt")}
    made_by_other_tools = {"hc_qmix_tapc_paper_ensemble", "hc_qmix_tapc_paper_distilled"}
    assert {p.stem for p in SHIPPED} == shipped - made_by_other_tools
    assert UNSHIPPED <= {p.stem for p in RECIPES} and not UNSHIPPED & shipped
    for stem in UNSHIPPED:
        assert resolved(ROOT / "configs" / f"{stem}.yaml")["run"]["minutes"] > 0


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_a_recipe_gives_the_settings_its_checkpoint_was_trained_with(path):
    mine = resolved(path)
    trained = settings_of(load_checkpoint(ROOT / "checkpoints" / f"{path.stem}.pt")["config"])
    trained = trained.to_dict()
    # Where the run kept its files, and how often, is the machine's, not the recipe's.
    for config in (mine, trained):
        del config["run"]["run_dir"], config["run"]["checkpoint_minutes"]
    assert mine == trained


def test_a_base_recipe_is_read_under_the_file_that_names_it(tmp_path):
    (tmp_path / "base.yaml").write_text("learner:\n  hidden: 32\n  lr: 0.001\n")
    (tmp_path / "child.yaml").write_text("base: base.yaml\nlearner:\n  hidden: 48\n")
    assert load_recipe(tmp_path / "child.yaml") == {"learner": {"hidden": 48, "lr": 0.001}}


@pytest.mark.parametrize(
    "text, message",
    [
        ("learner:\n  hiden: 32\n", "unknown learner settings ['hiden']"),
        ("models:\n  hidden: 32\n", "unknown group 'models'"),
        ("learner:\n  td_lambda: 2\n", "--td-lambda: must be in [0, 1], got 2"),
        ("learner: 32\n", "learner must be a mapping of settings"),
        ("- 1\n- 2\n", "must map run / learner / inputs to settings"),
        ("learner: [\n", "is not valid YAML"),
        ("base: bad.yaml\n", "is its own base"),
    ],
)
def test_a_bad_recipe_is_one_line_naming_the_file_and_the_setting(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match="bad.yaml") as info:
        load_recipe(path)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_the_shipped_recipe_starts_with_a_flag_over_it_and_a_bad_one_writes_nothing(tmp_path):
    run = tmp_path / "run"
    args = ["--config", "configs/hc_qmix_tapc_paper.yaml", "--seed", 1, "--run-dir", run]
    args += ["--episodes", 8, "--eval-episodes", 2]
    proc = run_module("marl.train", *args)
    assert proc.returncode == 0, proc.stderr
    data = load_checkpoint(run / "checkpoint.pt")
    assert data["config"]["learner"]["uav_head"] == "toward" and data["config"]["run"]["seed"] == 1
    assert data["config"]["run"]["eval_episodes"] == 2 and data["counters"]["episodes"] == 8
    assert data["recipe"] == {
        "file": "configs/hc_qmix_tapc_paper.yaml",
        "flags": list(map(str, args)),
    }
    bad = tmp_path / "bad"
    proc = run_module("marl.train", "--config", "configs/nope.yaml", "--run-dir", bad)
    assert proc.returncode == 2 and "--config: 'configs/nope.yaml' does not exist" in proc.stderr
    assert not bad.exists()


def test_a_checkpoint_of_a_removed_setting_loads_only_at_its_neutral_value():
    config = TrainConfig().to_dict()
    old = {**config, "run": {**config["run"], "resume": True, "init_from": ""}}
    old["learner"] = {**config["learner"], "target_tau": 0.0}
    old["inputs"] = {**config["inputs"], "unseen": False, "rule_advice": False}
    assert settings_of(old) == TrainConfig()
    old["learner"]["target_tau"] = 0.01
    with pytest.raises(CheckpointError, match="learner.target_tau, which this version no longer"):
        settings_of(old)
    with pytest.raises(ValueError, match="unknown inputs settings"):
        TrainConfig.from_dict({"inputs": {"unseen": False}})
