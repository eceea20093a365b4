"""BenchMARL on the paper's system: a MAPPO smoke run on tiny whose exported policy scores
through `marl.evaluate --policy`, and the export's agents deciding as BenchMARL's networks."""

import json

import numpy as np
import pytest

pytest.importorskip("benchmarl")  # the `benchmarl` extra (CI installs it)

from .conftest import run_module  # noqa: E402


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


def test_the_exported_agents_decide_as_benchmarls_own_networks(tiny, tmp_path):
    import torch
    from tensordict import TensorDict

    from experiments.benchmarl import BenchmarlRun, train
    from marl.onboard import MlpPolicy, read_mlp_policy

    run = BenchmarlRun("ippo", "scenarios/tiny.yaml", frames=160, envs=8, out=str(tmp_path))
    path, experiment = train(run, log=lambda line: None)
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


def test_bad_settings_are_one_line():
    proc = run_module("experiments.benchmarl", "--algorithm", "sac")
    assert proc.returncode == 2 and "--algorithm: unknown value 'sac'" in proc.stderr
    proc = run_module("experiments.benchmarl", "--algorithm", "mappo", "--minutes", 0)
    assert proc.returncode == 2 and "--minutes: must be > 0" in proc.stderr
