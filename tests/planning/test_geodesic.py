import copy
import math

import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold.evaluation import subspace_sine
from torchmanifold.planning.steps import residual_jacobian, segment_residuals, straight_line
from torchmanifold.planning.frames import tangent_frames

from .conftest import plane_model


def on_plane(a: torch.Tensor, n: int, seed: int, scale: float = 1.5) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (a @ (scale * torch.randn(a.shape[1], n, generator=g, dtype=a.dtype))).T


def sphere_queries(n: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    v = torch.randn(2 * n, 3, generator=g, dtype=torch.float64)
    v[:, 2] = v[:, 2].abs() + 1.0           # well inside the cap z > 0.2
    v = v / v.norm(dim=1, keepdim=True)
    return v[:n], v[n:]


@pytest.mark.parametrize("init", ["algorithm1", "straight"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_plane_geodesic_is_the_evenly_spaced_segment(init, dtype):
    model, a = plane_model()
    model = model.to(dtype)
    start, goal = on_plane(a, 6, 1).to(dtype), on_plane(a, 6, 2).to(dtype)
    res = tm.geodesic(model, start, goal, num_points=15, init=init)
    assert res.path.dtype == dtype and res.path.shape == (6, 15, 3)
    line = straight_line(start, goal, 15)
    tol = 1e-9 if dtype == torch.float64 else 1e-4
    assert torch.allclose(res.path, line, atol=tol * 10)
    assert bool(res.converged.all())
    assert torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal)
    assert torch.allclose(res.length, (goal - start).norm(dim=1), rtol=tol)
    assert bool((res.manifold_error < tol).all())


def test_plane_geodesic_pulls_a_bent_start_back_into_the_plane():
    model, a = plane_model()
    start, goal = on_plane(a, 3, 1), on_plane(a, 3, 2)
    normal = torch.linalg.qr(a, mode="complete")[0][:, 2]
    from torchmanifold.planning.geodesic import GeodesicSettings, optimise_path
    bent = straight_line(start, goal, 12)
    bent[:, 1:-1] += 0.3 * torch.sin(torch.linspace(0, math.pi, 12, dtype=torch.float64))[1:-1, None] * normal
    path, converged, _ = optimise_path(model, bent, GeodesicSettings(num_points=12))
    assert bool(converged.all())
    assert torch.allclose(path, straight_line(start, goal, 12), atol=1e-8)


def test_cylinder_geodesic_length_matches_the_unrolled_distance(cylinder_model):
    g = torch.Generator().manual_seed(3)
    n = 20
    phi = torch.rand(2, n, generator=g, dtype=torch.float64) * 2.2 + 0.45
    z = torch.rand(2, n, generator=g, dtype=torch.float64) * 1.1 + 0.2
    start = torch.stack([phi[0].cos(), phi[0].sin(), z[0]], 1)
    goal = torch.stack([phi[1].cos(), phi[1].sin(), z[1]], 1)
    true = ((phi[0] - phi[1]) ** 2 + (z[0] - z[1]) ** 2).sqrt()
    res = tm.geodesic(cylinder_model, start, goal, num_points=30)
    assert bool(res.converged.all())
    rel = (res.length / true - 1).abs()
    assert float(rel.max()) < 0.02
    radius = res.path[..., :2].norm(dim=-1)
    assert float((radius - 1).abs().max()) < 0.02
    # the straight chord is much shorter than the surface path for wide angles: the planner
    # did follow the surface rather than cut through
    wide = (phi[0] - phi[1]).abs() > 1.5
    chord = (goal - start).norm(dim=1)
    assert bool((res.length[wide] > 1.05 * chord[wide]).all())


def test_sphere_geodesic_length_matches_the_great_circle(sphere_model):
    start, goal = sphere_queries(20, seed=1)
    # the learnt tangent planes are accurate where the queries run (else the test says nothing)
    arc = torch.linspace(0, 1, 30, dtype=torch.float64)
    slerp = start[:, None] + arc[None, :, None] * (goal - start)[:, None]
    slerp = (slerp / slerp.norm(dim=-1, keepdim=True)).reshape(-1, 3)
    true_plane = torch.linalg.svd(torch.eye(3, dtype=torch.float64) - slerp[:, :, None] * slerp[:, None])[0][..., :2]
    with torch.no_grad():
        assert float(subspace_sine(sphere_model(slerp), true_plane).max()) < 0.05
    true = torch.arccos((start * goal).sum(1).clamp(-1, 1))
    res = tm.geodesic(sphere_model, start, goal, num_points=30)
    assert bool(res.converged.all())
    assert float((res.length / true - 1).abs().max()) < 0.02
    assert float((res.path.norm(dim=-1) - 1).abs().max()) < 0.01
    # the path runs along the great circle: every waypoint lies in the plane of start, goal, 0
    normal = torch.linalg.cross(start, goal)
    normal = normal / normal.norm(dim=1, keepdim=True)
    assert float((res.path * normal[:, None]).sum(-1).abs().max()) < 0.01


def test_batched_equals_one_by_one(sphere_model):
    start, goal = sphere_queries(6, seed=2)
    batch = tm.geodesic(sphere_model, start, goal, num_points=12)
    for i in range(6):
        one = tm.geodesic(sphere_model, start[i], goal[i], num_points=12)
        assert torch.allclose(one.path[0], batch.path[i], atol=1e-9)
        assert int(one.iterations[0]) == int(batch.iterations[i])
        assert bool(one.converged[0]) == bool(batch.converged[i])


def test_float32_agrees_with_float64(sphere_model):
    start, goal = sphere_queries(5, seed=4)
    r64 = tm.geodesic(sphere_model, start, goal, num_points=15)
    model32 = copy.deepcopy(sphere_model).float()        # a copy: the fixture is shared
    r32 = tm.geodesic(model32, start.float(), goal.float(), num_points=15)
    assert sphere_model.centres.dtype == torch.float64
    assert r32.path.dtype == torch.float32 and bool(r32.converged.all())
    assert torch.allclose(r32.path.double(), r64.path, atol=2e-4)


def test_trivial_and_two_point_paths(sphere_model):
    start, goal = sphere_queries(3, seed=5)
    goal[1] = start[1]
    res = tm.geodesic(sphere_model, start, goal, num_points=10)
    assert torch.equal(res.path[1], start[1].expand(10, 3))
    assert float(res.length[1]) == 0.0 and bool(res.converged[1]) and int(res.iterations[1]) == 0
    assert bool(res.converged.all()) and int(res.iterations[0]) > 0
    two = tm.geodesic(sphere_model, start, goal, num_points=2)
    assert torch.equal(two.path[:, 0], start) and torch.equal(two.path[:, 1], goal)


def test_extrapolation_is_flagged(sphere_model):
    start, goal = sphere_queries(2, seed=6)
    far = start.clone()
    far[1] = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)   # the other pole: no data there
    res = tm.geodesic(sphere_model, far, goal, num_points=12)
    assert res.extrapolation.tolist() == [False, True]
    assert float(res.support_distance[1]) > float(res.support_distance[0])


def test_algorithm1_initial_path_follows_the_manifold(sphere_model):
    start, goal = sphere_queries(8, seed=7)
    res = tm.geodesic(sphere_model, start, goal, num_points=25, max_iter=0)
    line = straight_line(start, goal, 25)
    # the grown path hugs the sphere far better than the chord through it
    assert float((res.initial.norm(dim=-1) - 1).abs().max()) < 0.5 * float((line.norm(dim=-1) - 1).abs().max())
    assert torch.equal(res.initial[:, 0], start) and torch.equal(res.initial[:, -1], goal)
    assert not bool(res.converged.any())


def test_residual_jacobian_matches_autograd(sphere_model):
    start, goal = sphere_queries(2, seed=8)
    path = straight_line(start, goal, 7) * 1.01
    b, t, dim = path.shape
    n = t - 2
    v = tangent_frames(sphere_model, path[:, 1:-1])[..., 2:]
    r, before, after = residual_jacobian(sphere_model, path, v)
    assert torch.allclose(r, segment_residuals(sphere_model, path))

    def residuals(step):
        q = path.clone()
        q[:, 1:-1] = q[:, 1:-1] + (v @ step.reshape(b, n, 1, 1)).squeeze(-1)
        return segment_residuals(sphere_model, q)

    jac = torch.autograd.functional.jacobian(residuals, torch.zeros(b * n, dtype=torch.float64))
    jac = jac.reshape(b, t - 1, dim, b, n)
    for i in range(b):
        for s in range(t - 1):
            if s >= 1:
                assert torch.allclose(jac[i, s, :, i, s - 1], before[i, s, :, 0], atol=1e-12)
            if s <= n - 1:
                assert torch.allclose(jac[i, s, :, i, s], after[i, s, :, 0], atol=1e-12)


def test_arm3_interpolating_geodesics_stay_on_the_oracle_manifold(arm3_data, on_device):
    skill, grid, train = arm3_data
    model = tm.fit_manifold(train, d=2, num_kernels=10, seed=0)
    g = torch.Generator().manual_seed(0)
    i, j = torch.randint(0, len(grid), (2, 6), generator=g)
    res = tm.geodesic(model, grid.q[i], grid.q[j], num_points=12)
    assert bool(res.converged.all()) and not bool(res.extrapolation.any())
    # on the test's device (off the CPU: the CPU's paths)
    moved = copy.deepcopy(model)
    path = on_device(lambda a, b: tm.geodesic(moved.to(a.device), a, b, num_points=12).path,
                     grid.q[i], grid.q[j])
    torch.testing.assert_close(path, res.path, rtol=0, atol=1e-9)
    inner = res.path[:, 1:-1].reshape(-1, 3)
    sol = skill.solve(skill.task(inner))
    assert bool(sol.ok.all())
    rmse = ((inner - sol.q).pow(2).mean(-1)).reshape(6, 10).mean(-1).sqrt()
    line = straight_line(grid.q[i], grid.q[j], 12)[:, 1:-1].reshape(-1, 3)
    sol_line = skill.solve(skill.task(line))
    rmse_line = ((line - sol_line.q).pow(2).mean(-1)).reshape(6, 10).mean(-1).sqrt()
    assert float(rmse.median()) < 2e-3
    assert float(rmse.median()) < 0.25 * float(rmse_line.median())


@pytest.mark.parametrize("kwargs, match", [
    ({"start": torch.zeros(2, 4)}, "start: expected shape"),
    ({"goal": torch.zeros(3, 3, dtype=torch.float64)}, "goal: expected 2 states"),
    ({"goal": torch.zeros(2, 3, dtype=torch.float32)}, "goal: expected dtype"),
    ({"start": torch.full((2, 3), float("nan"), dtype=torch.float64)}, "start: expected finite"),
    ({"start": torch.zeros(2, 3, dtype=torch.long)}, "start: expected a float32"),
    ({"num_points": 1}, "num_points"),
    ({"init": "spline"}, "init"),
    ({"max_iter": -1}, "max_iter"),
])
def test_bad_input_is_rejected(kwargs, match):
    model, a = plane_model()
    args = {"start": on_plane(a, 2, 1), "goal": on_plane(a, 2, 2)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        tm.geodesic(model, **args)


def test_model_and_step_length_are_checked():
    with pytest.raises(ValueError, match="model: expected a TangentSpaceModel"):
        tm.geodesic("model.pt", torch.zeros(1, 3), torch.ones(1, 3))
    model, a = plane_model()
    bare = tm.TangentSpaceModel(model.centres, model.sigma, 2, model.anchors, theta=model.theta.detach())
    with pytest.raises(ValueError, match="step_length"):
        tm.geodesic(bare, on_plane(a, 1, 1), on_plane(a, 1, 2))
    res = tm.geodesic(bare, on_plane(a, 1, 1), on_plane(a, 1, 2), step_length=0.2)
    assert bool(res.converged.all())


def test_block_tridiagonal_solvers_agree_and_reject_indefinite_systems():
    from torchmanifold._linalg import block_tridiagonal, solve_block_tridiagonal

    g = torch.Generator().manual_seed(0)
    for k in (1, 2, 3, 4):
        b, n = 9, 7
        a = torch.randn(b, n, k, k, generator=g, dtype=torch.float64)
        diag = a @ a.transpose(-1, -2) + 3 * k * torch.eye(k, dtype=torch.float64)
        upper = torch.randn(b, n - 1, k, k, generator=g, dtype=torch.float64)
        rhs = torch.randn(b, n, k, generator=g, dtype=torch.float64)
        diag[0] = -diag[0]                                  # one indefinite system
        dense = solve_block_tridiagonal(diag, upper, rhs, method="dense")
        blocks = solve_block_tridiagonal(diag, upper, rhs, method="blocks")
        full = block_tridiagonal(diag, upper)
        pd = torch.linalg.eigvalsh(full).amin(-1) > 0
        assert not bool(pd[0])
        assert torch.allclose(dense, blocks, atol=1e-9)
        assert float(dense[~pd].abs().max()) == 0.0
        exact = torch.linalg.solve(full[pd], rhs[pd].reshape(int(pd.sum()), -1))
        assert torch.allclose(blocks[pd].reshape(exact.shape), exact, atol=1e-9)


def test_large_batches_match_single_queries(sphere_model):
    # from 64 queries on the block systems are eliminated blockwise instead of densely
    start, goal = sphere_queries(70, seed=9)
    batch = tm.geodesic(sphere_model, start, goal, num_points=10)
    for i in (0, 33, 69):
        one = tm.geodesic(sphere_model, start[i], goal[i], num_points=10)
        assert torch.allclose(one.path[0], batch.path[i], atol=1e-9)
        assert int(one.iterations[0]) == int(batch.iterations[i])
