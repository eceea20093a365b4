"""The TorchRL env: TorchRL's own spec check for every scheme, the PettingZoo path's plans on
the same actions, train layouts by default and fixed layouts on request."""

import numpy as np
import pytest
import torch

pytest.importorskip("torchrl")  # the `torchrl` extra (CI installs it)

from torchrl.envs.utils import check_env_specs  # noqa: E402

from env import Split, draw_layout, evaluate_plan  # noqa: E402
from env.pettingzoo_env import parallel_env  # noqa: E402
from env.torchrl_env import UplinkTorchRLEnv  # noqa: E402


@pytest.mark.parametrize("scheme", ["tapc", "tpc", "tc", "fdma_tac"])
def test_torchrl_checks_the_specs_of_every_scheme(tiny, scheme):
    env = UplinkTorchRLEnv(tiny, scheme=scheme, num_envs=3)
    check_env_specs(env)
    assert ("user" in env.groups) == (scheme != "tc")
    td = env.rollout(tiny.horizon + 5, break_when_any_done=True)
    assert td.batch_size == (3, tiny.horizon)  # the task ends at slot T
    assert td["next", "terminated"][:, -1].all() and not td["next", "done"][:, :-1].any()
    assert not td["next", "truncated"].any()
    assert td["next", "reward"].shape == (3, tiny.horizon, 1)


def test_the_same_actions_make_the_pettingzoo_paths_plans(tiny):
    seeds = [5, 9]
    env = UplinkTorchRLEnv(tiny, num_envs=2, layout_seeds=seeds)
    generator = torch.Generator().manual_seed(0)
    td = env.reset()
    played = []
    for _ in range(tiny.horizon):
        td["uav", "action"] = torch.randint(4, (2, tiny.num_uavs), generator=generator)
        td["user", "action"] = torch.randint(10, (2, tiny.num_users), generator=generator)
        played.append((td["uav", "action"].clone(), td["user", "action"].clone()))
        td = env.step(td)["next"]
    for b, seed in enumerate(seeds):
        zoo = parallel_env(tiny, "tapc")  # the train stream, as the TorchRL env's default
        zoo.reset(seed=seed)
        for uav, user in played:
            actions = {f"uav_{i}": int(a) for i, a in enumerate(uav[b])}
            actions.update({f"user_{i}": int(a) for i, a in enumerate(user[b])})
            zoo.step(actions)
        mine, theirs = env.plans()[b], zoo.plan()
        assert np.array_equal(mine.association, theirs.association)
        assert np.allclose(mine.uav_xy, theirs.uav_xy, atol=1e-3)
        scored = [
            evaluate_plan(sc, p).fairness_weighted_gbit
            for sc, p in ((env.episode_scenarios()[b], mine), (zoo.episode_scenario(), theirs))
        ]
        assert scored[0] == pytest.approx(scored[1], rel=1e-5)


def test_layouts_are_the_train_streams_unless_fixed(tiny):
    env = UplinkTorchRLEnv(tiny, num_envs=2)
    env.set_seed(7)
    env.reset()
    first = env.episode_seeds
    env.reset()
    assert first == [7, 8] and env.episode_seeds == [9, 10]
    start, _ = draw_layout(tiny, 7, Split.TRAIN)
    assert np.allclose(env.episode_scenarios()[0].layout()[0], draw_layout(tiny, 9, "train")[0])
    assert not np.allclose(start, draw_layout(tiny, 7, Split.EVAL)[0])
    fixed = UplinkTorchRLEnv(tiny, num_envs=2, layouts="eval", layout_seeds=[3, 4])
    fixed.reset()
    fixed.reset()
    assert fixed.episode_seeds == [3, 4]
    assert np.allclose(fixed.episode_scenarios()[1].layout()[0], draw_layout(tiny, 4, "eval")[0])


def test_bad_settings_and_partial_resets_are_refused(tiny):
    with pytest.raises(ValueError, match="layouts: unknown value 'test'"):
        UplinkTorchRLEnv(tiny, layouts="test")
    with pytest.raises(ValueError, match="layout_seeds: 1 seeds for num_envs = 2"):
        UplinkTorchRLEnv(tiny, num_envs=2, layout_seeds=[1])
    env = UplinkTorchRLEnv(tiny, num_envs=2)
    td = env.reset()
    td["_reset"] = torch.tensor([[True], [False]])
    with pytest.raises(ValueError, match="a partial reset is not supported"):
        env.reset(td)
