"""Joint limits on the manifold: a planted kink with known constrained projections and geodesics.

The planted model has the same tangent line everywhere, along (1, 1) (or the plane spanned by
(1, 0, 1) and (0, 1, 0) in 3-D), and the bound q_z <= 1. Its set with limits is the line of
optima q_z = q_x up to the bound, continued along the bound: {(t, min(t, 1))} — a kink at
(1, 1), the shape of a skill whose optimum saturates a joint limit.
"""
import math
import warnings

import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold.limits import (JointLimitWarning, at_limit, box_step, check_limits,
                                           limit_violation)


def kink_model(dim: int = 2, dtype=torch.float64):
    """(model, lower, upper): D = 2 (d = 1) or D = 3 (d = 2, with a free middle coordinate)."""
    g = torch.Generator().manual_seed(0)
    t = torch.linspace(-2, 3, 26, dtype=torch.float64)
    if dim == 2:
        a = torch.tensor([[1.0], [1.0]], dtype=torch.float64) / math.sqrt(2)
        anchors = torch.stack([t, t.clamp(max=1.0)], 1)
    else:
        a = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]], dtype=torch.float64)
        a[:, 0] /= math.sqrt(2)
        y = torch.linspace(-1, 1, 5, dtype=torch.float64)
        tt, yy = torch.meshgrid(t, y, indexing="ij")
        anchors = torch.stack([tt, yy, tt.clamp(max=1.0)], -1).reshape(-1, 3)
    d = a.shape[1]
    centres = torch.randn(6, dim, generator=g, dtype=torch.float64)
    theta = a[:, :, None].expand(dim, d, 6).clone()
    lower = torch.full((dim,), -10.0, dtype=torch.float64)
    upper = torch.full((dim,), 10.0, dtype=torch.float64)
    upper[-1] = 1.0
    model = tm.TangentSpaceModel(centres, 50.0, d, anchors, theta=theta, mean_edge_length=0.2,
                                 lower=lower, upper=upper).to(dtype)
    return model, lower.to(dtype), upper.to(dtype)


def on_kink(q: torch.Tensor) -> torch.Tensor:
    """Distance of (…, D) states to the kinked set (x, …, min(x, 1)) along the last coordinate
    (the set is a graph over the first one)."""
    return (q[..., -1] - q[..., 0].clamp(max=1.0)).abs()


def kink_projection(q: torch.Tensor) -> torch.Tensor:
    """The exact closest point of the kinked set: the closer of the diagonal part (x = z <= 1)
    and the face part (z = 1, x >= 1); the middle coordinate (3-D) is free."""
    x, z = q[:, 0], q[:, -1]
    m = ((x + z) / 2).clamp(max=1.0)
    diag = torch.stack([m, m], 1)
    face = torch.stack([x.clamp(min=1.0), torch.ones_like(x)], 1)
    xz = torch.stack([x, z], 1)
    best = torch.where(((diag - xz).norm(dim=1) <= (face - xz).norm(dim=1))[:, None], diag, face)
    if q.shape[1] == 2:
        return best
    return torch.stack([best[:, 0], q[:, 1], best[:, 1]], 1)


