"""Policy distillation (`marl.distill`): the student learns to choose as its teacher, the best
validated student is what is written, and bad input is one line that writes nothing."""

import csv

import pytest
import torch

from env import UplinkEnv
from marl.distill import (
    DistillConfig,
    Distiller,
    chose_alike,
    distill,
    distillation_loss,
    team_q_values,
)
from marl.ensemble import save_ensemble
from marl.execution import load_policy
from marl.inputs import AgentInputs
from marl.policy import Team

from .conftest import evaluate_on_tiny, run_module, without


@pytest.fixture(scope="module")
def ensemble(runs, tmp_path_factory):
    """The seed ensemble of tiny runs a and b: the teacher."""
    path = tmp_path_factory.mktemp("teacher") / "ab.pt"
    save_ensemble(path, [runs["a"], runs["b"]])
    return path


def test_the_loss_is_zero_only_where_the_student_ranks_as_the_teacher():
    torch.manual_seed(0)
    teacher = torch.randn(50, 6)
    avail = torch.rand(50, 6) > 0.3
    avail[:, 0] = True
    # A constant shift of every Q-value changes no choice and no probability.
    assert float(distillation_loss(teacher + 0.7, teacher, avail, 0.01)) == pytest.approx(
        0, abs=1e-6
    )
    student = torch.randn(50, 6)
    loss = distillation_loss(student, teacher, avail, 0.5)
    assert float(loss) > 0.05
    # Unavailable actions do not count, whatever values they hold.
    far = torch.where(avail, student, torch.full_like(student, 1e6))
    assert float(distillation_loss(far, teacher, avail, 0.5)) == pytest.approx(float(loss))


def test_a_teacher_whose_members_take_other_inputs_gives_each_its_own(runs, tiny, tmp_path):
    # The teacher's Q-values over whole episodes (what the student learns from) for an
    # ensemble of run a and run c, which alone appends t/T: a reads its inputs without it.
    from marl.learner import agent_q_values

    save_ensemble(tmp_path / "ac.pt", [runs["a"], runs["c"]])
    team = load_policy(tmp_path / "ac.pt").team
    members = [load_policy(runs[k]).team.agents for k in "ac"]
    torch.manual_seed(0)
    obs = {k: torch.randn(3, 5, 2, members[1][k].fc_in.in_features) for k in team.kinds}
    at = AgentInputs(UplinkEnv(tiny), team.inputs).layouts
    without_time = {k: without(x, at[k]["time"]) for k, x in obs.items()}
    with torch.no_grad():
        qs = [agent_q_values(m, o) for m, o in zip(members, (without_time, obs), strict=True)]
        got = team_q_values(team, obs)
    for k in team.kinds:
        assert torch.allclose(got[k], (qs[0][k] + qs[1][k]) / 2)


def agreement(d: Distiller, episodes: dict) -> float:
    """The share of decisions in `episodes` where the student picks the teacher's action."""
    from marl.learner import agent_q_values

    with torch.no_grad():
        mine = agent_q_values(d.agents, episodes["obs"])
    shares = [
        chose_alike(mine[k], episodes["q"][k], episodes["avail"][k]).float().flatten()
        for k in d.student.kinds
    ]
    return float(torch.cat(shares).mean())


def test_the_student_learns_to_choose_as_the_ensemble(runs, ensemble, tmp_path):
    config = DistillConfig(
        teacher=str(ensemble),
        student=str(runs["b"]),
        out=str(tmp_path / "d.pt"),
        episodes=16,
        num_envs=16,
        batch_episodes=16,
        lr=3e-3,
        temperature=0.05,
        validation_episodes=3,
    )
    d = Distiller(config)
    d.collect(d.teacher.team, 0.0)
    held_out = d.stored
    d.stored = {}
    d.collect(d.teacher.team, 0.0)
    before = agreement(d, held_out)
    for _ in range(150):
        d.update()
    after = agreement(d, held_out)
    # On episodes it never trained on, the student now mostly decides as the teacher.
    assert after > before + 0.1 and after > 0.8, (before, after)


def test_the_command_writes_the_best_validated_student_that_marl_evaluate_plays(
    runs, ensemble, tmp_path
):
    out = tmp_path / "d.pt"
    proc = run_module(
        "marl.distill",
        "--teacher",
        ensemble,
        "--student",
        runs["b"],
        "--out",
        out,
        "--rounds",
        3,
        "--episodes",
        8,
        "--num-envs",
        4,
        "--updates",
        5,
        "--batch-episodes",
        4,
        "--lr",
        3e-3,
        "--validation-episodes",
        5,
    )
    assert proc.returncode == 0, proc.stderr
    assert "the best validated" in proc.stdout and proc.stdout.count("round ") >= 3
    data = torch.load(out, weights_only=True)
    info = data["distillation"]
    assert info["episodes"] == 24 and info["teacher_members"] == 2
    # The file holds the best of the start (round 0) and every round, by the validation score.
    scores = [r["validation_gbit"] for r in info["rounds"]]
    assert [r["round"] for r in info["rounds"]] == [0, 1, 2, 3]
    assert info["validation_gbit"] == max(scores) == scores[info["best_round"]]
    log = list(csv.DictReader(open(out.with_suffix(".metrics.csv"))))
    assert [int(r["episodes"]) for r in log] == [0, 8, 16, 24]
    # Re-validating the written student gives the recorded score.
    d = Distiller(
        DistillConfig(str(ensemble), str(out), str(tmp_path / "x.pt"), validation_episodes=5)
    )
    assert d.validate(d.student) == pytest.approx(info["validation_gbit"])
    student = load_policy(out)
    assert isinstance(student.team, Team) and student.distillation["teacher"] == str(ensemble)
    report = evaluate_on_tiny(out)
    assert report["episodes"] == 2 and report["latency"]["team_slot_us"] > 0


