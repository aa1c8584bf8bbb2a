"""Executable obstacle paths: an explicit clearance, checked on the continuous path and
on every link, smooth detours, joint limits — the done-when criteria on arm3_weighted (100
training states, d = 2, K = 10; 20 queries whose unconstrained geodesic runs through an obstacle
point placed at its middle waypoint) and the pieces they rest on."""
import copy
import math

import pytest
import torch

import torchmanifold as tm
from torchmanifold.experiments.geodesic_accuracy import waypoint_rmse
from torchmanifold.planning.obstacles.links import link_chain
from torchmanifold.planning.obstacles import ObstacleSettings, Sphere, path_clearance
from torchmanifold.planning.obstacles.shapes import Box, segment_point_distance

from .conftest import plane_model


def sharpest_turn(path: torch.Tensor) -> torch.Tensor:
    """(B, T, X) -> (B,) the largest angle between consecutive segments, degrees."""
    d = path[:, 1:] - path[:, :-1]
    cos = (d[:, 1:] * d[:, :-1]).sum(-1) / (d[:, 1:].norm(dim=-1) * d[:, :-1].norm(dim=-1))
    return torch.rad2deg(torch.acos(cos.clamp(-1.0, 1.0))).amax(-1)


# ---------------------------------------------------------------------------- pieces
def test_segment_distances_are_exact():
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(2, 6, 5, 3, generator=g, dtype=torch.float64)
    o = torch.randn(6, 5, 3, generator=g, dtype=torch.float64)
    dist, t = segment_point_distance(a, b, o)
    tau = torch.linspace(0, 1, 4001, dtype=torch.float64)
    dense = a[..., None, :] + tau[:, None] * (b - a)[..., None, :]
    brute = (dense - o[..., None, :]).norm(dim=-1)
    assert torch.allclose(dist, brute.amin(-1), atol=1e-6)
    assert bool((dist <= brute.amin(-1) + 1e-12).all()) and bool(((t >= 0) & (t <= 1)).all())
    for shape in (Sphere(torch.tensor([0.1, -0.2, 0.3]), 0.4),
                  Box(torch.tensor([0.1, -0.2, 0.3]), torch.tensor([0.3, 0.2, 0.5]))):
        sd, _ = shape.segment_distance(a, b)
        brute = shape.signed_distance(dense.reshape(6, -1, 3)).reshape(6, 5, -1).amin(-1)
        assert bool((sd <= brute + 1e-9).all()) and float((brute - sd).max()) < 1e-3


def test_default_clearance_is_stored_with_the_model_and_old_checkpoints_recompute_it(tmp_path):
    x = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 0.0, 0.0]],
                     dtype=torch.float64)
    model, _ = plane_model()
    model = tm.TangentSpaceModel(model.centres, model.sigma, 2, x, theta=model.theta,
                                 mean_edge_length=0.5)
    # nearest others: 1, 1, 2 (the duplicate is skipped), 2
    assert model.mean_nearest_distance == pytest.approx(1.5)
    path = model.save(tmp_path / "m.pt")
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["nearest_distance"] == pytest.approx(1.5)
    assert tm.TangentSpaceModel.load(path).mean_nearest_distance == pytest.approx(1.5)
    del ckpt["nearest_distance"]                      # a checkpoint written before it was stored
    torch.save(ckpt, tmp_path / "old.pt")
    old = tm.TangentSpaceModel.load(tmp_path / "old.pt")
    assert math.isnan(old._nearest) and old.mean_nearest_distance == pytest.approx(1.5)
    fresh = copy.deepcopy(model)
    fresh.load_state_dict(model.state_dict())
    assert fresh.mean_nearest_distance == pytest.approx(1.5)


