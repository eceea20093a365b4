"""HC-QMIX and its family: monotone mixing, decentralized execution, masking, checkpoints, CLI."""

import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from env import Scenario, Split, UplinkEnv, sample_layouts
from marl.buffer import EpisodeBuffer
from marl.checkpoint import CheckpointError, load_checkpoint
from marl.config import InputConfig, LearnerConfig, TrainConfig
from marl.execution import load_policy, rollout_plans
from marl.inputs import AgentInputs
from marl.learner import ValueDecompositionLearner, agent_q_values, build_agents, build_mixer
from marl.mixers import QMixer, count_mixing_networks
from marl.policy import Team
from marl.rollout import run_episodes
from marl.trainer import Trainer

from .conftest import ROOT, assert_scheme_rules, run_module, small_config

# A training run small enough for a test, from the command line.
TINY_TRAIN = (
    "--scenario",
    "scenarios/tiny.yaml",
    "--num-envs",
    4,
    "--hidden",
    16,
    "--batch-episodes",
    4,
    "--eval-episodes",
    2,
)


def evaluate_on_tiny(checkpoint, episodes, *extra):
    """`python -m marl.evaluate` on the tiny scenario with --json, as a user runs it."""
    args = ["--checkpoint", checkpoint, "--scenario", "scenarios/tiny.yaml"]
    return run_module("marl.evaluate", *args, "--episodes", episodes, "--json", *extra)


def test_mixer_is_monotone_in_every_agent_q():
    torch.manual_seed(0)
    mixer = QMixer(num_agents=9, state_dim=53)
    q = torch.randn(16, 5, 9, requires_grad=True)
    state = torch.randn(16, 5, 53)
    (grad,) = torch.autograd.grad(mixer(q, state).sum(), q)
    assert (grad >= 0).all() and (grad > 0).any()


def agents_for(env, hidden=16):
    return build_agents(AgentInputs(env, InputConfig()), env.layout, LearnerConfig(hidden))


def test_hc_qmix_has_one_mixer_and_per_group_qmix_two(tiny):
    cfg = LearnerConfig()
    assert count_mixing_networks(build_mixer("hc_qmix", [2, 3], 20, cfg)) == 1
    assert count_mixing_networks(build_mixer("qmix", [2, 3], 20, cfg)) == 2
    q = torch.randn(2, 4, 5)
    assert torch.allclose(build_mixer("vdn", [2, 3], 20, cfg)(q, None), q.sum(-1, keepdim=True))


def test_execution_is_decentralized(tiny):
    env = UplinkEnv(tiny, num_envs=1)
    torch.manual_seed(0)
    team = Team(agents_for(env), InputConfig())
    out = env.reset(seed=0)
    obs = {"uav": out.uav_obs, "user": out.user_obs}
    avail = {"uav": out.uav_avail > 0, "user": out.user_avail > 0}
    hidden = team.initial_state(1, {"uav": 2, "user": 3})
    base, _ = team.act(obs, avail, hidden)
    for kind, n in (("uav", 2), ("user", 3)):
        for other in range(n):
            changed = {k: v.clone() for k, v in obs.items()}
            changed[kind][0, other] = torch.rand_like(changed[kind][0, other]) * 5
            acts, _ = team.act(changed, avail, hidden)
            for k2, a in acts.items():
                for i in range(a.shape[1]):
                    if (k2, i) != (kind, other):
                        assert a[0, i] == base[k2][0, i]


def make_learner(tiny, **kw):
    env = UplinkEnv(tiny, num_envs=4)
    cfg = LearnerConfig(hidden=16, **kw)
    torch.manual_seed(0)
    agents = agents_for(env)
    mixer = build_mixer("hc_qmix", [2, 3], env.state_dim, cfg)
    learner = ValueDecompositionLearner(agents, mixer, cfg)
    batch = run_episodes(env, Team(agents, InputConfig()), seed=0, epsilon=lambda t: 1.0)
    return learner, batch


@pytest.mark.parametrize("td_lambda", [0.0, 0.6])
def test_padded_slots_do_not_enter_the_loss(tiny, td_lambda):
    learner, batch = make_learner(tiny, td_lambda=td_lambda)
    batch.filled[:, 12:] = 0.0
    base, _ = learner.loss(batch)
    batch.reward[:, 12:] = 1e6
    for k in batch.actions:
        batch.actions[k][:, 12:] = 0
        batch.obs[k][:, 13:] = 99.0
    batch.state[:, 13:] = -99.0
    changed, _ = learner.loss(batch)
    assert float(changed.detach()) == pytest.approx(float(base.detach()), rel=1e-6)
    batch.reward[:, 5] += 10.0  # a filled slot does count
    assert float(learner.loss(batch)[0].detach()) != pytest.approx(float(base.detach()), rel=1e-3)