def test_box_step_stops_at_the_bounds_and_drops_outward_moves():
    lo = torch.tensor([-1.0, -1.0], dtype=torch.float64)
    hi = torch.tensor([1.0, 1.0], dtype=torch.float64)
    q = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.5, 0.5]], dtype=torch.float64)
    move = torch.tensor([[2.0, 1.0], [1.0, 0.3], [-0.2, 0.1]], dtype=torch.float64)
    new, hit = box_step(q, move, lo, hi, 1e-12)
    # scaled by 1/2 so that x stops exactly on its bound; the direction is kept
    assert torch.equal(new[0], torch.tensor([1.0, 0.5], dtype=torch.float64))
    # on the bound, the outward component is dropped and the rest moves in full
    assert torch.equal(new[1], torch.tensor([1.0, 0.3], dtype=torch.float64))
    assert torch.allclose(new[2], q[2] + move[2])
    assert hit.tolist() == [[True, False], [True, False], [False, False]]
    assert float(limit_violation(new, lo, hi).max()) == 0.0


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_projection_onto_the_kink_is_exact_and_idempotent(dim, dtype):
    model, lower, upper = kink_model(dim, dtype)
    pts = [[2.0, 1.5], [1.2, 0.5], [0.3, 0.9], [2.5, 0.7], [-1.0, -0.5], [1.0, 1.4]]
    q = torch.tensor(pts, dtype=dtype)
    if dim == 3:
        q = torch.stack([q[:, 0], torch.linspace(-0.5, 0.5, len(pts), dtype=dtype), q[:, 1]], 1)
    res = tm.projection(model, q)
    tol = 1e-9 if dtype == torch.float64 else 2e-5
    assert bool(res.converged.all())
    assert bool(((res.q >= lower) & (res.q <= upper)).all())
    if dtype == torch.float64:
        assert torch.allclose(res.q, kink_projection(q), atol=tol)
        assert res.at_limit.tolist() == [True, False, False, True, False, True]
    else:
        # float32: every projection is one of the two local closest points (on the diagonal or
        # on the face); (1.2, 0.5) lies almost as close to the face (0.5) as to the diagonal
        # (0.495), and its nearest training state is on the face
        assert float(on_kink(res.q).max()) < tol
        assert torch.allclose(res.q[[0, 2, 3, 4, 5]], kink_projection(q)[[0, 2, 3, 4, 5]], atol=tol)
        assert torch.allclose(res.q[1, [0, -1]], torch.tensor([1.2, 1.0]), atol=tol)
    assert torch.allclose(res.distance, (q - res.q).norm(dim=1))
    # idempotent, on the bound and off it
    again = tm.projection(model, res.q)
    assert float((again.q - res.q).abs().max()) <= (1e-8 if dtype == torch.float64 else 1e-5)
    # every waypoint of the projection paths lies within the limits
    assert float(limit_violation(res.path, lower, upper).max()) == 0.0


@pytest.mark.parametrize("dim", [2, 3])
def test_geodesic_runs_along_the_bound_past_the_kink(dim):
    model, lower, upper = kink_model(dim)
    start = torch.zeros(1, dim, dtype=torch.float64)
    goal = torch.full((1, dim), 1.0, dtype=torch.float64)
    goal[0, 0] = 3.0
    if dim == 3:
        start[0, 1], goal[0, 1] = -0.5, 0.5
    res = tm.geodesic(model, start, goal, num_points=21)
    assert bool(res.converged.all()) and bool(res.at_limit.all())
    # every waypoint on the kinked set (exactly: no waypoint cuts the corner), within the limits
    assert float(on_kink(res.path).max()) < 1e-9
    assert float(limit_violation(res.path, lower, upper).max()) == 0.0
    assert float(limit_violation(res.initial, lower, upper).max()) == 0.0
    assert float(res.manifold_error.max()) < 1e-9
    # the waypoints move monotonically from start to goal, and the path's length is that of the
    # kinked set (√2 + 2 in the x-z plane, less what the one segment across the kink cuts)
    assert bool((res.path[0, 1:, 0] > res.path[0, :-1, 0]).all())
    kinked = math.hypot(math.sqrt(2) + 2, 1.0) if dim == 3 else math.sqrt(2) + 2
    assert kinked - 0.05 < float(res.length) <= kinked + 1e-9
    # from the straight line (which touches the bound only at the goal) to the same kinked path
    straight = tm.geodesic(model, start, goal, num_points=21, init="straight")
    assert float(limit_violation(straight.path, lower, upper).max()) == 0.0
    assert bool(straight.at_limit.all()) and bool(straight.converged.all())
    assert float(on_kink(straight.path).max()) < 1e-9


def test_bounded_model_plans_exactly_like_an_unbounded_one_off_the_limits():
    from .conftest import plane_model

    model, a = plane_model()
    wide = tm.TangentSpaceModel(model.centres, model.sigma, 2, model.anchors, theta=model.theta,
                                mean_edge_length=0.2, lower=torch.full((3,), -100.0),
                                upper=torch.full((3,), 100.0))
    g = torch.Generator().manual_seed(0)
    start = (a @ torch.randn(2, 4, generator=g, dtype=torch.float64)).T
    goal = (a @ torch.randn(2, 4, generator=g, dtype=torch.float64)).T
    r1, r2 = tm.geodesic(model, start, goal), tm.geodesic(wide, start, goal)
    assert torch.equal(r1.path, r2.path) and not bool(r2.at_limit.any())
    q = torch.randn(5, 3, generator=g, dtype=torch.float64)
    assert torch.equal(tm.project(model, q), tm.project(wide, q))


