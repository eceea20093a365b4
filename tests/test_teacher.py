"""The local greedy teacher (a baseline and HC-QMIX's optional demonstrator) and DQfD's loss."""

import json

import pytest
import torch

from env import Scenario, UplinkEnv
from marl.learner import demonstration_margin_loss
from marl.rollout import run_episodes
from marl.teacher import LocalGreedyTeacher
from marl.train import Trainer

from .conftest import run_module, small_config

WIDE = dict(area=2000.0, horizon=20, sense_range=500.0)


def first_actions(scenario: Scenario, uav_start, user_xy):
    env = UplinkEnv(scenario, num_envs=1)
    out = env.reset(uav_start=uav_start, user_xy=user_xy)
    teacher = LocalGreedyTeacher(env)
    obs = {"uav": out.uav_obs, "user": out.user_obs}
    avail = {"uav": out.uav_avail > 0, "user": out.user_avail > 0}
    hidden = teacher.initial_state(1, {"uav": env.num_uavs})
    actions, _ = teacher.act(obs, avail, hidden)
    return actions["uav"][0].tolist(), actions["user"][0].tolist()


def test_teacher_chases_a_visible_user_and_searches_until_it_finds_one():
    sc = Scenario(num_uavs=1, num_users=1, **WIDE)
    top = sc.power_levels - 1  # UAV 1 at full power: index 1 * b + (b - 1)
    assert first_actions(sc, [[300, 100]], [[600, 100]]) == ([0], [sc.power_levels + top])
    # Out of sight the GU keeps its last association (none yet: UAV 1), and the UAV searches
    # the spots it has not sensed until it finds it.
    far = Scenario(num_uavs=1, num_users=1, **{**WIDE, "horizon": 40})
    env = UplinkEnv(far, num_envs=1)
    run_episodes(
        env, LocalGreedyTeacher(env), seed=0, uav_start=[[300, 100]], user_xy=[[1900, 1900]]
    )
    assert env.cumulative[0, 0] > 0


def test_teacher_leaves_a_user_to_a_closer_uav_in_sight():
    sc = Scenario(num_uavs=2, num_users=1, **WIDE)
    uav, user = first_actions(sc, [[500, 300], [900, 300]], [[800, 300]])
    # UAV 1 would chase +x but UAV 2 is closer to the GU: UAV 1 searches elsewhere.
    assert uav[0] != 0 and uav[1] == 2
    assert user[0] // sc.power_levels == 2


def test_the_rule_remembers_what_a_uav_saw(paper):
    env = UplinkEnv(paper, num_envs=1)
    rule = env.local_rule
    out = env.reset(uav_start=[[1000, 1000]] * 4, user_xy=[[1200, 1000]] + [[100, 100]] * 4)
    memory = rule.initial_memory((1, 4))
    _, memory = rule.uav_actions(out.uav_obs, torch.full((1, 4), -1), memory)
    assert memory.known[0, :, 0].all() and not memory.known[0, :, 1:].any()
    assert torch.allclose(memory.position[0, :, 0], torch.tensor([0.6, 0.5]).expand(4, 2))
    # Every UAV sees the others at the same spot (not strictly closer): nobody defers.
    assert memory.met.all() and not memory.claimed.any()
    assert memory.slots.eq(1).all() and memory.seen_at[0, :, 0].eq(1).all()


def test_teacher_explores_early_and_serves_users_it_could_not_see_at_the_start():
    # A UAV that settled over GU 1 would never see GUs 2 and 3 (800 m away and more); with
    # two unseen GUs and no other UAV, it explores first, then shares its time among all.
    sc = Scenario(num_uavs=1, num_users=3, **{**WIDE, "horizon": 60})
    env = UplinkEnv(sc, num_envs=1)
    users = [[400, 300], [300, 1100], [300, 1550]]
    run_episodes(env, LocalGreedyTeacher(env), seed=0, uav_start=[[300, 300]], user_xy=users)
    assert (env.cumulative > 0).all()


def test_teacher_lifts_the_worst_served_user():
    # One UAV between two GUs: the nearer always wins the scheduling, so only a UAV that
    # turns to the GU with the lower average gets both served.
    sc = Scenario(num_uavs=1, num_users=2, **WIDE)
    env = UplinkEnv(sc, num_envs=1)
    run_episodes(
        env,
        LocalGreedyTeacher(env),
        seed=0,
        uav_start=[[1000, 1000]],
        user_xy=[[1200, 1000], [700, 1000]],
    )
    assert (env.cumulative > 0).all()