def test_buffer_round_trips_episodes(tiny):
    learner, batch = make_learner(tiny)
    shapes = {k: (v.shape[2], v.shape[3], batch.avail[k].shape[-1]) for k, v in batch.obs.items()}
    buf = EpisodeBuffer(6, tiny.horizon, shapes, batch.state.shape[-1])
    buf.add(batch)
    buf.add(batch)
    assert buf.size == 6
    sample = buf.sample(4, torch.Generator().manual_seed(0))
    assert sample.obs["uav"].shape == (4, tiny.horizon + 1, 2, batch.obs["uav"].shape[-1])


def test_cli_smoke_writes_checkpoint_tensorboard_and_csv(tmp_path):
    run = tmp_path / "run"
    args = [*TINY_TRAIN, "--episodes", 12, "--eval-every-episodes", 8, "--run-dir", run]
    proc = run_module("marl.train", *args)
    assert proc.returncode == 0, proc.stderr
    assert (run / "checkpoint.pt").is_file()
    assert list((run / "tb").glob("events.out.tfevents.*"))
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["episodes"]) for r in rows] == [4, 8, 12]
    assert rows[-1]["eval_gamma_f_gbit"] != ""
    ev = evaluate_on_tiny(run / "checkpoint.pt", 3, "--save-plans", tmp_path / "plans")
    assert ev.returncode == 0, ev.stderr
    report = json.loads(ev.stdout)
    assert report["episodes"] == 3 and report["latency"]["agent_us"] > 0
    assert len(list((tmp_path / "plans").glob("*.npz"))) == 3


def test_checkpoint_round_trip_reproduces_q_values(tmp_path):
    trainer = Trainer(small_config(tmp_path, episodes=8))
    trainer.run()
    policy = load_policy(trainer.checkpoint_path)
    env = UplinkEnv(trainer.scenario, num_envs=2)
    out = env.reset(seed=3)
    obs = {"uav": out.uav_obs.unsqueeze(1), "user": out.user_obs.unsqueeze(1)}
    before = agent_q_values(trainer.learner.agents, obs)
    after = agent_q_values(policy.team.agents, obs)
    for k in before:
        assert torch.equal(before[k], after[k])


def test_resume_continues_the_counters(tmp_path):
    first = Trainer(small_config(tmp_path, episodes=8))
    first.run()
    updates = first.learner.updates
    assert updates > 0
    second = Trainer(small_config(tmp_path, episodes=16), resume=True)
    summary = second.run()
    assert summary["episodes"] == 16
    assert second.learner.updates > updates
    data = load_checkpoint(second.checkpoint_path)
    assert data["counters"]["episodes"] == 16 and data["counters"]["collections"] == 4


def test_a_corrupt_checkpoint_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(bad)
    proc = run_module("marl.evaluate", "--checkpoint", str(bad))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a uav-uplink-marl/2 checkpoint"):
        load_checkpoint(tmp_path / "other.pt")


def test_bad_training_input_is_one_line(tmp_path):
    with pytest.raises(ValueError, match="--algo: unknown value 'qmax'"):
        TrainConfig.flat(algo="qmax")
    proc = run_module("marl.train", "--scenario", "scenarios/tiny.yaml")
    assert proc.returncode == 2 and "give a budget" in proc.stderr
    # An option the chosen algorithm does not use is an error that names it, not silence.
    for algo, flag, value in (("maddpg", "--td-lambda", 0.5), ("vdn", "--mixer-embed", 8)):
        proc = run_module("marl.train", "--algo", algo, flag, value, "--episodes", "1")
        assert proc.returncode == 2 and f"{flag}: not used by --algo {algo}" in proc.stderr


def test_training_plays_the_training_stream_and_scores_on_the_validation_stream(tmp_path):
    trainer = Trainer(small_config(tmp_path, seed=3))
    trainer.collect()
    trainer.collect()
    base = 3 * 2**32 + 4  # the second collection: episodes 4..7 of run seed 3
    _, train = sample_layouts(trainer.scenario, list(range(base, base + 4)), Split.TRAIN)
    assert np.allclose(trainer.env.user_xy.numpy(), train, atol=1e-3)
    trainer.evaluate()
    _, validation = sample_layouts(trainer.scenario, [0, 1, 2], Split.VALIDATION)
    assert np.allclose(trainer.eval_env.user_xy.numpy(), validation, atol=1e-3)
    _, evaluation = sample_layouts(trainer.scenario, [0, 1, 2])
    assert not np.allclose(validation, evaluation)