def test_a_segment_across_a_point_is_not_clear_although_its_waypoints_are():
    model, a = plane_model()
    start = (a @ torch.tensor([-1.0, 0.0], dtype=torch.float64))[None]
    goal = (a @ torch.tensor([1.0, 0.0], dtype=torch.float64))[None]
    path = torch.stack([start, goal], 1)                        # one segment, two far waypoints
    mid = 0.5 * (start + goal)
    clear, low, req = path_clearance(model, path, tm.Obstacles(points=mid, clearance=0.1))
    assert not bool(clear) and float(low) < 1e-12 and float(req) == pytest.approx(0.1)
    off = mid + 0.3 * torch.linalg.qr(a, mode="complete")[0][:, 2]         # off the plane
    clear, low, _ = path_clearance(model, path, tm.Obstacles(points=off, clearance=0.1))
    assert bool(clear) and float(low) == pytest.approx(0.3)


def test_the_continuous_check_is_strict_at_the_margin_between_waypoints_and_at_the_ends():
    """At the NAO ball's scale (radius 1.5 cm, margin 5 mm, the task point = the state): a
    segment whose closest approach, between its far waypoints, is 1 µm under the clearance is
    not clear and 1 µm over it clear — fk mode (the closest approach at a sampled pose) and
    points mode (exact, anywhere on the segment); a fixed end 1 µm inside the margin is not
    clear either, and the solver flags it (``endpoint_inside``, ``clear`` False)."""
    model, _ = plane_model()
    radius, margin, eps = 0.015, 0.005, 1e-6
    ball = Sphere(torch.zeros(3, dtype=torch.float64), radius)

    def segment(off, lo=-0.05, hi=0.05):
        """One segment along x at distance off from the origin: (1, 2, 3)."""
        return torch.tensor([[[lo, off, 0.0], [hi, off, 0.0]]], dtype=torch.float64)

    def fk(path):
        return path_clearance(model, path, tm.Obstacles(shapes=[ball], mode="fk", task=lambda q: q,
                                                        clearance=margin))

    for sign in (-1.0, 1.0):
        path = segment(radius + margin + sign * eps)
        ends = (path[0].norm(dim=-1) - radius).min()
        assert float(ends) > 5 * margin                  # the waypoints are far from the ball
        clear, low, req = fk(path)
        assert bool(clear) == (sign > 0) and float(req) == margin
        assert float(low) == pytest.approx(margin + sign * eps, abs=1e-12)
        # points mode: closest approach at t = 0.3 of the segment, exact
        r = radius + margin
        points = tm.Obstacles(points=torch.zeros(1, 3, dtype=torch.float64), clearance=r)
        clear, low, _ = path_clearance(model, segment(r + sign * eps, -0.03, 0.07), points)
        assert bool(clear) == (sign > 0)
        assert float(low) == pytest.approx(r + sign * eps, abs=1e-12)
        # a fixed end at margin ± eps from the ball, the path leading away from it
        start = torch.tensor([radius + margin + sign * eps, 0.0, 0.0], dtype=torch.float64)
        path = torch.stack([start, start + torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)])
        clear, low, _ = fk(path[None])
        assert bool(clear) == (sign > 0)
        assert float(low) == pytest.approx(margin + sign * eps, abs=1e-12)
    inside = start - torch.tensor([2 * eps, 0.0, 0.0], dtype=torch.float64)       # margin − eps
    goal = inside + torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)
    with pytest.warns(UserWarning, match="inside an obstacle"):
        res = tm.geodesic(model, inside[None], goal[None], num_points=6,
                          obstacles=tm.Obstacles(shapes=[ball], mode="fk", task=lambda q: q,
                                                 clearance=margin))
    assert bool(res.endpoint_inside[0]) and not bool(res.clear[0])


def test_sample_draws_on_the_shape_device_and_is_the_same_everywhere():
    s = Sphere(torch.tensor([0.1, 0.2, 0.3]), 0.5)
    one = s.sample(7, torch.Generator().manual_seed(3))
    two = s.sample(7, torch.Generator().manual_seed(3))
    assert one.device == s.device and torch.equal(one, two)
    assert bool((s.signed_distance(one) <= 1e-9).all())
    if torch.cuda.is_available():
        c = Sphere(torch.tensor([0.1, 0.2, 0.3], device="cuda"), 0.5)
        on = c.sample(7, torch.Generator().manual_seed(3))
        assert on.device.type == "cuda" and torch.allclose(on.cpu(), one)
        b = Box(torch.zeros(3, device="cuda"), torch.ones(3, device="cuda"))
        assert b.sample(5, torch.Generator().manual_seed(0)).device.type == "cuda"


