"""The obstacle study's design (experiments/obstacles.py): its spheres never hold a query's start
or goal within the clearance (every link in fk mode, every mapped obstacle point in points mode),
and its figure draws spheres as spheres in 3-D task space with start and goal marked."""
import math

import numpy as np
import pytest
import torch

import torchmanifold as tm
from torchmanifold.experiments import _obstacle_queries as queries
from torchmanifold.experiments import obstacles as study
from torchmanifold.planning.obstacles import ObstacleSettings, Sphere

from .conftest import points


@pytest.fixture(scope="module")
def arm3():
    torch.set_num_threads(1)
    skill = tm.load_skill("arm3_weighted")
    data = skill.dataset(100, seed=0, progress=False)
    return skill, tm.fit_manifold(data, d=2, num_kernels=10, seed=0)


def test_endpoint_distance_is_the_distance_to_the_nearest_link(arm3):
    skill, _ = arm3
    q = torch.tensor([[0.0, 0.0, 0.0], [0.3, -0.4, 0.2]], dtype=torch.float64)
    from torchmanifold.planning.obstacles.links import link_chain
    chain = link_chain(skill, q)
    joints = chain(q)                                                    # (2, P, 2)
    # a centre on the middle of the first link: distance 0; one beyond the tip along the last
    # link: its distance to the tip
    on = 0.5 * (joints[:, 0] + joints[:, 1])
    assert torch.allclose(queries.endpoint_distance(skill, q, on), torch.zeros(2, dtype=torch.float64), atol=1e-12)
    beyond = joints[:, -1] + 0.2 * (joints[:, -1] - joints[:, -2]) / \
        (joints[:, -1] - joints[:, -2]).norm(dim=-1, keepdim=True)
    assert torch.allclose(queries.endpoint_distance(skill, q, beyond), torch.full((2,), 0.2,
                          dtype=torch.float64), atol=1e-9)


def test_a_sphere_on_a_link_of_an_endpoint_is_skipped(arm3):
    skill, _ = arm3
    setup = study.FULL["arm3_weighted"]
    start = torch.tensor([[0.2, 0.5, 0.4]], dtype=torch.float64)
    goal = torch.tensor([[1.4, -0.3, -0.6]], dtype=torch.float64)
    from torchmanifold.planning.obstacles.links import link_chain
    joints = link_chain(skill, start)(start)
    # a path whose middle is the middle of the start's second link: far from both tips, so the
    # tip rule alone would allow r_max, but the start's arm passes through the centre
    mid = 0.5 * (joints[0, 1] + joints[0, 2])
    task = torch.stack([skill.task(start)[0], mid, mid, skill.task(goal)[0]])[None]
    centre, radius, endpoint, _ = queries.place_sphere(setup, skill, start, goal, task, 0.01)
    assert torch.allclose(centre[0], mid)
    assert bool(endpoint[0]) and float(radius[0]) < setup.r_min


def test_study_spheres_leave_every_endpoint_outside_the_clearance(arm3):
    skill, model = arm3
    setup = study.Setup(**(study.asdict(study.FULL["arm3_weighted"]) | {"queries": 6}))
    settings = ObstacleSettings()
    g = torch.Generator().manual_seed(7)
    q = study.blocked_queries(skill, model, setup, 6, g, settings)
    start, goal, centre, radius = q["start"], q["goal"], q["centre"], q["radius"]
    assert start.shape == goal.shape == (6, 3) and radius.shape == (6,)
    assert q["tried"] >= 6 + q["skipped_endpoint"] + q["skipped_points"] + q["skipped_other"]
    assert bool((radius >= setup.r_min).all()) and bool((radius <= setup.r_max).all())
    # every link of both endpoints at least the sphere's radius + 2 margins from its centre
    for ends in (start, goal):
        gap = queries.endpoint_distance(skill, ends, centre) - radius
        assert float(gap.min()) >= 2 * settings.margin - 1e-9
    sphere = Sphere(centre, radius)
    assert not bool(queries.points_endpoint_inside(model, skill, start, goal, sphere, settings).any())
    # ... so the planner flags no endpoint in either mode, and every unconstrained path is blocked
    for mode in ("fk", "points"):
        res = tm.geodesic(model, start, goal, num_points=study.T, obstacles=tm.Obstacles(
            shapes=sphere, mode=mode, task=skill, settings=settings))
        assert not bool(res.endpoint_inside.any()), mode
    free = tm.geodesic(model, start, goal, num_points=study.T)
    tip = skill.task(free.path.reshape(-1, 3)).reshape(6, study.T, 2)
    assert bool((sphere.signed_distance(tip).amin(-1) < 0).all())


