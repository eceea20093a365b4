"""Hand-computed slots: each number is worked out from docs/model.md with `math`, not the code."""

import math

import numpy as np
import pytest
import torch

from env import physics
from env.scenario import Scenario

S = Scenario()
N = 10 ** (-169 / 10) * 1e-3 * 10e6  # noise power, W
RHO0 = 1e-5


def rate_of(sinr, bandwidth=10e6):
    return bandwidth * math.log2(1 + sinr)


def one_slot(uav, users, association, power, spectrum="shared"):
    q = np.asarray([uav], dtype=float)
    w = np.asarray([users], dtype=float)
    gain = physics.channel_gain(q, w, 100.0, RHO0)
    rates, served = physics.slot_rates(
        torch.from_numpy(gain),
        torch.tensor([association]),
        torch.tensor([power], dtype=torch.float64),
        S.noise_power,
        S.bandwidth,
        spectrum,
    )
    return gain[0], rates[0].numpy(), served[0].numpy()


def test_noise_power_matches_spec():
    assert S.noise_power == pytest.approx(N, rel=1e-12)


def test_one_uav_one_user():
    gain, rates, _ = one_slot([[30.0, 40.0]], [[0.0, 0.0]], [1], [0.2])
    g = RHO0 / (100**2 + 30**2 + 40**2)
    assert gain[0, 0] == pytest.approx(g, rel=1e-12)
    assert rates[0] == pytest.approx(rate_of(0.2 * g / N), rel=1e-12)


def test_two_uavs_two_users_interfere_on_the_receiving_uavs_channel():
    gain, rates, served = one_slot(
        [[0.0, 0.0], [1000.0, 0.0]], [[0.0, 0.0], [1000.0, 0.0]], [1, 2], [0.2, 0.1]
    )
    near, far = RHO0 / 100**2, RHO0 / (100**2 + 1000**2)
    assert served.tolist() == [[True, False], [False, True]]
    sinr0 = 0.2 * near / (N + 0.1 * far)  # GU1's signal reaches UAV0 on g[0,1]
    sinr1 = 0.1 * near / (N + 0.2 * far)
    assert rates[0] == pytest.approx(rate_of(sinr0), rel=1e-12)
    assert rates[1] == pytest.approx(rate_of(sinr1), rel=1e-12)


def test_scheduling_tie_serves_the_lowest_index():
    _, rates, served = one_slot(
        [[500.0, 500.0]], [[400.0, 500.0], [600.0, 500.0]], [1, 1], [0.2, 0.2]
    )
    g = RHO0 / (100**2 + 100**2)
    assert served.tolist() == [[True, False]]
    assert rates[0] == pytest.approx(rate_of(0.2 * g / N), rel=1e-12)
    assert rates[1] == 0.0


def test_user_at_power_zero_requests_no_service():
    # GU0 has the stronger channel but transmits nothing, so the UAV serves GU1.
    _, rates, served = one_slot([[0.0, 0.0]], [[0.0, 0.0], [300.0, 0.0]], [1, 1], [0.0, 0.2])
    assert served.tolist() == [[False, True]]
    g1 = RHO0 / (100**2 + 300**2)
    assert rates.tolist() == [0.0, pytest.approx(rate_of(0.2 * g1 / N), rel=1e-12)]


def test_unassociated_user_gets_nothing_and_does_not_interfere():
    _, rates, _ = one_slot([[0.0, 0.0]], [[0.0, 0.0], [10.0, 0.0]], [1, 0], [0.2, 0.2])
    assert rates[1] == 0.0
    assert rates[0] == pytest.approx(rate_of(0.2 * (RHO0 / 100**2) / N), rel=1e-12)


def test_fdma_splits_the_band_and_has_no_interference():
    _, rates, _ = one_slot(
        [[0.0, 0.0], [200.0, 0.0]], [[0.0, 0.0], [200.0, 0.0]], [1, 2], [0.2, 0.2], "fdma"
    )
    snr = 0.2 * (RHO0 / 100**2) / (N / 2)
    assert rates[0] == pytest.approx(5e6 * math.log2(1 + snr), rel=1e-12)
    assert rates[1] == pytest.approx(rates[0], rel=1e-12)


def test_jain_index_values():
    avg = np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 0.0], [3.0, 1.0]])
    expected = [1.0, 0.5, 0.0, 16 / (2 * 10)]
    assert physics.jain_index(avg) == pytest.approx(expected)


def test_fairness_weighted_throughput_by_hand():
    # Two GUs, two slots: slot 1 only GU0 gets 1 bit/s, slot 2 only GU1 gets 1 bit/s.
    rates = np.array([[[1.0, 0.0], [0.0, 1.0]]])
    eta1 = 1**2 / (2 * 1**2)  # averages (1, 0)
    eta2 = 1.0  # averages (0.5, 0.5)
    expected = eta1 * 1 * 10 + eta2 * 1 * 10
    assert physics.fairness_weighted_throughput(rates, 10.0) == pytest.approx([expected])


def test_collisions_count_pairs_closer_than_min_distance():
    xy = np.array([[[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [100.0, 100.0]]])
    # pairs (0,1): 3 m, (0,2): 4 m, (1,2): 5 m (not closer than 5)
    assert physics.count_collisions(xy, 5.0).tolist() == [2]


def test_moves_stop_at_the_edge():
    xy = np.array([[[50.0, 1950.0], [1000.0, 1000.0]]])
    moved = physics.move_uavs(xy, np.array([[2, 1]]), 100.0, 2000.0)
    assert moved.tolist() == [[[0.0, 1950.0], [1000.0, 1100.0]]]
