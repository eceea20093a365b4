"""BenchMARL on the paper's system: a MAPPO smoke run on tiny whose exported policy scores
through `marl.evaluate --policy`, and the export's agents deciding as BenchMARL's networks."""

import json

import numpy as np
import pytest

pytest.importorskip("benchmarl")  # the `benchmarl` extra (CI installs it)

from .conftest import ROOT, run_module  # noqa: E402


@pytest.fixture(scope="module")
def mappo(tmp_path_factory):
    out = tmp_path_factory.mktemp("mappo")
    proc = run_module(
        "experiments.benchmarl", "--algorithm", "mappo", "--scenario", "scenarios/tiny.yaml",
        "--frames", 480, "--envs", 8, "--out", out, "--json",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.splitlines()[-1])["policy"] == str(out / "policy.pt")
    return out / "policy.pt"


def test_a_mappo_smoke_run_exports_a_policy_that_marl_evaluate_plays(mappo):
    proc = run_module(
        "marl.evaluate", "--policy", f"mappo={mappo}", "--scenario", "scenarios/tiny.yaml",
        "--episodes", 2, "--json",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["policy"] == "mappo" and report["episodes"] == 2
    assert report["algo"] == "benchmarl mappo"
    assert report["latency"]["agent_us"] > 0 and report["plans_with_violations"] == 0


def _trained(tmp_path, algorithm: str, recipe: str):
    """(policy path, BenchMARL's experiment) of a 160-slot training on tiny with `recipe`,
    exported greedy."""
    from experiments.benchmarl import BenchmarlRun, train

    path = tmp_path / "recipe.yaml"
    path.write_text(recipe + "\n")
    run = BenchmarlRun(
        algorithm, "scenarios/tiny.yaml", frames=160, envs=8, out=str(tmp_path), config=str(path),
        decide="greedy",
    )  # fmt: skip
    return train(run, log=lambda line: None)


def test_the_exported_agents_decide_as_benchmarls_own_networks(tiny, tmp_path):
    """On a recipe's own MLP (ReLU, other widths) too: the export reads what was trained."""
    import torch
    from tensordict import TensorDict

    from marl.onboard import MlpPolicy, read_mlp_policy

    path, experiment = _trained(
        tmp_path, "ippo", "experiment: {lr: 0.001}\nmodel: {num_cells: [32, 16], activation: ReLU}"
    )
    assert experiment.config.lr == 0.001 and experiment.model_config.num_cells == [32, 16]
    assert read_mlp_policy(path)["training"]["recipe"]["model"]["activation"] == "ReLU"
    policy = MlpPolicy(read_mlp_policy(path))
    rng = np.random.default_rng(0)
    for group, n in (("uav", tiny.num_uavs), ("user", tiny.num_users)):
        actor = experiment.algorithm.get_policy_for_loss(group)
        dim = experiment.observation_spec[group, "observation"].shape[-1]
        obs = rng.uniform(-1, 1, (n, dim)).astype(np.float32)
        td = TensorDict({group: TensorDict({"observation": torch.from_numpy(obs)}, [n])}, [])
        with torch.no_grad():
            logits = actor(td)[group, "logits"].numpy()
        avail = np.ones(logits.shape[-1], bool)
        chosen = [policy.agent(group, i).act(obs[i], avail, None) for i in range(n)]
        assert chosen == logits.argmax(-1).tolist()
        avail[chosen[0]] = False  # an unavailable action is never taken
        assert policy.agent(group, 0).act(obs[0], avail, None) != chosen[0]


def test_a_recurrent_export_decides_as_benchmarls_gru_over_an_episode(tiny, tmp_path):
    """`model.gru`: BenchMARL's `Gru` agents, exported with their cell; the numpy agents carry
    the hidden state from slot to slot and start from zero at `reset`, as BenchMARL does."""
    import torch
    from tensordict import TensorDict

    from marl.onboard import MlpPolicy, read_mlp_policy

    path, experiment = _trained(
        tmp_path, "mappo", "model: {num_cells: [16], activation: ReLU, gru: 8}"
    )
    payload = read_mlp_policy(path)
    assert payload["training"]["model"] == "gru 8 + mlp"
    policy, rng, steps = MlpPolicy(payload), np.random.default_rng(1), 6
    for group, n in (("uav", tiny.num_uavs), ("user", tiny.num_users)):
        actor = experiment.algorithm.get_policy_for_loss(group)
        dim = experiment.observation_spec[group, "observation"].shape[-1]
        obs = rng.uniform(-1, 1, (steps, n, dim)).astype(np.float32)
        is_init = torch.zeros(1, steps, 1, dtype=torch.bool)
        is_init[0, 0] = True
        td = TensorDict(
            {group: TensorDict({"observation": torch.from_numpy(obs)[None]}, [1, steps, n]),
             "is_init": is_init},
            [1, steps],
        )  # fmt: skip
        with torch.no_grad():
            logits = actor(td)[group, "logits"][0].numpy()  # [steps, n, A]
        agents = [policy.agent(group, i) for i in range(n)]
        for episode in range(2):  # the second after reset: the state starts from zero again
            outputs = [[a.outputs(obs[t, i]) for i, a in enumerate(agents)] for t in range(steps)]
            assert np.allclose(outputs, logits, atol=1e-5), episode
            for a in agents:
                a.reset()
        # The state matters: each slot decided from a zero state gives other outputs.
        td["is_init"] = torch.ones(1, steps, 1, dtype=torch.bool)
        with torch.no_grad():
            stateless = actor(td)[group, "logits"][0].numpy()
        assert not np.allclose(stateless[1:], logits[1:], atol=1e-3)


@pytest.mark.parametrize(
    ("anneal", "expected"), [("", 1_000_000), ("exploration_anneal_frames: 900", 900)]
)
def test_a_run_bounded_by_minutes_anneals_exploration(tmp_path, anneal, expected):
    """BenchMARL anneals epsilon over a third of max_n_frames, which --minutes sets out of
    reach: the run anneals over a third of BenchMARL's default budget, or the recipe's own."""
    from experiments.benchmarl import BenchmarlRun, train

    path = tmp_path / "recipe.yaml"
    path.write_text(f"experiment: {{off_policy_n_optimizer_steps: 1, {anneal}}}\n")
    run = BenchmarlRun(
        "qmix", "scenarios/tiny.yaml", minutes=0.01, envs=8, out=str(tmp_path), config=str(path)
    )
    _, experiment = train(run, log=lambda line: None)
    assert experiment.config.get_exploration_anneal_frames(on_policy=False) == expected


def test_bad_settings_are_one_line():
    proc = run_module("experiments.benchmarl", "--algorithm", "sac")
    assert proc.returncode == 2 and "--algorithm: unknown value 'sac'" in proc.stderr
    proc = run_module("experiments.benchmarl", "--algorithm", "mappo", "--minutes", 0)
    assert proc.returncode == 2 and "--minutes: must be > 0" in proc.stderr
    proc = run_module("experiments.benchmarl", "--algorithm", "mappo", "--decide", "mode")
    assert proc.returncode == 2 and "--decide: unknown value 'mode'; allowed: greedy, sample" in (
        proc.stderr
    )


def test_a_recipes_reward_scale_is_what_benchmarl_learns_from(tmp_path):
    import torch
    from torchrl.envs import TransformedEnv

    from experiments.benchmarl_task import UplinkTask

    rewards = []
    for config in ({}, {"reward_scale": 0.01}):
        task = UplinkTask("tiny", {"scenario": "scenarios/tiny.yaml", "scheme": "tapc", **config})
        env = task.get_env_fun(4, False, 3, "cpu")()
        env = TransformedEnv(env, *task.get_env_transforms(env))
        torch.manual_seed(0)
        rewards.append(env.rollout(5)["next", "reward"])
    assert torch.allclose(rewards[1], 0.01 * rewards[0]) and rewards[0].abs().sum() > 0


@pytest.mark.parametrize("path", sorted((ROOT / "configs" / "benchmarl").glob("*.yaml")))
def test_the_shipped_library_recipes_load(path):
    from experiments.benchmarl import load_library_recipe

    # A recipe is named after its algorithm (mappo.yaml serves ippo too).
    algorithms = ("mappo", "ippo") if path.stem.startswith("mappo") else (path.stem,)
    for algorithm in algorithms:
        assert load_library_recipe(path, algorithm)["experiment"]["lr"] > 0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("trainer: {lr: 0.1}", "unknown group 'trainer'; allowed: algorithm, experiment"),
        ("experiment: {learning_rate: 0.1}", "experiment.learning_rate is not a setting"),
        ("experiment: {save_folder: x}", "experiment.save_folder is not a setting"),
        ("experiment: {lr: fast}", "experiment.lr must be float, got 'fast'"),
        ("algorithm: {entropy_coef: true}", "algorithm.entropy_coef must be float"),
        ("model: {activation: Relu}", "model.activation 'Relu' is not a torch.nn module"),
        ("model: {gru: -1}", "model.gru must be >= 0, got -1"),
        ("task: {reward_scale: 0}", "task.reward_scale must be > 0"),
        ("experiment: [1, 2]", "experiment must be a mapping of settings"),
    ],
)
def test_a_bad_recipe_is_one_line_naming_the_setting(tmp_path, text, message):
    recipe = tmp_path / "recipe.yaml"
    recipe.write_text(text)
    out = tmp_path / "out"
    proc = run_module(
        "experiments.benchmarl", "--algorithm", "mappo", "--config", recipe, "--out", out
    )
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()
