"""The shipped checkpoints: each loads, is what its name says, is documented, plays valid plans."""

import pytest

from marl.execution import check_compatible, load_policy, rollout_plans

from .conftest import ROOT

SHIPPED = sorted((ROOT / "checkpoints").glob("*.pt"))


def test_the_paper_policy_and_every_scheme_are_shipped():
    schemes = {load_policy(p).config.run.scheme for p in SHIPPED}
    assert {"tapc", "tpc", "tc", "fdma_tac"} <= schemes
    assert ROOT / "checkpoints" / "hc_qmix_tapc_paper.pt" in SHIPPED


@pytest.mark.slow  # plays every shipped policy on the paper scenario
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_checkpoint_is_what_its_name_says(path, paper):
    policy = load_policy(path)
    check_compatible(policy, paper)
    assert path.stem.startswith(f"{policy.config.run.algo}_{policy.config.run.scheme}_paper")
    assert policy.counters["episodes"] > 0 and policy.counters["wall_s"] > 0
    assert path.with_suffix(".metrics.csv").is_file()
    assert path.name in (ROOT / "checkpoints" / "README.md").read_text()
    for _, _, metrics in rollout_plans(policy, paper, seeds=[1000, 1001]):
        assert metrics.violations == []
        assert metrics.fairness_weighted_gbit > 0
