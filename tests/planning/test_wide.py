"""The wide-batch layout (planning/wide.py) against the per-row steps it replaces (planning/steps.py)."""
import pytest
import torch

import torchmanifold as tm
from torchmanifold._linalg import block_tridiagonal, solve_block_tridiagonal, \
    solve_block_tridiagonal_cols
from torchmanifold.planning import steps, wide
from torchmanifold.planning.batch import sync_free
from torchmanifold.planning.frames import TangentField, tangent_frames

from .test_geodesic import sphere_queries


def random_field(dim: int, d: int, k: int, per_kernel_sigma: bool, dtype, seed: int = 0):
    """A smooth random tangent field (random Θ): the algebra does not need a fitted one."""
    g = torch.Generator().manual_seed(seed)
    centres = torch.randn(k, dim, generator=g, dtype=torch.float64)
    sigma = (1.0 + torch.rand(k, generator=g, dtype=torch.float64)) if per_kernel_sigma else 1.5
    theta = torch.randn(dim, d, k, generator=g, dtype=torch.float64)
    anchors = torch.randn(20, dim, generator=g, dtype=torch.float64)
    model = tm.TangentSpaceModel(centres, sigma, d, anchors, theta=theta, mean_edge_length=0.2)
    return TangentField(model, dtype, torch.device("cpu"))


def random_paths(b: int, t: int, dim: int, dtype, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    ends = torch.randn(b, 2, dim, generator=g, dtype=torch.float64)
    frac = torch.linspace(0, 1, t, dtype=torch.float64)[None, :, None]
    path = ends[:, :1] + frac * (ends[:, 1:] - ends[:, :1])
    return (path + 0.05 * torch.randn(b, t, dim, generator=g, dtype=torch.float64)).to(dtype)


def close(a, b, dtype):
    tol = 1e-10 if dtype == torch.float64 else 2e-4
    scale = float(b.abs().max()) or 1.0
    return float((a - b).abs().max()) <= tol * scale


@pytest.mark.parametrize("dim,d,per_kernel", [(3, 2, False), (3, 1, True), (7, 3, True),
                                              (7, 4, False), (5, 2, True)])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_wide_steps_equal_the_per_row_steps(dim, d, per_kernel, dtype):
    field = random_field(dim, d, 12, per_kernel, dtype)
    b, t = 9, 8
    path = random_paths(b, t, dim, dtype)
    rows = wide.waypoint_frames(field, path)                            # (D, D, B, T−2)
    frames = tangent_frames(field, path[:, 1:-1])                        # (B, T−2, D, D)
    assert close(rows.permute(2, 3, 1, 0), frames, dtype)
    assert close(wide.length_step(path, rows[:d]), steps.length_step(path, frames[..., :d]),
                 dtype)
    assert close(wide.manifold_step(field, path, rows[d:]),
                 steps.manifold_step(field, path, frames), dtype)
    # a free last waypoint (the projection's path): n = T−1 moving waypoints
    free = wide.tangent_frames(field, path[:, 1:].permute(2, 0, 1).reshape(dim, -1))
    free = free.reshape(dim, dim, b, t - 1)
    assert close(wide.manifold_step(field, path, free[d:]),
                 steps.manifold_step(field, path, tangent_frames(field, path[:, 1:])), dtype)
    assert b * (t - 1) < wide.WIDE_MIN_ROWS              # steps.py takes its per-row path
    assert close(wide.segment_residuals(field, path), steps.segment_residuals(field, path), dtype)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_block_tridiagonal_in_columns_equals_the_dense_solve(k):
    g = torch.Generator().manual_seed(k)
    b, n = 11, 6
    a = torch.randn(b, n, k, k, generator=g, dtype=torch.float64)
    diag = a @ a.transpose(-1, -2) + 3 * k * torch.eye(k, dtype=torch.float64)
    upper = torch.randn(b, n - 1, k, k, generator=g, dtype=torch.float64)
    rhs = torch.randn(b, n, k, generator=g, dtype=torch.float64)
    diag[2] = -diag[2]                                   # one indefinite system
    rhs[5, 3] = float("nan")                             # one that is not finite
    # the CPU policy (numpy for k <= 2) and the accelerators' (torch throughout)
    for ridge, policy in ((0.0, False), (1e-3, False), (0.0, True), (1e-3, True)):
        dense = solve_block_tridiagonal(diag, upper, rhs, ridge=ridge, method="dense")
        with sync_free(policy):
            cols = solve_block_tridiagonal_cols(diag.permute(2, 3, 0, 1),
                                                upper.permute(2, 3, 0, 1),
                                                rhs.permute(2, 0, 1), ridge=ridge)
        cols = cols.permute(1, 2, 0)
        assert float(cols[2].abs().max()) == 0.0 and float(cols[5].abs().max()) == 0.0
        assert float(dense[2].abs().max()) == 0.0 and float(dense[5].abs().max()) == 0.0
        ok = torch.ones(b, dtype=torch.bool)
        ok[[2, 5]] = False
        assert torch.allclose(cols[ok], dense[ok], atol=1e-12, rtol=0)
        if ridge == 0.0:
            full = block_tridiagonal(diag[ok], upper[ok])
            exact = torch.linalg.solve(full, rhs[ok].reshape(int(ok.sum()), -1))
            assert torch.allclose(cols[ok].reshape(exact.shape), exact, atol=1e-10)


def test_wide_batches_match_single_queries(sphere_model):
    # 150 queries of T = 10: 1200 interior waypoints, above WIDE_MIN_ROWS (the wide layout)
    start, goal = sphere_queries(150, seed=11)
    assert 150 * 8 >= wide.WIDE_MIN_ROWS
    batch = tm.geodesic(sphere_model, start, goal, num_points=10)
    assert bool(batch.converged.all())
    for i in (0, 77, 149):
        one = tm.geodesic(sphere_model, start[i], goal[i], num_points=10)
        assert torch.allclose(one.path[0], batch.path[i], atol=1e-9)
        assert int(one.iterations[0]) == int(batch.iterations[i])
        assert abs(float(one.manifold_error[0]) - float(batch.manifold_error[i])) < 1e-9