def test_short_training_on_one_uav_one_user_beats_random(tmp_path):
    path = tmp_path / "one.yaml"
    path.write_text("num_uavs: 1\nnum_users: 1\narea: 1000.0\nhorizon: 20\nsense_range: 2000.0\n")
    cfg = small_config(
        tmp_path,
        scenario=str(path),
        episodes=480,
        num_envs=16,
        hidden=32,
        batch_episodes=16,
        epsilon_anneal_slots=4000,
        target_update_episodes=64,
        updates_per_collection=2,
        eval_every_episodes=10_000,
        lr=1e-3,
        seed=0,
    )
    trainer = Trainer(cfg)
    trainer.run()
    scenario = Scenario(num_uavs=1, num_users=1, area=1000.0, horizon=20, sense_range=2000.0)
    policy = load_policy(trainer.checkpoint_path)
    seeds = list(range(100, 120))
    learned = [m.fairness_weighted_gbit for _, _, m in rollout_plans(policy, scenario, seeds)]
    env = UplinkEnv(scenario, num_envs=len(seeds))
    random_play = dict(epsilon=lambda t: 1.0, generator=torch.Generator().manual_seed(0))
    run_episodes(env, policy.team, seed=seeds, **random_play)
    random_value = float(env.fairness_weighted.mean()) / 1e9
    assert sum(learned) / len(learned) > 1.5 * random_value


@pytest.mark.parametrize("algo", ["qmix", "vdn", "idqn", "maddpg"])
@pytest.mark.parametrize("scheme", ["tapc"])
def test_each_algo_trains_from_the_cli_and_evaluates(tmp_path, algo, scheme):
    run = tmp_path / algo
    proc = run_module(
        "marl.train",
        *TINY_TRAIN,
        "--algo",
        algo,
        "--scheme",
        scheme,
        "--episodes",
        8,
        "--run-dir",
        run,
    )
    assert proc.returncode == 0, proc.stderr
    ev = evaluate_on_tiny(run / "checkpoint.pt", 2)
    assert ev.returncode == 0, ev.stderr
    assert json.loads(ev.stdout)["algo"] == algo


@pytest.mark.parametrize("scheme", ["tpc", "tc", "fdma_tac"])
def test_each_scheme_trains_and_evaluates(tmp_path, scheme):
    cfg = small_config(tmp_path, scheme=scheme, episodes=8)
    trainer = Trainer(cfg)
    trainer.run()
    policy = load_policy(trainer.checkpoint_path)
    assert set(policy.team.agents) == ({"uav"} if scheme == "tc" else {"uav", "user"})
    ((sc, plan, metrics),) = rollout_plans(policy, trainer.scenario, [0])
    assert metrics.violations == []
    assert_scheme_rules(plan, sc, scheme)


def test_maddpg_gumbel_actions_are_valid_under_the_masks():
    from marl.maddpg import masked_gumbel_softmax

    torch.manual_seed(0)
    logits = torch.randn(64, 10, requires_grad=True)
    avail = torch.rand(64, 10) < 0.4
    avail[:, 3] = True
    sample = masked_gumbel_softmax(logits, avail)
    assert torch.equal(sample.sum(-1), torch.ones(64))
    assert not (sample.bool() & ~avail).any()
    (sample * torch.arange(10.0)).sum().backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0


def test_sigterm_writes_a_checkpoint_before_exiting(tmp_path):
    run = tmp_path / "run"
    command = [sys.executable, "-m", "marl.train", *map(str, TINY_TRAIN), "--minutes", "10",
               "--run-dir", str(run)]  # fmt: skip
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    csv_path = run / "metrics.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) > 2:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    data = load_checkpoint(run / "checkpoint.pt")
    assert data["counters"]["episodes"] >= 8


def test_the_numpy_executor_decides_like_the_torch_network(tiny):
    from marl.deploy import NumpyAgent

    env = UplinkEnv(tiny, num_envs=1)
    torch.manual_seed(1)
    net = agents_for(env, hidden=24)["user"]
    agent = NumpyAgent(net)
    out = env.reset(seed=4)
    h_torch, h_np = net.initial_state(1), agent.initial_state()
    for t in range(5):
        x = out.user_obs[0, 1:2] + 0.1 * t
        with torch.no_grad():
            q_torch, h_torch = net.step(x, h_torch)
        q_np, h_np = agent.step(x[0].numpy(), h_np)
        assert q_np == pytest.approx(q_torch[0].numpy(), abs=1e-5)
        assert h_np == pytest.approx(h_torch[0, 0].numpy(), abs=1e-5)


def test_the_trainer_times_each_part_of_its_loop(tmp_path):
    trainer = Trainer(small_config(tmp_path, episodes=12))
    summary = trainer.run()
    seconds = trainer.stopwatch.seconds
    assert {"collect", "sample", "update", "validate"} <= set(seconds)
    assert all(s > 0 for s in seconds.values())
    assert sum(seconds.values()) <= summary["wall_s"]
