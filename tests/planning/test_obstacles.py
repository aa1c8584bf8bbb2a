"""Constrained geodesics (Algorithm 2, tm.geodesic(..., obstacles=tm.Obstacles(...))): a planted plane with an
obstacle point on the path, fixed endpoints, batched against one-by-one, both task-space modes on
arm3_weighted, and the errors and flags of bad input."""
import copy

import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning.steps import straight_line
from torchmanifold.planning.ik import link_points, manifold_ik
from torchmanifold.planning.obstacles import Box, ObstacleSettings, Sphere

from .conftest import plane_model


def plane_query(a, dtype=torch.float64):
    """Start/goal on the plane and the straight line's midpoint: ((1, 3), (1, 3), (3,))."""
    start = (a @ torch.tensor([-1.0, 0.2], dtype=torch.float64))[None].to(dtype)
    goal = (a @ torch.tensor([1.0, -0.1], dtype=torch.float64))[None].to(dtype)
    return start, goal, (0.5 * (start + goal))[0]


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_plane_path_bends_around_a_point_on_it_and_stays_in_the_plane(dtype):
    model, a = plane_model()
    model = model.to(dtype)
    start, goal, mid = plane_query(a, dtype)
    obstacle = mid[None]                                   # exactly on the straight geodesic
    res = tm.geodesic(model, start, goal, num_points=20, obstacles=obstacle)
    assert res.path.dtype == dtype and res.path.shape == (1, 20, 3)
    line = straight_line(start, goal, 20)
    assert torch.allclose(res.unconstrained, line, atol=1e-4 if dtype == torch.float32 else 1e-9)
    assert bool(res.clear.all()) and not bool(res.endpoint_inside.any())
    # the clearance unit is the unconstrained spacing: every waypoint (and segment midpoint) at
    # least that far from the point
    spacing = float((goal - start).norm()) / 19
    dist = (res.path[0] - obstacle).norm(dim=-1)
    assert float(dist[1:-1].min()) >= spacing * (1 - 1e-4)
    assert float(res.min_clearance) >= spacing * (1 - 1e-4)
    # it bent: the waypoint nearest the obstacle moved off the line by more than the spacing
    offset = (res.path[0] - line[0]).norm(dim=-1).max()
    assert float(offset) > spacing
    # on the plane throughout, endpoints exactly fixed
    normal = torch.linalg.qr(a, mode="complete")[0][:, 2].to(dtype)
    tol = 1e-5 if dtype == torch.float32 else 1e-10
    assert float((res.path[0] @ normal).abs().max()) < tol
    assert torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal)
    assert bool((res.manifold_error < 10 * tol).all())
    assert float(res.length) > float((goal - start).norm())


def test_plane_batched_equals_one_by_one():
    model, a = plane_model()
    g = torch.Generator().manual_seed(3)
    coef = torch.randn(2, 4, 2, generator=g, dtype=torch.float64)
    start, goal = coef[0] @ a.T, coef[1] @ a.T                            # (4, 3) on the plane
    mid = 0.5 * (start + goal)
    side = (torch.randn(4, 2, generator=g, dtype=torch.float64) * 0.05) @ a.T
    points = torch.stack([mid + side, mid + side + 0.05 * (goal - start)], 1)   # (4, 2, 3)
    res = tm.geodesic(model, start, goal, num_points=15, obstacles=points)
    assert bool(res.clear.all())
    for i in range(4):
        one = tm.geodesic(model, start[i:i + 1], goal[i:i + 1], num_points=15,
                          obstacles=points[i])
        assert torch.allclose(one.path, res.path[i:i + 1], atol=1e-10)
        assert int(one.obstacle_iterations) == int(res.obstacle_iterations[i])
        assert torch.allclose(one.min_clearance, res.min_clearance[i:i + 1], atol=1e-10)
    # shared (M, D) points broadcast to every query
    shared = tm.geodesic(model, start, goal, num_points=15, obstacles=points[0])
    assert shared.obstacle_points.shape == (4, 2, 3)


@pytest.fixture(scope="module")
def arm3():
    skill = tm.load_skill("arm3_weighted")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    # queries between interior targets (within 0.85 of the base; the arm's full stretch is 1):
    # a detour around the sphere needs room within reach on both sides of the straight path
    inner = (skill.task(data.q).norm(dim=1) < 0.85).nonzero().squeeze(1)
    half = len(inner) // 2
    pick = torch.tensor([1, 7, 15, 22])
    i, j = inner[:half][pick], inner[half:][pick]
    start, goal = data.q[i], data.q[j]
    free = tm.geodesic(model, start, goal, num_points=20)
    task = skill.task(free.path.reshape(-1, 3)).reshape(4, 20, 2)
    centre = 0.5 * (task[:, 9] + task[:, 10])
    ends = torch.minimum((task[:, 0] - centre).norm(dim=-1), (task[:, -1] - centre).norm(dim=-1))
    radius = (0.4 * ends).clamp_max(0.08)
    sphere = Sphere(centre, radius)
    assert bool((sphere.signed_distance(task)[:, 1:-1] < 0).any(-1).all())   # blocked
    return skill, model, start, goal, sphere