def test_obstacle_figure_draws_spheres_in_3d_and_marks_start_and_goal(tmp_path):
    from torchmanifold.experiments._common import save_figure
    from torchmanifold.pipeline.viz.obstacles import obstacle_figure

    from planning.conftest import plane_model          # tests/ is on sys.path (rootdir)

    model, a = plane_model()
    start = (a @ torch.tensor([-1.0, 0.2], dtype=torch.float64))[None]
    goal = (a @ torch.tensor([1.0, -0.1], dtype=torch.float64))[None]
    centre = 0.5 * (start + goal)
    sphere = Sphere(centre, 0.1)
    res = tm.geodesic(model, start, goal, num_points=20,
                      obstacles=tm.Obstacles(shapes=sphere, mode="fk", task=lambda q: q))
    assert bool(res.clear.all())
    fig = obstacle_figure(model, res, res.path, res.unconstrained, shapes=[sphere])
    task_ax = fig.axes[1]
    assert task_ax.name == "3d"                                          # a 3-D task panel
    # the sphere is drawn as a surface: every wireframe vertex at the radius from the centre
    wires = [c for c in task_ax.collections if type(c).__name__ == "Line3DCollection"]
    assert len(wires) == 1
    verts = np.concatenate([np.asarray(s) for s in wires[0]._segments3d])
    dist = np.linalg.norm(verts - centre.numpy(), axis=1)
    np.testing.assert_allclose(dist, 0.1, atol=1e-9)
    assert np.ptp(verts, axis=0).min() > 0.19                            # round in x, y and z
    # the paths: red unconstrained, blue constrained through the task points
    blue = [points(ln) for ln in task_ax.get_lines() if ln.get_color() == "tab:blue"]
    np.testing.assert_allclose(blue[0], res.path[0].numpy(), atol=1e-12)
    # start and goal marked in both panels at the path's ends
    for ax in fig.axes:
        labels = {h.get_label(): h for h in ax.collections if not h.get_label().startswith("_")}
        assert set(labels) >= {"start", "goal"}
    marks = {h.get_label(): np.stack(h._offsets3d, 1).astype(float)
             for h in task_ax.collections if h.get_label() in ("start", "goal")}
    np.testing.assert_allclose(marks["start"][0], start[0].numpy(), atol=1e-12)
    np.testing.assert_allclose(marks["goal"][0], goal[0].numpy(), atol=1e-12)
    out = tmp_path / "obstacles_fig.png"
    save_figure(fig, out)
    assert out.is_file() and out.stat().st_size > 10_000
    assert not math.isnan(float(res.min_clearance))


def test_sharpest_turn_skips_segments_without_a_direction():
    """A right angle is 90°; a waypoint repeated (a zero-length segment, no direction) is no
    turn under the study's definition, and 90° under the old one (min_segment=0)."""
    from torchmanifold.experiments.obstacles import sharpest_turn, turn_segment_ratio

    corner = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]], dtype=torch.float64)
    assert float(sharpest_turn(corner)) == pytest.approx(90.0)
    still = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]]], dtype=torch.float64)
    assert float(sharpest_turn(still)) == 0.0
    assert float(sharpest_turn(still, 0.0)) == pytest.approx(90.0)
    assert float(turn_segment_ratio(still)) == 0.0
    assert float(turn_segment_ratio(corner)) == pytest.approx(1.0)
