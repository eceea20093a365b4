"""Property tests of the physics' invariants (hypothesis)."""

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from env import physics
from env.scenario import Scenario

S = Scenario()
coords = st.floats(0.0, 2000.0, allow_nan=False)


@st.composite
def slots(draw, max_uavs=4, max_users=6):
    u = draw(st.integers(1, max_uavs))
    m = draw(st.integers(1, max_users))
    q = draw(arrays(np.float64, (1, u, 2), elements=coords))
    w = draw(arrays(np.float64, (1, m, 2), elements=coords))
    a = draw(arrays(np.int64, (1, m), elements=st.integers(0, u)))
    p = draw(arrays(np.float64, (1, m), elements=st.sampled_from(list(S.power_values))))
    return q, w, a, p


def rates_of(q, w, a, p, spectrum="shared"):
    gain = torch.from_numpy(physics.channel_gain(q, w, S.height, S.rho0))
    rates, served = physics.slot_rates(
        gain, torch.from_numpy(a), torch.from_numpy(p), S.noise_power, S.bandwidth, spectrum
    )
    return rates.numpy(), served.numpy(), gain.numpy()


@settings(max_examples=200, deadline=None)
@given(slots(), st.sampled_from(["shared", "fdma"]))
def test_rates_are_non_negative_and_only_served_users_get_any(slot, spectrum):
    rates, served, _ = rates_of(*slot, spectrum)
    assert (rates >= 0).all()
    assert ((rates > 0) <= served.any(axis=1)).all()
    assert (served.sum(axis=2) <= 1).all()  # at most one GU per UAV


@settings(max_examples=200, deadline=None)
@given(slots(max_users=5), coords, coords, st.floats(0.01, 0.2))
def test_an_added_interferer_never_raises_an_sinr(slot, x, y, power):
    q, w, a, p = slot
    u = q.shape[1]
    if u < 2:
        return
    base_gain = physics.channel_gain(q, w, S.height, S.rho0)
    base_served = physics.schedule(base_gain, a, p)
    base = physics.sinr(base_gain, base_served, p, S.noise_power)
    # A new GU asks a UAV that serves nobody yet, so the old links keep their schedule.
    idle = np.flatnonzero(~base_served[0].any(axis=1))
    if idle.size == 0:
        return
    w2 = np.concatenate([w, [[[x, y]]]], axis=1)
    a2 = np.concatenate([a, [[idle[0] + 1]]], axis=1)
    p2 = np.concatenate([p, [[power]]], axis=1)
    gain2 = physics.channel_gain(q, w2, S.height, S.rho0)
    served2 = physics.schedule(gain2, a2, p2)
    assert (served2[0, :, :-1] == base_served[0]).all()
    after = physics.sinr(gain2, served2, p2, S.noise_power)
    busy = base_served[0].any(axis=1)
    assert (after[0][busy] <= base[0][busy] * (1 + 1e-12)).all()


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 8).flatmap(lambda m: arrays(np.float64, (1, m), elements=st.floats(0, 1e9))))
def test_jain_index_lies_between_one_over_m_and_one_when_anyone_is_served(avg):
    eta = physics.jain_index(avg)[0]
    m = avg.shape[1]
    if (avg > 0).any():
        assert 1.0 / m - 1e-12 <= eta <= 1.0 + 1e-12
    else:
        assert eta == 0.0


@settings(max_examples=200, deadline=None)
@given(
    arrays(np.float64, (1, 3, 2), elements=st.floats(0.0, 500.0)),
    arrays(np.int64, (1, 3), elements=st.integers(0, 4)),
)
def test_moves_stay_in_the_area(xy, actions):
    moved = physics.move_uavs(xy, actions, 100.0, 500.0)
    assert (moved >= 0).all() and (moved <= 500.0).all()
    step = np.sqrt(((moved - xy) ** 2).sum(-1))
    assert (step <= 100.0 + 1e-9).all()