def test_clearance_and_link_arguments_are_checked():
    model, a = plane_model()
    start = (a @ torch.tensor([-1.0, 0.0], dtype=torch.float64))[None]
    goal = (a @ torch.tensor([1.0, 0.0], dtype=torch.float64))[None]
    pts = 0.5 * (start + goal)
    for bad in (-1.0, 0.0, float("nan"), "far"):
        with pytest.raises(ValueError, match="clearance"):
            tm.geodesic(model, start, goal, obstacles=tm.Obstacles(points=pts, clearance=bad))
    with pytest.raises(TypeError, match="clearance"):
        tm.geodesic(model, start, goal, clearance=0.1)          # the old keyword
    with pytest.raises(TypeError, match="clearance"):
        ObstacleSettings(clearance=0.1)                         # the spec's, not a setting
    skill = tm.load_skill("arm3_weighted")
    sphere = Sphere([0.5, 0.5], 0.05)
    q = torch.zeros(1, 3, dtype=torch.float64) + 0.3
    arm = tm.fit_manifold(skill.dataset(100, seed=0, progress=False), d=2, num_kernels=10, seed=0)
    with pytest.raises(ValueError, match="links"):
        tm.Obstacles(shapes=sphere, task=skill, links="elbow")
    with pytest.raises(ValueError, match="link_radius"):
        tm.geodesic(arm, q, q + 0.1,
                    obstacles=tm.Obstacles(shapes=sphere, task=skill, link_radius=[0.1, 0.2]))
    with pytest.raises(ValueError, match="links"):
        tm.geodesic(arm, q, q + 0.1,
                    obstacles=tm.Obstacles(shapes=sphere, task=skill.task, links="all"))


def test_margin_is_the_fk_clearance():
    """``ObstacleSettings.margin`` (the default) and ``Obstacles.clearance`` give the same fk
    plan."""
    skill = tm.load_skill("arm3_weighted")
    arm = tm.fit_manifold(skill.dataset(100, seed=0, progress=False), d=2, num_kernels=10, seed=0)
    q = arm.anchors[[3, 40]]
    free = tm.geodesic(arm, q[:1], q[1:], num_points=12)
    x = skill.task(free.path[0])
    sphere = Sphere(x[6], 0.04)
    one = tm.geodesic(arm, q[:1], q[1:], num_points=12, obstacles=tm.Obstacles(
        shapes=sphere, task=skill, settings=ObstacleSettings(margin=0.02)))
    two = tm.geodesic(arm, q[:1], q[1:], num_points=12,
                      obstacles=tm.Obstacles(shapes=sphere, task=skill, clearance=0.02))
    assert torch.equal(one.path, two.path) and float(one.clearance) == pytest.approx(0.02)


# ---------------------------------------------------------------------------- the study
def blocked_study(skill, model, data, n=20, seed=1):
    """n training-state pairs with geodesics longer than 4 r; the obstacle point: waypoint 10."""
    g = torch.Generator().manual_seed(seed)
    i = torch.randint(0, len(data), (4 * n,), generator=g)
    j = torch.randint(0, len(data), (4 * n,), generator=g)
    free = tm.geodesic(model, data.q[i], data.q[j], num_points=20)
    keep = (free.length > 4 * model.mean_nearest_distance) & free.converged
    idx = keep.nonzero()[:n, 0]
    assert len(idx) == n
    start, goal = data.q[i][idx], data.q[j][idx]
    return start, goal, free.path[idx][:, 10:11]


@pytest.fixture(scope="module")
def arm3_study():
    skill = tm.load_skill("arm3_weighted")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    start, goal, point = blocked_study(skill, model, data)
    runs = {}
    for t in (20, 80):
        free = tm.geodesic(model, start, goal, num_points=t)
        res = tm.geodesic(model, start, goal, num_points=t, obstacles=point)
        runs[t] = (free, res)
    return skill, model, start, goal, point, runs


