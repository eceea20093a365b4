"""The episode buffer (`marl.buffer`): windows with burn-in (truncated backpropagation)."""

import pytest
import torch

from marl.config import LearnerConfig
from marl.learner import ValueDecompositionLearner, build_mixer

from .conftest import filled_buffer


def test_windows_are_slices_of_their_episodes_with_burn_in_out_of_the_loss(tiny):
    buffer, whole, _, _ = filled_buffer(tiny)
    gen = torch.Generator().manual_seed(0)
    slots, burn = 6, 4
    for _ in range(20):
        w = buffer.sample_windows(4, slots, burn, gen)
        assert w.obs["uav"].shape[1] == slots + burn + 1
        assert w.reward.shape[1] == slots + burn
        # Exactly `slots` trained slots per window, all after its burn-in.
        assert w.loss_mask.sum(1).tolist() == [float(slots)] * 4
        for b in range(4):
            # The window is a contiguous piece of one stored episode.
            match = [
                (e, t0)
                for e in range(4)
                for t0 in range(tiny.horizon - slots - burn + 1)
                if torch.equal(w.reward[b], whole.reward[e, t0 : t0 + slots + burn])
                and torch.equal(w.obs["user"][b], whole.obs["user"][e, t0 : t0 + slots + burn + 1])
            ]
            assert match, "window is not a slice of a stored episode"
            e, t0 = match[0]
            trained = w.loss_mask[b].nonzero().flatten()
            first = int(trained[0])
            # Burn-in before the trained slots: `burn` slots, or the episode's own start.
            assert first == burn or t0 == 0
            assert bool(w.truncated[b]) == (t0 + slots + burn < tiny.horizon)
    with pytest.raises(ValueError, match="exceeds the horizon"):
        buffer.sample_windows(4, tiny.horizon, 1, gen)


def test_a_window_of_the_whole_episode_has_the_whole_episode_loss(tiny):
    buffer, whole, team, env = filled_buffer(tiny)
    cfg = LearnerConfig(hidden=16, td_lambda=0.6)
    mixer = build_mixer("hc_qmix", [2, 3], buffer.state.shape[-1], cfg)
    learner = ValueDecompositionLearner(team.agents, mixer, cfg)
    w = buffer.sample_windows(4, tiny.horizon, 0, torch.Generator().manual_seed(0))
    assert not w.truncated.any()
    order = [int((whole.reward == r).all(1).nonzero()[0]) for r in w.reward]
    ref = buffer.sample(4, torch.Generator().manual_seed(1))
    ref_order = [int((whole.reward == r).all(1).nonzero()[0]) for r in ref.reward]
    assert sorted(order) == sorted(ref_order) == [0, 1, 2, 3]
    with torch.no_grad():
        loss_w, _ = learner.loss(w)
        loss_whole, _ = learner.loss(ref)
        assert float(loss_w) == pytest.approx(float(loss_whole), rel=1e-5)
        # A window cut before its episode's end bootstraps from the step after it: taking
        # its last slot as terminal instead gives another loss.
        short = buffer.sample_windows(4, 5, 2, torch.Generator().manual_seed(3))
        assert short.truncated.all()
        _, info = learner.loss(short)
        short.truncated = torch.zeros_like(short.truncated)
        _, terminal = learner.loss(short)
        assert info["target_mean"] > terminal["target_mean"]
