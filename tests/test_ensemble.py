"""Seed ensembles (`marl.ensemble`): the mean of the members' Q-values decides, in torch and in
the numpy executor; members that take other extra inputs each read their own; members that
observe otherwise are refused by name."""

import csv

import numpy as np
import pytest
import torch

from env import UplinkEnv
from marl.deploy import NumpyEnsemble
from marl.ensemble import save_ensemble
from marl.execution import load_policy, rollout_plans
from marl.inputs import AgentInputs

from .conftest import evaluate_on_tiny, run_module, without


def test_an_ensemble_of_one_run_twice_plays_that_run(runs, tiny, tmp_path):
    save_ensemble(tmp_path / "twice.pt", [runs["a"], runs["a"]])
    single = rollout_plans(load_policy(runs["a"]), tiny, [0, 1, 2])
    twice = rollout_plans(load_policy(tmp_path / "twice.pt"), tiny, [0, 1, 2])
    for (_, p, m), (_, q, n) in zip(single, twice, strict=True):
        assert np.array_equal(p.uav_xy, q.uav_xy)
        assert np.array_equal(p.association, q.association)
        assert np.array_equal(p.power, q.power)
        assert m.fairness_weighted_gbit == n.fairness_weighted_gbit


def test_an_ensemble_acts_on_the_mean_of_its_members_q_values(runs, tmp_path):
    save_ensemble(tmp_path / "ab.pt", [runs["a"], runs["b"]])
    team = load_policy(tmp_path / "ab.pt").team
    members = [load_policy(runs[k]).team for k in "ab"]
    torch.manual_seed(0)
    counts = {k: 2 for k in team.kinds}  # the tiny scenario's UAVs and GUs
    obs = {k: torch.randn(64, 2, team.members[0][k].fc_in.in_features) for k in team.kinds}
    avail = {k: torch.ones(64, 2, team.members[0][k].fc_out.out_features, dtype=bool) for k in obs}
    actions, _ = team.act(obs, avail, team.initial_state(64, counts))
    for kind, x in obs.items():
        qs = [
            m.agents[kind].step(x.reshape(128, -1), m.initial_state(64, counts)[kind])[0]
            for m in members
        ]
        assert torch.equal(actions[kind], torch.stack(qs).mean(0).argmax(-1).view(64, 2))
        # The members disagree on some inputs, so the mean is not one member's choice.
        assert not torch.equal(qs[0].argmax(-1), qs[1].argmax(-1))


def test_the_numpy_ensemble_decides_like_the_torch_one(runs, tmp_path):
    save_ensemble(tmp_path / "ab.pt", [runs["a"], runs["b"]])
    team = load_policy(tmp_path / "ab.pt").team
    for kind in team.kinds:
        nets = [m[kind] for m in team.members]
        deployed = NumpyEnsemble(nets)
        h_torch, h_np = [n.initial_state(1) for n in nets], deployed.initial_state()
        torch.manual_seed(1)
        for _ in range(5):
            x = torch.randn(1, nets[0].fc_in.in_features)
            with torch.no_grad():
                steps = [n.step(x, h) for n, h in zip(nets, h_torch, strict=True)]
            h_torch = [h for _, h in steps]
            q_np, h_np = deployed.step(x[0].numpy(), h_np)
            q_torch = torch.stack([q for q, _ in steps]).mean(0)[0].numpy()
            assert q_np == pytest.approx(q_torch, abs=1e-5)