@pytest.mark.parametrize("scheme", ["tapc", "tpc", "fdma_tac"])
def test_advice_in_the_observation_is_what_the_teacher_plays(paper, scheme):
    plain = UplinkEnv(paper, num_envs=4, scheme=scheme, obs_last_action=True)
    advised = UplinkEnv(paper, num_envs=4, scheme=scheme, obs_last_action=True, obs_advice=True)
    teacher = LocalGreedyTeacher(plain)
    a_uav, a_user = plain.layout.num_uav_actions, plain.layout.num_user_actions
    assert advised.uav_obs_dim == plain.uav_obs_dim + a_uav
    assert advised.user_obs_dim == plain.user_obs_dim + a_user
    out, out_advised = plain.reset(seed=2), advised.reset(seed=2)
    hidden = teacher.initial_state(4, {"uav": 4})
    changed = 0
    for _ in range(30):
        obs = {"uav": out.uav_obs, "user": out.user_obs}
        avail = {"uav": out.uav_avail > 0, "user": out.user_avail > 0}
        previous = hidden["uav"]
        actions, hidden = teacher.act(obs, avail, hidden)
        assert torch.equal(out_advised.uav_obs[..., :-a_uav], out.uav_obs)
        assert torch.equal(out_advised.uav_obs[..., -a_uav:].argmax(-1), actions["uav"])
        assert torch.equal(out_advised.user_obs[..., -a_user:].argmax(-1), actions["user"])
        changed += int((actions["uav"] != previous).sum())
        out = plain.step(actions["uav"], actions["user"])
        out_advised = advised.step(actions["uav"], actions["user"])
    assert changed > 16  # the UAVs turned, so the advice was more than "keep going"


def test_teacher_is_decentralized(tiny):
    env = UplinkEnv(tiny, num_envs=1)
    out = env.reset(seed=3)
    teacher = LocalGreedyTeacher(env)
    obs = {"uav": out.uav_obs, "user": out.user_obs}
    avail = {"uav": out.uav_avail > 0, "user": out.user_avail > 0}
    hidden = teacher.initial_state(1, {"uav": 2})
    base, _ = teacher.act(obs, avail, hidden)
    torch.manual_seed(0)
    for kind, n in (("uav", 2), ("user", 3)):
        for other in range(n):
            changed = {k: v.clone() for k, v in obs.items()}
            changed[kind][0, other] = torch.rand_like(changed[kind][0, other])
            acts, _ = teacher.act(changed, avail, hidden)
            for k2, a in acts.items():
                for i in range(a.shape[1]):
                    if (k2, i) != (kind, other):
                        assert a[0, i] == base[k2][0, i]


def test_margin_loss_vanishes_only_when_the_expert_action_leads_by_the_margin(tiny):
    env = UplinkEnv(tiny, num_envs=2)
    batch = run_episodes(env, LocalGreedyTeacher(env), seed=0)
    q = {}
    for kind, actions in batch.actions.items():
        a = batch.avail[kind].shape[-1]
        expert = torch.nn.functional.one_hot(actions, a).float()
        q[kind] = torch.cat([expert, expert[:, -1:]], 1)  # [B, T+1, N, A]: expert leads by 1
    loss, agreement = demonstration_margin_loss(q, batch, rows=2, margin=0.8)
    assert float(loss) == pytest.approx(0.0) and agreement == 1.0
    loss, _ = demonstration_margin_loss(q, batch, rows=2, margin=1.5)
    assert float(loss) == pytest.approx(0.5)
    flipped = {k: -v for k, v in q.items()}
    loss, agreement = demonstration_margin_loss(flipped, batch, rows=2, margin=0.8)
    assert float(loss) == pytest.approx(1.8) and agreement == 0.0


def test_pretraining_on_demonstrations_imitates_the_teacher(tiny, tmp_path):
    cfg = small_config(
        tmp_path,
        hidden=32,
        batch_episodes=8,
        episodes=8,
        lr=3e-3,
        demo_episodes=16,
        demo_batch=2,
        demo_pretrain_updates=150,
    )
    trainer = Trainer(cfg)
    trainer.collect_demonstrations()
    batch = trainer.demos.sample(8, trainer.generator)
    _, before = trainer.learner.loss(batch, demo_rows=8)
    trainer.run()
    _, after = trainer.learner.loss(batch, demo_rows=8)
    assert trainer.learner.updates > cfg.demo_pretrain_updates
    assert after["demo_agreement"] > 0.75 > 3 * before["demo_agreement"]


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--demo-episodes", "40", "--demo-batch", "40"], "--demo-batch"),
        (["--demo-episodes", "2"], "--demo-episodes"),
        (["--demo-episodes", "40", "--algo", "maddpg"], "value-decomposition"),
        (["--demo-relabel"], "--demo-relabel"),
    ],
)
def test_bad_demonstration_settings_are_named(tmp_path, flags, message):
    proc = run_module("marl.train", "--episodes", 1, "--run-dir", tmp_path, *flags)
    assert proc.returncode != 0 and message in proc.stderr and "Traceback" not in proc.stderr