def test_obstacle_paths_stay_within_the_limits():
    model, lower, upper = kink_model(2)
    start = torch.tensor([[0.0, 0.0], [0.2, 0.2]], dtype=torch.float64)
    goal = torch.tensor([[3.0, 1.0], [2.6, 1.0]], dtype=torch.float64)
    free = tm.geodesic(model, start, goal, num_points=21)
    # an obstacle point on each path's face part, where the path can only go round it outwards
    # — past the bound — or stay
    obstacle = free.path[:, 14:15].clone()
    res = tm.geodesic(model, start, goal, num_points=21, obstacles=obstacle)
    assert float(limit_violation(res.path, lower, upper).max()) == 0.0
    assert bool(res.at_limit.all())
    with pytest.raises(ValueError, match="start"):
        tm.geodesic(model, torch.tensor([[0.0, 1.5]], dtype=torch.float64), goal[:1])
    with pytest.raises(ValueError, match="start"):
        tm.projection(model, goal[:1], start=torch.tensor([[0.0, 1.5]], dtype=torch.float64))


def test_rollouts_stay_within_the_limits_and_flag_them():
    model, lower, upper = kink_model(2)
    ctrl = tm.ManifoldController(model, duration=1.0)
    start = torch.tensor([[0.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[3.0, 1.0]], dtype=torch.float64)
    res = tm.rollout(ctrl, start, goal, dt=0.01)
    assert float(limit_violation(res.states, lower, upper).max()) == 0.0
    assert bool(res.at_limit.all()) and bool(ctrl.at_limit.all())
    assert not bool(res.clamped.any())                 # the controller kept its own commands in
    assert float(res.final_error.max()) < 1e-2

    class Push:                                         # a controller that ignores the limits
        settings = type("S", (), {"duration": 0.2})()

        def reset(self, start, goal, t=0.0):
            pass

        def step(self, q, t, dt):
            return torch.tensor([[1.0, 10.0]], dtype=q.dtype).expand_as(q)

    res = tm.rollout(Push(), start, goal, dt=0.01, lower=lower, upper=upper)
    assert float(limit_violation(res.states, lower, upper).max()) == 0.0
    assert bool(res.clamped.all()) and bool(res.at_limit.all())
    assert float(res.states[0, -1, 1]) == 1.0 and float(res.states[0, -1, 0]) > 0.1


def test_limits_in_the_model_checkpoint_and_the_fit(tmp_path):
    model, lower, upper = kink_model(2)
    back = tm.TangentSpaceModel.load(model.save(tmp_path / "m.pt"))
    assert torch.equal(back.lower, lower) and torch.equal(back.upper, upper)
    # a checkpoint written before limits existed (format 1, no limits) loads unbounded
    ckpt = model.checkpoint()
    ckpt["format_version"] = 1
    del ckpt["lower"], ckpt["upper"]
    torch.save(ckpt, tmp_path / "old.pt")
    old = tm.TangentSpaceModel.load(tmp_path / "old.pt")
    assert old.lower is None and old.upper is None and not old.bounded
    # the fit: the limits of a raw tensor by keyword, one warning naming the joint at a limit
    t = torch.linspace(-1.0, 2.0, 40, dtype=torch.float64)
    q = torch.stack([t, t.clamp(max=1.0), 0.3 * t], 1)
    lo, hi = torch.full((3,), -5.0, dtype=torch.float64), torch.tensor([5.0, 1.0, 5.0],
                                                                        dtype=torch.float64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fitted = tm.fit_manifold(q, d=1, num_kernels=5, lower=lo, upper=hi)
    limit_warnings = [w for w in caught if issubclass(w.category, JointLimitWarning)]
    assert len(limit_warnings) == 1
    text = str(limit_warnings[0].message)
    assert "14 of 40 training states" in text and "1: 14" in text and "one-sided" in text
    assert torch.equal(fitted.upper, hi)
    with warnings.catch_warnings():
        warnings.simplefilter("error", JointLimitWarning)
        tm.fit_manifold(q, d=1, num_kernels=5, lower=lo - 1, upper=hi + 1)     # off the limits
    with pytest.raises(ValueError, match="outside the joint limits"):
        tm.fit_manifold(q, d=1, num_kernels=5, lower=lo, upper=hi - 0.5)
    with pytest.raises(ValueError, match="both joint limits or neither"):
        check_limits(lo, None, 3)
    with pytest.raises(ValueError, match="lower < upper"):
        check_limits(hi, lo, 3)
    with pytest.raises(ValueError, match=r"lower: expected \(2,\) joint limits"):
        tm.TangentSpaceModel(model.centres, 1.0, 1, model.anchors, lower=lo, upper=hi)
    assert at_limit(q, lo, hi).any(-1).sum() == 14