@pytest.mark.parametrize("mode", ["points", "fk"])
def test_arm3_task_space_modes_clear_a_sphere(arm3, mode):
    skill, model, start, goal, sphere = arm3
    res = tm.geodesic(model, start, goal, num_points=20,
                      obstacles=tm.Obstacles(shapes=sphere, mode=mode, task=skill))
    task = skill.task(res.path.reshape(-1, 3)).reshape(4, 20, 2)
    # fk mode checks every link: a query whose start or goal has a link within the margin of
    # the sphere is flagged (its fixed endpoint cannot be cleared), the others are clear
    ok = ~res.endpoint_inside
    assert int(ok.sum()) >= 3
    assert bool((sphere.signed_distance(task)[ok] > 0).all())
    assert bool(res.clear[ok].all()) and not bool(res.clear[~ok].any())
    if mode == "fk" and bool((~ok).any()):
        from torchmanifold.planning.obstacles.links import link_chain
        chain = link_chain(skill, start[:1])
        ends = torch.cat([start[~ok], goal[~ok]])
        a, b = chain(ends)[:, :-1], chain(ends)[:, 1:]
        i = (~ok).nonzero()[:, 0].repeat(2)
        sd = Sphere(sphere.center[i], sphere.radius[i]).segment_distance(a, b)[0]
        assert bool((sd.amin(-1).reshape(2, -1).amin(0) < ObstacleSettings().margin).all())
    assert torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal)
    assert float(res.manifold_error.max()) < 0.1
    if mode == "points":
        assert res.obstacle_points.shape[:2] == (4, ObstacleSettings().num_samples)
        # the mapped points solve their task samples and lie inside the sphere in task space
        pts = res.obstacle_points[res.obstacle_mask]
        assert float(res.obstacle_mask.double().mean()) > 0.9
        inside = sphere.signed_distance(skill.task(pts).reshape(4, -1, 2)[:, :5])
        assert bool((inside <= 1e-3).all())
    else:
        assert bool((res.min_clearance[ok] >= ObstacleSettings().margin - 1e-9).all())


def test_fk_mode_with_link_points_and_a_box(arm3):
    skill, model, start, goal, sphere = arm3
    c, r = sphere.tensors(torch.float64, "cpu")
    box = Box(c, torch.stack([r, r], 1) * 0.8)
    pts = link_points(skill.robot, [skill.robot.link_names[-1]], dims=(0, 1))
    res = tm.geodesic(model, start, goal, num_points=20,
                      obstacles=tm.Obstacles(shapes=[box], task=pts))
    task = skill.task(res.path.reshape(-1, 3)).reshape(4, 20, 2)
    assert bool((box.signed_distance(task) > 0).all())


def test_manifold_ik_matches_the_task_and_stays_near_the_oracle(arm3):
    skill, model, *_ = arm3
    x = torch.tensor([[0.3, 0.5], [-0.4, 0.3], [0.1, 0.8]], dtype=torch.float64)
    sol = manifold_ik(model, skill.task, x)
    assert bool(sol.ok.all())
    assert float((skill.task(sol.q) - x).norm(dim=-1).max()) < 1e-5
    oracle = skill.solve(x)
    assert float((sol.q - oracle.q).pow(2).mean().sqrt()) < 0.05


def test_manifold_ik_stays_within_the_joint_limits(arm3):
    """Limits just around the training states: targets beyond them are reached only as far as
    the limits allow (flagged at_limit), where the same field without limits leaves them."""
    skill, model, *_ = arm3
    lo, hi = model.anchors.min(0).values - 0.01, model.anchors.max(0).values + 0.01
    tight = copy.deepcopy(model).set_limits(lo, hi)
    free = copy.deepcopy(model).set_limits(None, None)
    x = torch.tensor([[0.3, 0.5], [0.95, 0.2], [-0.9, 0.3], [0.0, 0.99], [0.5, 0.05]],
                     dtype=torch.float64)
    inside = lambda q: bool(((q >= lo) & (q <= hi)).all())  # noqa: E731
    bounded, unbounded = manifold_ik(tight, skill.task, x), manifold_ik(free, skill.task, x)
    assert inside(bounded.q) and not inside(unbounded.q)
    assert bool(bounded.at_limit.any()) and not bool(unbounded.at_limit.any())
    assert bool(bounded.ok[0]) and float(bounded.residual[0]) < 1e-5    # inside: reached


