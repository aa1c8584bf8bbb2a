"""DMP baseline (movement-primitives)."""
import numpy as np
import pytest

import torchmanifold as tm
from torchmanifold.baselines.dmp import DMPBaseline
from torchmanifold.experiments._lfd import time_subsample


@pytest.fixture(scope="module")
def dmp():
    skill = tm.load_skill("pick_place")
    demo = time_subsample(skill.demonstrations.numpy(), 100)[0]
    return skill, demo, DMPBaseline(demo, skill.dt)


def test_reproduces_its_demonstration(dmp):
    skill, demo, base = dmp
    traj = base.rollout().trajectory[0]
    assert np.linalg.norm(traj[0] - demo[0]) < 1e-9
    assert np.linalg.norm(traj[-1] - demo[-1]) < 0.01 * skill.extent
    gap = np.linalg.norm(traj[:, None] - demo[None], axis=-1).min(1).max()
    assert gap < 0.02 * skill.extent


def test_hits_new_goals_from_new_starts(dmp):
    skill, demo, base = dmp
    goals = np.array([[0.1, -0.1, 0.05], [-0.05, 0.0, 0.1]])
    starts = demo[0] + np.array([[0.05, 0.05, -0.05], [0.0, -0.05, 0.0]])
    traj = base.rollout(starts, goals).trajectory
    assert traj.shape[0] == 2
    assert np.allclose(traj[:, 0], starts)
    assert np.linalg.norm(traj[:, -1] - goals, axis=-1).max() < 0.01 * skill.extent


def test_bad_input(dmp):
    _, demo, base = dmp
    with pytest.raises(ValueError, match="goal: expected shape"):
        base.rollout(goal=np.zeros((1, 2)))
    with pytest.raises(ValueError, match="start: expected finite"):
        base.rollout(np.full((1, 3), np.inf))
    with pytest.raises(ValueError, match="demonstration"):
        DMPBaseline(demo[:2], 0.1)