def test_study_clears_the_whole_continuous_path_by_the_default_clearance(arm3_study):
    skill, model, start, goal, point, runs = arm3_study
    free, res = runs[20]
    r = model.mean_nearest_distance
    assert torch.allclose(res.clearance, torch.full_like(res.clearance, r))
    # every unconstrained path runs through its point
    assert bool((path_clearance(model, free.path, point)[1] < 1e-9).all())
    # the continuous path, measured independently: 64 points on every segment
    tau = torch.linspace(0, 1, 65, dtype=torch.float64)
    dense = res.path[:, :-1, None] + tau[:, None] * (res.path[:, 1:] - res.path[:, :-1])[:, :, None]
    dist = (dense - point[:, :, None]).norm(dim=-1).flatten(1).amin(-1)
    ok = dist >= r * (1 - 1e-9)
    assert int(ok.sum()) >= 19 and bool((res.clear == ok).all())
    assert torch.allclose(res.min_clearance, dist, atol=1e-4 * r)
    assert torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal)


@pytest.mark.integration
def test_study_waypoints_stay_on_the_learnt_manifold(arm3_study):
    skill, model, start, goal, point, runs = arm3_study
    free, res = runs[20]
    g = torch.Generator().manual_seed(0)
    rmse = waypoint_rmse(skill, res.path, g)[0]
    base = waypoint_rmse(skill, free.path, g)[0]
    assert float(rmse.nanmean()) <= 2 * float(base.nanmean()) + 1e-3
    assert float(res.manifold_error.max()) < 0.05


def test_study_clearance_does_not_depend_on_the_number_of_waypoints(arm3_study):
    *_, runs = arm3_study
    low20, low80 = runs[20][1].min_clearance, runs[80][1].min_clearance
    assert bool(runs[80][1].clear.sum() >= 19)
    ratio = low80 / low20
    assert float((ratio - 1).abs().max()) <= 0.10, ratio


def test_study_detours_are_smooth_and_short(arm3_study):
    skill, model, start, goal, point, runs = arm3_study
    free, res = runs[20]
    task = skill.task(res.path.reshape(-1, 3)).reshape(len(start), 20, 2)
    assert float(sharpest_turn(res.path).max()) <= 30.0
    assert float(sharpest_turn(task).max()) <= 30.0
    ratio = res.length / free.length
    assert bool((ratio >= 1).all()) and float(ratio.median()) < 1.1
    assert bool((res.smooth_iterations > 0).all())


def test_constrained_waypoints_keep_the_joint_limits(arm3_study):
    """Limits that cut into the detours (each query's box around its unconstrained path): every
    constrained waypoint stays within them, where the same detours without limits leave them."""
    skill, model, start, goal, point, runs = arm3_study
    _, res = runs[20]
    lo = res.unconstrained.min(1).values - 1e-3                    # (B, D) per query
    hi = res.unconstrained.max(1).values + 1e-3
    out_of_box = ((res.path < lo[:, None]) | (res.path > hi[:, None])).flatten(1).any(-1)
    picks = out_of_box.nonzero()[:3, 0]
    assert len(picks) >= 2
    for i in picks.tolist():
        bounded = copy.deepcopy(model).set_limits(lo[i], hi[i])
        out = tm.geodesic(bounded, start[i:i + 1], goal[i:i + 1], num_points=20,
                          obstacles=point[i])
        assert bool(((out.path >= lo[i]) & (out.path <= hi[i])).all())
        assert bool(out.at_limit.all())
        assert torch.equal(out.path[:, 0], start[i:i + 1])
        assert bool(torch.isfinite(out.path).all())
        # the box may leave no room for the full clearance: then it says so
        assert bool(out.clear) == bool(out.min_clearance >= out.clearance)