@pytest.mark.parametrize(
    "student, extra, message",
    [
        ("c", (), "inputs.time = True but"),
        ("ab", (), "is an ensemble; give one training"),
        ("b", ("--rounds", 0), "--rounds: must be >= 1, got 0"),
        ("b", ("--temperature", -1), "--temperature: must be > 0, got -1"),
        ("missing", (), "does not exist"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(
    runs, ensemble, tmp_path, student, extra, message
):
    out = tmp_path / "bad.pt"
    path = {"ab": ensemble, **runs}.get(student, tmp_path / f"{student}.pt")
    proc = run_module(
        "marl.distill", "--teacher", ensemble, "--student", path, "--out", out, *extra
    )
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_an_existing_out_is_refused_unless_overwritten(runs, ensemble, tmp_path):
    out = tmp_path / "d.pt"
    out.write_bytes(b"keep me")
    settings = dict(
        rounds=1, episodes=4, num_envs=4, updates=1, batch_episodes=4, validation_episodes=2
    )
    with pytest.raises(ValueError, match="exists"):
        distill(DistillConfig(str(ensemble), str(runs["b"]), str(out), **settings))
    assert out.read_bytes() == b"keep me"
    distill(
        DistillConfig(str(ensemble), str(runs["b"]), str(out), overwrite=True, **settings),
        log=lambda _: None,
    )
    assert load_policy(out).config.learner.hidden == 24


def test_the_comparison_says_what_each_policy_is(runs, ensemble, tiny, tmp_path):
    from experiments.comparison import format_table, run_comparison
    from experiments.figures import label
    from solvers.settings import SolverSettings

    out = tmp_path / "hc_qmix_tapc_paper_distilled.pt"
    settings = dict(rounds=1, episodes=4, num_envs=4, updates=1, batch_episodes=4)
    distill(
        DistillConfig(str(ensemble), str(runs["b"]), str(out), validation_episodes=2, **settings),
        log=lambda _: None,
    )
    quick = SolverSettings(restarts=0, refine_rounds=1)  # the table's words, not the solver
    comparison = run_comparison(tiny, [0], {"ens": ensemble, "dist": out, "one": runs["a"]}, quick)
    training = {m: comparison.summary[m]["training"] for m in ("ens", "dist", "one")}
    assert [training[m]["members"] for m in ("ens", "dist", "one")] == [2, 1, 1]
    assert [training[m]["teacher_members"] for m in ("ens", "dist", "one")] == [0, 2, 0]
    # The distilled policy's budget holds its teacher's trainings and the distillation.
    assert training["dist"]["episodes"] == training["ens"]["episodes"] + 4
    lines = format_table(comparison).splitlines()
    line = {m: next(x for x in lines if x.startswith(f"{m}: ")) for m in ("ens", "dist", "one")}
    assert "a seed ensemble of 2 trainings" in line["ens"]
    assert "one network distilled from an ensemble of 2 trainings" in line["dist"]
    assert "ensemble" not in line["one"]
    assert label(out.stem) == "HC-QMIX TAPC, distilled"


def test_round_one_plays_the_teacher_and_later_rounds_the_student(runs, ensemble, tmp_path):
    from env import Split
    from marl.rollout import run_episodes

    # A learning rate too small to change a greedy choice: round 2's player is the start.
    settings = dict(rounds=2, episodes=4, num_envs=4, updates=1, batch_episodes=4)
    config = DistillConfig(
        str(ensemble),
        str(runs["b"]),
        str(tmp_path / "d.pt"),
        lr=1e-12,
        epsilon=0.0,
        validation_episodes=2,
        **settings,
    )
    played = [
        r["played_gbit"] for r in distill(config, log=lambda _: None)["distillation"]["rounds"][1:]
    ]
    teacher, student = load_policy(ensemble), load_policy(runs["b"])
    env = student.make_env(student.trained_on, 4)

    def score(policy, seed):  # the training layouts of episodes seed..seed+3 (seed 0's stream)
        run_episodes(env, policy.team, seed=seed, split=Split.TRAIN)
        return float(env.fairness_weighted.mean()) / 1e9

    assert played == pytest.approx([score(teacher, 0), score(student, 4)])
    assert score(teacher, 4) != pytest.approx(score(student, 4))  # the two play apart
