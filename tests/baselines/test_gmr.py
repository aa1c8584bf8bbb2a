"""GMM/GMR baseline on [x, ẋ]."""
import numpy as np
import pytest

import torchmanifold as tm
from torchmanifold.baselines.gmr import GMRBaseline, GMRSettings
from torchmanifold.experiments._lfd import time_subsample
from torchmanifold.experiments.similarity import success


@pytest.fixture(scope="module")
def angle():
    skill = tm.load_skill("lasa:Angle")
    demos = time_subsample(skill.demonstrations.numpy(), 100)
    dt = skill.dt * 999 / 99
    return skill, demos, GMRBaseline(demos, dt, GMRSettings(stop_tol=0.005 * skill.extent))


def test_reproduces_a_demonstration_from_its_start(angle):
    skill, demos, gmr = angle
    roll = gmr.rollout(demos[3, 0])
    traj = roll.trajectory[0]
    assert np.linalg.norm(traj[-1]) < 0.01 * skill.extent          # converges near the goal
    assert bool(roll.reached[0])
    # and moves like the demonstrations (the same test as Table IV's)
    assert success(roll.trajectory, np.zeros(2), demos, skill.extent)["success"].all()


def test_batched_equals_one_by_one(angle):
    _, demos, gmr = angle
    starts = demos[:3, 0]
    both = gmr.rollout(starts).trajectory
    one = gmr.rollout(starts[1:2]).trajectory
    n = one.shape[1]
    assert np.allclose(both[1, :n], one[0], atol=1e-9)


def test_goal_change_translates_the_attractor(angle):
    skill, demos, gmr = angle
    goal = np.array([1.0, -0.5])
    roll = gmr.rollout(demos[3, 0] + goal, goal)       # start translated with the goal
    assert np.linalg.norm(roll.trajectory[0, -1] - goal) < 0.01 * skill.extent


def test_bad_input(angle):
    _, demos, gmr = angle
    with pytest.raises(ValueError, match="start: expected shape"):
        gmr.rollout(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="start: expected finite"):
        gmr.rollout(np.array([[np.nan, 0.0]]))
    with pytest.raises(ValueError, match="dt"):
        GMRBaseline(demos, 0.0)
    with pytest.raises(ValueError, match="demonstrations"):
        GMRBaseline(demos[0], 0.1)