# ---------------------------------------------------------------------------- fk, all links
def test_fk_all_links_a_link_across_a_sphere_is_not_clear_and_then_planned_clear():
    """KUKA (kuka_tray, d = 3): a ball on the forearm (link4 -> link5) of the middle pose, far
    from the tip's path. (On the planar arm a ball inside the sector a link sweeps about its
    joint cannot be passed on the learnt manifold, whose pose is a function of the tip's: there
    the planner reports it not clear.)"""
    skill = tm.load_skill("kuka_tray")
    data = skill.dataset(500, seed=0, progress=False)
    model = tm.fit_manifold(data, d=3, num_kernels=20, seed=0)
    start, goal = data.q[[3]], data.q[[57]]
    free = tm.geodesic(model, start, goal, num_points=20)
    chain = link_chain(skill, start)
    assert chain.names == ["base", "link2", "link3", "link4", "link5", "link6", "tip"]
    pts = chain(free.path[0])                                   # (T, P, 3) base ... tip
    sphere = Sphere(0.5 * (pts[10, 3] + pts[10, 4]), 0.03)
    tip_clear, tip_low, _ = path_clearance(model, free.path,
                                           tm.Obstacles(shapes=sphere, task=skill, links="tip"))
    all_clear, all_low, _ = path_clearance(model, free.path, tm.Obstacles(shapes=sphere, task=skill))
    assert bool(tip_clear) and float(tip_low) > 0.1             # the tip passes far from it
    assert not bool(all_clear) and float(all_low) < 0           # the forearm crosses it
    res = tm.geodesic(model, start, goal, num_points=20,
                      obstacles=tm.Obstacles(shapes=sphere, task=skill))
    assert bool(res.clear) and float(res.min_clearance) >= 0.01
    assert torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal)
    # checked independently: every link of 100 poses per segment keeps 0.01 (less the
    # check's resolution, a robot point moves at most 2.5 mm between the planner's poses)
    tau = torch.linspace(0, 1, 101, dtype=torch.float64)
    dense = (res.path[0, :-1, None] + tau[:, None] * (res.path[0, 1:] - res.path[0, :-1])[:, None])
    p = chain(dense.reshape(-1, 7))
    sd = sphere.segment_distance(p[None, :, :-1].flatten(1, 2), p[None, :, 1:].flatten(1, 2))[0]
    assert float(sd.min()) >= 0.01 - 2.5e-3
    assert bool(((res.path >= model.lower) & (res.path <= model.upper)).all())
    task = skill.task(res.path[0])
    assert float(sharpest_turn(res.path).max()) <= 30
    assert float(sharpest_turn(task[None]).max()) <= 30


def test_points_mode_with_shapes_keeps_the_task_point_out_of_the_sphere():
    """Sparse samples leave gaps a path could pass through in task space: clear means the task
    point of the whole continuous path stays outside the sphere too."""
    skill = tm.load_skill("arm3_weighted")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    start, goal = data.q[[3, 8]], data.q[[57, 61]]
    free = tm.geodesic(model, start, goal, num_points=20)
    x = skill.task(free.path.reshape(-1, 3)).reshape(2, 20, 2)
    sphere = Sphere(x[:, 10], torch.tensor([0.05, 0.05], dtype=torch.float64))
    tau = torch.linspace(0, 1, 101, dtype=torch.float64)

    def task_sd(path):
        dense = path[:, :-1, None] + tau[:, None] * (path[:, 1:] - path[:, :-1])[:, :, None]
        return sphere.signed_distance(skill.task(dense.reshape(-1, 3)).reshape(2, -1, 2)).amin(-1)

    # 6 samples: the state-space points alone could be passed with the task point inside the
    # sphere; such a path is never reported clear
    sparse = tm.geodesic(model, start, goal, num_points=20, obstacles=tm.Obstacles(
        shapes=sphere, mode="points", task=skill, settings=ObstacleSettings(num_samples=6),
        clearance=0.01))
    sd = task_sd(sparse.path)
    assert torch.allclose(sparse.task_clearance, sd, atol=2e-3)
    assert bool((~sparse.clear | (sd >= -1e-4)).all())
    # the default samples and clearance: planned clear, task point outside the sphere along
    # the whole path
    res = tm.geodesic(model, start, goal, num_points=20,
                      obstacles=tm.Obstacles(shapes=sphere, mode="points", task=skill))
    sd = task_sd(res.path)
    assert bool(res.clear.all()) and bool((sd >= -1e-4).all())
    assert bool((res.task_clearance >= -1e-9).all())