def test_members_with_other_extra_inputs_each_decide_on_their_own(runs, tiny, tmp_path):
    # Run c appends t/T to every input, run a does not: the ensemble builds t/T and gives it
    # to c alone, in torch and in the numpy executor.
    save_ensemble(tmp_path / "ac.pt", [runs["a"], runs["c"]])
    team = load_policy(tmp_path / "ac.pt").team
    assert team.inputs.time
    members = [load_policy(runs[k]).team for k in "ac"]
    counts = dict.fromkeys(team.kinds, 2)
    torch.manual_seed(0)
    for kind in team.kinds:
        width = members[1].agents[kind].fc_in.in_features
        x = torch.randn(64, 2, width)
        without_time = without(x, AgentInputs(UplinkEnv(tiny), team.inputs).layouts[kind]["time"])
        q = [
            m.q_step(kind, y.reshape(128, -1), m.initial_state(64, counts)[kind])[0]
            for m, y in zip(members, (without_time, x), strict=True)
        ]
        mean = torch.stack(q).mean(0).detach()
        # The members disagree on some inputs, so the mean is not one member's choice.
        assert not torch.equal(q[0].argmax(-1), q[1].argmax(-1))
        got, _ = team.q_step(kind, x.reshape(128, -1), team.initial_state(64, counts)[kind])
        assert torch.allclose(got, mean)
        deployed = NumpyEnsemble([m[kind] for m in team.members], [r[kind] for r in team.reads])
        q_np, _ = deployed.step(x[0, 0].numpy(), deployed.initial_state())
        assert q_np == pytest.approx(mean[0].numpy(), abs=1e-5)
    report = evaluate_on_tiny(tmp_path / "ac.pt")
    assert report["episodes"] == 2 and report["latency"]["team_slot_us"] > 0


def test_the_command_writes_an_ensemble_that_marl_evaluate_plays(runs, tmp_path):
    out = tmp_path / "ab.pt"
    proc = run_module("marl.ensemble", "--out", out, runs["a"], runs["b"])
    assert proc.returncode == 0, proc.stderr
    assert "2 members, 16 training episodes" in proc.stdout
    # Its log is the members' logs, each row under the member it comes from.
    members = [list(csv.DictReader(open(runs[k].parent / "metrics.csv"))) for k in "ab"]
    log = list(csv.DictReader(open(out.with_suffix(".metrics.csv"))))
    expected = [str(runs[k]) for k, rows in zip("ab", members, strict=True) for _ in rows]
    assert [r["member"] for r in log] == expected
    assert [r["episodes"] for r in log] == [r["episodes"] for rows in members for r in rows]
    assert len(load_policy(out).team.members) == 2
    report = evaluate_on_tiny(out)
    assert report["episodes"] == 2 and report["latency"]["team_slot_us"] > 0


@pytest.mark.parametrize(
    "members, message",
    [
        (["a"], "an ensemble needs at least 2 members, got 1"),
        (["a", "d"], "inputs.relative_scale = 'sense' but"),
        (["a", "missing"], "does not exist"),
    ],
)
def test_a_bad_ensemble_is_one_line_and_writes_nothing(runs, tmp_path, members, message):
    out = tmp_path / "bad.pt"
    paths = [runs.get(m, tmp_path / f"{m}.pt") for m in members]
    proc = run_module("marl.ensemble", "--out", out, *paths)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_an_existing_file_or_an_ensemble_as_member_is_refused(runs, tmp_path):
    out = tmp_path / "ab.pt"
    save_ensemble(out, [runs["a"], runs["b"]])
    before = out.read_bytes()
    with pytest.raises(ValueError, match="exists"):
        save_ensemble(out, [runs["b"], runs["a"]])
    assert out.read_bytes() == before
    with pytest.raises(ValueError, match="already an ensemble"):
        save_ensemble(tmp_path / "nested.pt", [out, runs["a"]])
    save_ensemble(out, [runs["b"], runs["a"]], overwrite=True)
    assert out.read_bytes() != before


def test_members_without_run_logs_leave_no_older_log_behind(runs, tmp_path):
    out = tmp_path / "ab.pt"
    save_ensemble(out, [runs["a"], runs["b"]])
    assert out.with_suffix(".metrics.csv").is_file()
    # Copies of the checkpoints, away from their run directories' logs.
    bare = []
    for k in "ab":
        (tmp_path / k).mkdir()
        bare.append(tmp_path / k / "checkpoint.pt")
        bare[-1].write_bytes(runs[k].read_bytes())
    save_ensemble(out, bare, overwrite=True)
    assert not out.with_suffix(".metrics.csv").exists()
