"""Moving obstacles in the controller: a sphere that moves into the path is avoided by
replanning the rest of the path; every link keeps the clearance, the goal is reached."""
import pytest
import torch

import torchmanifold as tm
from torchmanifold.control import ManifoldController, rollout
from torchmanifold.planning.obstacles import Sphere, path_clearance

DT = 0.004


@pytest.fixture(scope="module")
def moving_setup():
    skill = tm.load_skill("arm3_weighted")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    inner = (skill.task(data.q).norm(dim=1) < 0.85).nonzero().squeeze(1)
    start, goal = data.q[inner[[1, 15]]], data.q[inner[[40, 45]]]
    free = tm.geodesic(model, start, goal, num_points=20)
    x = skill.task(free.path.reshape(-1, 3)).reshape(len(start), 20, 2)
    mid = x[:, 10]
    d = x[:, 12] - x[:, 8]
    n = torch.stack([-d[:, 1], d[:, 0]], 1)
    n = n / n.norm(dim=1, keepdim=True)
    n = torch.where(((n * mid).sum(-1) < 0)[:, None], -n, n)         # come in from outside
    far = mid + 0.35 * n

    def obstacles(t):
        a = min(max((t - 0.05) / 0.3, 0.0), 1.0)        # moves in between 0.05 s and 0.35 s
        return tm.Obstacles(shapes=Sphere(far + a * (mid - far), 0.05), task=skill)

    return skill, model, start, goal, free, obstacles


def test_a_sphere_moving_into_the_path_is_avoided_and_the_goal_reached(moving_setup):
    skill, model, start, goal, free, obstacles = moving_setup
    # it does block the unconstrained motion: the final sphere sits on the geodesic's middle
    blocked, _, _ = path_clearance(model, free.path, obstacles(1.0))
    assert not bool(blocked.any())
    ctl = ManifoldController(model, skill=skill, obstacles=obstacles)
    res = rollout(ctl, start, goal, dt=DT, settle=0.2)
    assert res.required_clearance == pytest.approx(0.01)
    assert res.clearance.shape == res.states.shape[:2]
    assert bool((res.min_clearance >= 0.01).all()), res.min_clearance
    assert bool(res.reached.all()), res.final_error
    assert bool((ctl.obstacle_replans >= 1).all())
    # recorded clearance is the all-links clearance of the executed states at their times
    k = len(res.times) // 2
    again = path_clearance(model, res.states[:, k:k + 1], obstacles(float(res.times[k])))[1]
    assert torch.allclose(again, res.clearance[:, k])
    # a controller that ignores the obstacle runs into it
    blind = rollout(ManifoldController(model, skill=skill), start, goal, dt=DT)
    low = torch.stack([path_clearance(model, blind.states[:, j:j + 1],
                                      obstacles(float(blind.times[j])))[1]
                       for j in range(0, len(blind.times), 10)], 1).amin(1)
    assert bool((low < 0).any())


def test_static_obstacles_are_planned_around_from_the_start(moving_setup):
    skill, model, start, goal, free, obstacles = moving_setup
    ctl = ManifoldController(model, skill=skill, obstacles=obstacles(1.0))
    ctl.reset(start, goal)
    inflated = obstacles(1.0).replace(clearance=0.01 * ctl.settings.obstacle_inflation)
    clear, low, _ = path_clearance(model, ctl.initial_path, inflated)
    assert bool(ctl.plan_result.clear.all()), (ctl.plan_result.min_clearance, low)
    assert bool((low >= 0.015 * (1 - 1e-3)).all()), low
    ctl.update_obstacles(tm.Obstacles(shapes=Sphere([5.0, 5.0], 0.1), task=skill))   # far away
    assert float(ctl.clearance_at(start, 0.0).min()) > 3.0


def test_obstacle_arguments_are_checked(moving_setup):
    skill, model, *_ = moving_setup
    with pytest.raises(TypeError, match="obstacle_options=.*tm.Obstacles"):
        ManifoldController(model, skill=skill, obstacles=Sphere([0.5, 0.5], 0.1),
                           obstacle_options=dict(tsak=skill))
    with pytest.raises(TypeError, match="obstacle_options"):
        ManifoldController(model, skill=skill, obstacle_options=dict(task=skill))
    with pytest.raises(TypeError, match="tm.Obstacles\\(shapes="):
        ManifoldController(model, skill=skill, obstacles=Sphere([0.5, 0.5], 0.1))
    ctl = ManifoldController(model, skill=skill, obstacles=lambda t: Sphere([0.5, 0.5], 0.1))
    with pytest.raises(TypeError, match="obstacles\\(t\\)"):
        ctl.obstacles_at(0.0)                 # a callable must return Obstacles (or points)
    with pytest.raises(ValueError, match="obstacles"):
        ctl.update_obstacles(None)
    with pytest.raises(ValueError, match="obstacle_inflation"):
        ManifoldController(model, skill=skill, obstacle_inflation=0.5)