def test_teacher_labels_its_own_episodes_with_the_actions_it_played(tiny):
    env = UplinkEnv(tiny, num_envs=3)
    teacher = LocalGreedyTeacher(env)
    batch = run_episodes(env, teacher, seed=5)
    labels = teacher.label(batch)
    for kind in ("uav", "user"):
        assert torch.equal(labels[kind], batch.actions[kind])
    # Along exploring (epsilon) play, the labels are what the teacher would have done instead.
    noisy = run_episodes(env, teacher, seed=5, epsilon=lambda t: 0.5)
    differs = teacher.label(noisy)["uav"] != noisy.actions["uav"]
    assert differs.any() and not differs.all()


def test_relabelled_training_keeps_labels_and_anneals_the_demonstration_weight(tmp_path):
    cfg = small_config(
        tmp_path,
        batch_episodes=8,
        episodes=8,
        demo_episodes=8,
        demo_batch=2,
        demo_relabel=True,
        demo_anneal_episodes=16,
        demo_weight=2.0,
    )
    trainer = Trainer(cfg)
    assert trainer.demo_weight() == 2.0
    trainer.run()
    assert trainer.demo_weight() == pytest.approx(1.0)
    batch, labelled = trainer.sample()
    assert labelled == 8 and batch.expert is not None
    own = trainer.buffer.sample(4)
    assert torch.equal(own.expert["uav"], trainer.teacher.label(own)["uav"])


def test_the_local_rule_is_evaluated_from_the_cli():
    args = ["--local-rule", "--scenario", "scenarios/tiny.yaml", "--episodes", 3, "--json"]
    proc = run_module("marl.evaluate", *args)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert (report["algo"], report["episodes"], report["plans_with_violations"]) == (
        "local_rule",
        3,
        0,
    )
    assert report["fairness_weighted_gbit_mean"] > 0


def test_summary_counts_episodes_that_leave_a_user_unserved(tiny):
    import dataclasses

    from marl.evaluate import play_layouts, summarize

    env = UplinkEnv(tiny, num_envs=2)
    results = play_layouts(env, LocalGreedyTeacher(env), tiny, [0, 1])
    assert all(min(m.user_throughput_gbit) > 0 for _, _, m in results)
    assert summarize(results)["episodes_with_an_unserved_user"] == 0
    sc, plan, m = results[1]
    starved = dataclasses.replace(m, user_throughput_gbit=[0.0, *m.user_throughput_gbit[1:]])
    assert summarize([results[0], (sc, plan, starved)])["episodes_with_an_unserved_user"] == 1


@pytest.mark.parametrize("scheme", ["tapc", "tpc", "fdma_tac"])
def test_the_numpy_rule_on_board_acts_like_the_torch_rule(paper, scheme):
    from marl.deploy import NumpyRule

    env = UplinkEnv(paper, num_envs=3, scheme=scheme)
    teacher = LocalGreedyTeacher(env)
    # Exploring play (epsilon) visits more of what the rule can meet than its own play.
    batch = run_episodes(env, teacher, seed=7, epsilon=lambda t: 0.3)
    labels = teacher.label(batch)
    on_board = NumpyRule(env.local_rule)
    obs = {k: v.numpy() for k, v in batch.obs.items()}
    played = batch.actions["uav"].numpy()
    for b in range(3):
        for i in range(paper.num_uavs):
            memory, last = on_board.initial_memory(), -1
            for t in range(paper.horizon):
                action, memory = on_board.uav_action(obs["uav"][b, t, i], last, memory)
                assert action == labels["uav"][b, t, i]
                last = int(played[b, t, i])
        for j in range(paper.num_users):
            users = [on_board.user_action(obs["user"][b, t, j]) for t in range(paper.horizon)]
            assert users == labels["user"][b, :, j].tolist()


def test_the_rule_turns_away_from_a_spot_another_uav_can_reach(paper):
    rule = UplinkEnv(paper).local_rule
    step = rule.step
    own = torch.tensor([[0.3, 0.5]])
    other = torch.tensor([[[step, step]]])  # one move right and one up
    seen = torch.tensor([[True]])
    # +x lands where the other lands moving -y, +y where it lands moving -x: turn to -x.
    assert rule.avoid_collisions(own, other, seen, torch.tensor([0])).tolist() == [2]
    assert rule.avoid_collisions(own, other, seen, torch.tensor([3])).tolist() == [3]
    assert rule.avoid_collisions(own, other, ~seen, torch.tensor([0])).tolist() == [0]


def test_the_rule_keeps_clear_where_two_uavs_once_collided(paper):
    from marl.evaluate import local_rule_plans

    # On this layout two UAVs serving neighbouring GUs landed 3 m apart before the rule
    # looked at where the UAVs in sight can go.
    ((_, _, metrics),) = local_rule_plans(paper, [5041])
    assert metrics.collisions == 0 and metrics.violations == []