def test_bad_input_names_the_argument(arm3):
    skill, model, start, goal, sphere = arm3
    with pytest.raises(ValueError, match="points"):
        tm.geodesic(model, start, goal, obstacles=torch.zeros(5, 4, dtype=torch.float64))
    with pytest.raises(ValueError, match="points"):
        tm.geodesic(model, start, goal, obstacles=torch.zeros(3, 5, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="points"):
        tm.geodesic(model, start, goal, obstacles=torch.full((5, 3), float("nan"),
                                                             dtype=torch.float64))
    with pytest.raises(ValueError, match="beta"):
        ObstacleSettings(beta=1.0)
    with pytest.raises(ValueError, match="beta"):
        ObstacleSettings(beta=0.5)
    with pytest.raises(ValueError, match="shapes\\[0\\]"):
        tm.geodesic(model, start, goal,
                    obstacles=tm.Obstacles(shapes=Sphere([0.1, 0.2, 0.3], 0.1), task=skill))
    with pytest.raises(ValueError, match="task"):
        tm.Obstacles(shapes=sphere)
    with pytest.raises(ValueError, match="mode"):
        tm.Obstacles(shapes=sphere, task=skill, mode="walls")
    with pytest.raises(ValueError, match="mode"):
        tm.Obstacles(points=torch.zeros(5, 3, dtype=torch.float64), mode="fk")
    with pytest.raises(ValueError, match="radius"):
        Sphere([0.0, 0.0], -1.0)
    with pytest.raises(ValueError, match="half_extents"):
        Box([0.0, 0.0], [0.1])


def test_start_inside_an_obstacle_is_flagged_not_raised(arm3):
    skill, model, start, goal, _ = arm3
    x0 = skill.task(start[:2])
    inside = Sphere(x0, torch.tensor([0.05, 0.05], dtype=torch.float64))
    with pytest.warns(UserWarning, match="inside an obstacle"):
        res = tm.geodesic(model, start[:2], goal[:2],
                          obstacles=tm.Obstacles(shapes=inside, task=skill))
    assert bool(res.endpoint_inside.all()) and not bool(res.clear.any())
    assert torch.equal(res.path[:, 0], start[:2])
    with pytest.warns(UserWarning, match="inside an obstacle"):
        res = tm.geodesic(model, start[:2], goal[:2], obstacles=start[:2, None])
    assert bool(res.endpoint_inside.all()) and not bool(res.clear.any())


# ------------------------------------------------------------------ the one obstacle argument
def test_obstacles_spec_checks_its_fields_at_construction():
    pts = torch.zeros(4, 3, dtype=torch.float64)
    sphere = Sphere([0.0, 0.0], 0.1)
    spec = tm.Obstacles(points=pts)
    assert spec.kind == "points" and spec.task_map is None and spec.links == "auto"
    assert tm.Obstacles(shapes=sphere, task=lambda q: q[:, :2]).shapes == (sphere,)
    assert tm.Obstacles(shapes=[sphere], task=lambda q: q).kind == "fk"
    cases = [
        (dict(), "points, shapes"),
        (dict(points=pts, shapes=[sphere]), "points, shapes"),
        (dict(points=pts.long()), "points"),
        (dict(points=torch.zeros(3, dtype=torch.float64)), "points"),
        (dict(points=torch.zeros(0, 3, dtype=torch.float64)), "points"),
        (dict(points=torch.full((2, 3), float("inf"), dtype=torch.float64)), "points"),
        (dict(shapes=[]), "shapes"),
        (dict(shapes=[sphere, "ball"], task=len), "shapes\\[1\\]"),
        (dict(shapes=[sphere]), "task"),
        (dict(shapes=[sphere], task=3), "task"),
        (dict(points=pts, mode="box"), "mode"),
        (dict(points=pts, mode="fk"), "mode"),
        (dict(points=pts, clearance=0.0), "clearance"),
        (dict(points=pts, clearance=float("nan")), "clearance"),
        (dict(points=pts, clearance=True), "clearance"),
        (dict(shapes=[sphere], task=len, links="elbow"), "links"),
        (dict(shapes=[sphere], task=len, links=[1, 2]), "links"),
        (dict(shapes=[sphere], task=len, link_radius=-0.1), "link_radius"),
        (dict(points=pts, links="all"), "links"),
        (dict(points=pts, settings={"beta": 2.0}), "settings"),
    ]
    for kwargs, name in cases:
        with pytest.raises(ValueError, match=name):
            tm.Obstacles(**kwargs)
    with pytest.raises(ValueError, match="clearance"):
        spec.replace(clearance=-1.0)                       # a copy is checked again


def test_old_obstacle_keywords_raise_a_type_error_with_the_new_spelling():
    model, a = plane_model()
    start, goal, mid = plane_query(a)
    old = dict(obstacle_mode="points", task=lambda q: q, obstacle_settings=ObstacleSettings(),
               clearance=0.1, link_points="tip", link_radius=0.01)
    new = dict(obstacle_mode="mode", task="task", obstacle_settings="settings",
               clearance="clearance", link_points="links", link_radius="link_radius")
    for key, value in old.items():
        with pytest.raises(TypeError, match=f"{key}=.*tm.Obstacles\\(.*{new[key]}="):
            tm.geodesic(model, start, goal, obstacles=mid[None], **{key: value})
        with pytest.raises(TypeError, match=f"{key}="):
            tm.geodesic(model, start, goal, **{key: value})          # without obstacles too
    with pytest.raises(TypeError, match="obstacle_options=.*tm.Obstacles"):
        tm.ManifoldController(model, obstacles=mid[None], obstacle_options={"clearance": 0.1})
    # task-space shapes need their task map: a TypeError that shows the spelling
    with pytest.raises(TypeError, match="tm.Obstacles\\(shapes=.*task="):
        tm.geodesic(model, start, goal, obstacles=[Sphere(mid, 0.1)])
    with pytest.raises(TypeError, match="tm.Obstacles"):
        tm.geodesic(model, start, goal, obstacles="a wall")


def test_a_tensor_of_points_is_the_same_as_obstacles_of_points():
    model, a = plane_model()
    start, goal, mid = plane_query(a)
    raw = tm.geodesic(model, start, goal, num_points=15, obstacles=mid[None])
    spec = tm.geodesic(model, start, goal, num_points=15, obstacles=tm.Obstacles(points=mid[None]))
    assert isinstance(raw, tm.ConstrainedGeodesicResult)
    assert torch.equal(raw.path, spec.path) and torch.equal(raw.clear, spec.clear)
    # the clearance of the spec: the path keeps 0.3 from the point, the default less
    wide = tm.geodesic(model, start, goal, num_points=15,
                       obstacles=tm.Obstacles(points=mid[None], clearance=0.3))
    assert bool(wide.clear.all()) and float(wide.min_clearance) >= 0.3
    assert float(wide.clearance) == 0.3 and float(spec.clearance) == model.mean_nearest_distance


def test_obstacle_solver_bends_the_free_solvers_path():
    """The obstacle solver is built on the free one: its ``unconstrained`` is exactly the free
    geodesic, and the free solver's module knows nothing of obstacles."""
    import ast
    import importlib
    import inspect

    free_module = importlib.import_module("torchmanifold.planning.geodesic")
    model, a = plane_model()
    start, goal, mid = plane_query(a)
    free = tm.geodesic(model, start, goal, num_points=15)
    res = tm.geodesic(model, start, goal, num_points=15, obstacles=tm.Obstacles(points=mid[None]))
    assert type(free) is tm.GeodesicResult and not hasattr(free, "unconstrained")
    assert torch.equal(res.unconstrained, free.path)
    assert torch.equal(res.iterations, free.iterations)
    tree = ast.parse(inspect.getsource(free_module))
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | {
        a.arg for n in ast.walk(tree) if isinstance(n, ast.arguments) for a in n.args + n.kwonlyargs}
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not [x for x in names | modules if x and "obstacle" in x.lower()]


def test_given_initial_paths_are_optimised_or_kept():
    model, a = plane_model()
    start, goal, _ = plane_query(a)
    line = straight_line(start, goal, 9)
    bent = line.clone()
    bent[:, 1:-1] += 0.05 * torch.sin(torch.linspace(0, 3.14159, 9, dtype=torch.float64))[1:-1, None] \
        * (a[:, 1] / a[:, 1].norm())
    kept = tm.geodesic(model, start, goal, initial=bent, max_iter=0)
    assert torch.equal(kept.path, bent) and kept.path.shape == (1, 9, 3)
    tight = tm.geodesic(model, start, goal, initial=bent)
    assert torch.allclose(tight.path, line, atol=1e-6)          # the plane's geodesic: the line
    with pytest.raises(ValueError, match="initial"):
        tm.geodesic(model, start, goal, initial=bent[:, :, :2])
    with pytest.raises(ValueError, match="initial"):
        tm.geodesic(model, goal, start, initial=bent)            # ends not start and goal
