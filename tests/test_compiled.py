"""The compiled on-board executor (`marl.compiled`): chosen by `executor`, refused by name
where it cannot run, and an agent's memory starts again at each reset. Its Q-values and
inputs are held to torch's and the batched inputs by the executor tests of test_networks,
test_interface and test_ensemble, each run on both executors."""

import numpy as np
import pytest
import torch

import marl.compiled as compiled
from env import UplinkEnv
from marl.compiled import CompiledInputs, check_executor
from marl.onboard import OnboardInputs, distributed_policy
from policies.interface import PolicyError

from .conftest import FULL_INPUTS, ROOT


def test_auto_takes_numba_where_installed_and_numpy_where_not(monkeypatch):
    assert check_executor("auto") == "numba"
    assert check_executor("numpy") == "numpy"
    with pytest.raises(ValueError, match="executor 'jit': unknown; allowed auto, numpy, numba"):
        check_executor("jit")
    monkeypatch.setattr(compiled, "numba", None)
    assert check_executor("auto") == "numpy"
    with pytest.raises(ValueError, match=r"numba is not installed \(pip install '.\[onboard\]'\)"):
        check_executor("numba")


def test_a_missing_numba_is_one_error_naming_the_policy(tiny, monkeypatch):
    monkeypatch.setattr(compiled, "numba", None)
    target = str(ROOT / "checkpoints" / "hc_qmix_tapc_paper.pt")
    with pytest.raises(PolicyError, match="^policy shipped: executor numba: numba is not"):
        distributed_policy(target, tiny, "shipped", executor="numba")


def test_an_agents_memory_starts_again_at_each_reset(tiny):
    # One compiled agent played through two episodes, reset between them, builds the inputs
    # of a new numpy agent in each: nothing of the first episode's memory or coverage stays.
    env = UplinkEnv(tiny, num_envs=1)
    moves = env.layout.num_uav_actions
    agent = CompiledInputs(OnboardInputs("uav", 0, tiny, FULL_INPUTS, moves))
    generator = torch.Generator().manual_seed(1)
    for seed in (0, 1):
        agent.reset()
        fresh = OnboardInputs("uav", 0, tiny, FULL_INPUTS, moves)
        out = env.reset(seed=[seed])
        for _ in range(tiny.horizon):
            obs = out.uav_obs[0, 0].numpy()
            assert np.array_equal(agent.observe(obs, None), fresh.observe(obs, None))
            uav = torch.randint(moves, (1, env.num_uavs), generator=generator)
            user = torch.randint(env.layout.num_user_actions, (1, env.num_users))
            agent.played(int(uav[0, 0]))
            fresh.played(int(uav[0, 0]))
            out = env.step(uav, user)


def test_the_vectorized_exp_is_libms_within_float32_rounding():
    # Over the range it serves (and clamped to [-87, 88] outside it, where the GRU's gates
    # are 0 or 1 either way), against float64's exp.
    x = np.concatenate([np.linspace(-87, 88, 20_001), [0.0, 1e-8, -1e-8]]).astype(np.float32)
    v, bits = x.copy(), np.empty(x.shape, np.int32)
    compiled._exp(v, bits)
    exact = np.exp(x.astype(np.float64))
    assert np.abs(v / exact - 1).max() < 2 * np.finfo(np.float32).eps
    far = np.array([-200.0, 200.0], np.float32)
    compiled._exp(far, np.empty(2, np.int32))
    assert far == pytest.approx(np.exp([-87.0, 88.0]), rel=1e-6)
