"""The value-decomposition learner (`marl.learner`): averaged agent weights."""

import torch

from marl.config import LearnerConfig
from marl.learner import ValueDecompositionLearner, build_mixer

from .conftest import filled_buffer


def test_the_averaged_agents_are_the_mean_of_the_online_snapshots(tiny):
    _, batch, team, _ = filled_buffer(tiny)
    cfg = LearnerConfig(hidden=16, average_from_slots=1)
    learner = ValueDecompositionLearner(team.agents, build_mixer("vdn", [2, 3], 10, cfg), cfg)
    snapshots = []
    for _ in range(3):
        learner.train_step(batch)
        learner.add_to_average()
        snapshots.append([p.clone() for p in learner.agents.parameters()])
    assert learner.averaged == 3
    for i, average in enumerate(learner.average_agents.parameters()):
        mean = sum(s[i] for s in snapshots) / 3
        assert torch.allclose(average, mean, atol=1e-6)
    assert not all(torch.equal(s0, s2) for s0, s2 in zip(snapshots[0], snapshots[2], strict=True))
