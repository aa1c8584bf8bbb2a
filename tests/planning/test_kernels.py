"""The planning kernels, each written once over a memory layout (torchmanifold/_layout.py), at
small and large batch sizes in both layouts, against independent references: LAPACK (QR,
triangular solves), the model's own H_θ with a naive projector, numpy least squares and
autograd Jacobians; and a guard that no kernel is defined twice."""
import ast
from pathlib import Path

import numpy as np
import pytest
import torch

import torchmanifold as tm
from torchmanifold._bases import householder_frame, orthonormalise, solve_upper, \
    solve_upper_transposed
from torchmanifold._layout import COLS, ROWS
from torchmanifold._linalg import block_tridiagonal, solve_block_tridiagonal, \
    solve_block_tridiagonal_cols
from torchmanifold.planning import layout as layouts
from torchmanifold.planning import steps
from torchmanifold.planning.batch import sync_free
from torchmanifold.planning.frames import TangentField, tangent_bases, tangent_frames
from torchmanifold.planning.projection_path import newton_pull

from .test_geodesic import sphere_queries

PACKAGE = Path(tm.__file__).parent
DIMS = [(3, 2, False), (3, 1, True), (7, 3, True), (7, 4, False)]
#: (B, T): S = B(T−1) segments below and above WIDE_MIN_ROWS
SIZES = [(3, 6), (150, 9)]


def random_model(dim: int, d: int, k: int, per_kernel_sigma: bool, seed: int = 0):
    """A smooth random tangent field (random Θ): the algebra does not need a fitted one."""
    g = torch.Generator().manual_seed(seed)
    centres = torch.randn(k, dim, generator=g, dtype=torch.float64)
    sigma = (1.0 + torch.rand(k, generator=g, dtype=torch.float64)) if per_kernel_sigma else 1.5
    theta = torch.randn(dim, d, k, generator=g, dtype=torch.float64)
    anchors = torch.randn(20, dim, generator=g, dtype=torch.float64)
    return tm.TangentSpaceModel(centres, sigma, d, anchors, theta=theta, mean_edge_length=0.2)


def random_paths(b: int, t: int, dim: int, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    ends = torch.randn(b, 2, dim, generator=g, dtype=torch.float64)
    frac = torch.linspace(0, 1, t, dtype=torch.float64)[None, :, None]
    path = ends[:, :1] + frac * (ends[:, 1:] - ends[:, :1])
    return path + 0.05 * torch.randn(b, t, dim, generator=g, dtype=torch.float64)


def stack_in(layout, h):
    """(..., D, k) columns -> a stack in the layout."""
    return h if layout is ROWS else h.movedim((-1, -2), (0, 1)).contiguous()


def stack_out(layout, h):
    return layout.stack_to_rows(h)


def matrix_in(layout, m):
    return m if layout is ROWS else m.movedim((-2, -1), (0, 1)).contiguous()


def close(a, b, tol=1e-9):
    a, b = a.detach(), b.detach()
    scale = max(float(b.abs().max()), 1.0)
    return float((a - b).abs().max()) <= tol * scale


def projector(model, x):
    """The naive P(x) = H (HᵀH)⁻¹ Hᵀ from the model's own H_θ: (S, D) -> (S, D, D)."""
    h = model.tangent(x)
    return h @ torch.linalg.solve(h.mT @ h, h.mT)


def naive_residuals(model, path):
    """(I − P(q̄_s))Δ_s by the naive projector (differentiable): (B, T, D) -> (B, T−1, D)."""
    b, t, dim = path.shape
    delta = (path[:, 1:] - path[:, :-1]).reshape(-1, dim)
    mids = (0.5 * (path[:, 1:] + path[:, :-1])).reshape(-1, dim)
    p = projector(model, mids)
    return (delta - (p @ delta[..., None])[..., 0]).reshape(b, t - 1, dim)


# ---------------------------------------------------------------------------- bases and solves
@pytest.mark.parametrize("layout", [ROWS, COLS], ids=["rows", "cols"])
@pytest.mark.parametrize("rows", [7, 2000])
@pytest.mark.parametrize("dim,d", [(3, 2), (5, 1), (7, 3), (7, 4)])
def test_bases_and_triangular_solves_match_lapack(layout, rows, dim, d):
    g = torch.Generator().manual_seed(dim * 10 + d)
    h = torch.randn(rows, dim, d, generator=g, dtype=torch.float64)
    q_ref, r_ref = torch.linalg.qr(h)
    sign = torch.sign(r_ref.diagonal(dim1=-2, dim2=-1))
    q_ref, r_ref = q_ref * sign[:, None, :], r_ref * sign[:, :, None]   # R's diagonal > 0
    u = stack_out(layout, orthonormalise(stack_in(layout, h), layout))
    assert close(u, q_ref, 1e-12)
    kept, keep = orthonormalise(stack_in(layout, h), layout, drop=True)
    assert close(stack_out(layout, kept), q_ref, 1e-12) and bool((keep == 1).all())
    frame = stack_out(layout, householder_frame(stack_in(layout, h), layout))   # (S, D, D)
    eye = torch.eye(dim, dtype=torch.float64)
    assert close(frame.mT @ frame, eye.expand_as(frame), 1e-12)
    assert close(frame[..., :d] @ frame[..., :d].mT, q_ref @ q_ref.mT, 1e-12)
    assert close(frame[..., d:].mT @ h, torch.zeros(rows, dim - d, d, dtype=torch.float64),
                 1e-12)
    z = torch.randn(rows, d, generator=g, dtype=torch.float64)
    x_ref = torch.linalg.solve_triangular(r_ref, z[..., None], upper=True)[..., 0]
    y_ref = torch.linalg.solve_triangular(r_ref.mT, z[..., None], upper=False)[..., 0]
    zl, rl = layout.from_path(z), matrix_in(layout, r_ref)
    assert close(layout.to_path(solve_upper(rl, zl, layout)), x_ref, 1e-10)
    assert close(layout.to_path(solve_upper_transposed(rl, zl, layout)), y_ref, 1e-10)


def test_dependent_vectors_are_dropped():
    h = torch.tensor([[[1.0, 2.0], [0.0, 0.0], [1.0, 2.0]]], dtype=torch.float64)  # col1 = 2 col0
    for layout in (ROWS, COLS):
        u, keep = orthonormalise(stack_in(layout, h), layout, drop=True)
        u = stack_out(layout, u)
        assert keep.flatten().tolist() == [1.0, 0.0]
        assert close(u[0, :, 0], torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64) / 2 ** 0.5)
        assert float(u[0, :, 1].abs().max()) == 0.0


# ---------------------------------------------------------------------------- the path steps
@pytest.mark.parametrize("layout", [ROWS, COLS], ids=["rows", "cols"])
@pytest.mark.parametrize("b,t", SIZES)
@pytest.mark.parametrize("dim,d,per_kernel", DIMS)
def test_frames_residuals_and_length_step_match_naive_references(layout, b, t, dim, d,
                                                                 per_kernel):
    model = random_model(dim, d, 12, per_kernel)
    field = TangentField(model, torch.float64, torch.device("cpu"))
    path = random_paths(b, t, dim)
    inner = path[:, 1:-1]
    frames = tangent_frames(field, layout.from_path(inner), layout=layout)
    rows_frames = stack_out(layout, frames)                              # (B, T−2, D, D)
    p_ref = projector(model, inner.reshape(-1, dim)).reshape(b, t - 2, dim, dim)
    tan = rows_frames[..., :d]
    assert close(tan @ tan.mT, p_ref, 1e-10)
    assert close(rows_frames.mT @ rows_frames, torch.eye(dim, dtype=torch.float64)
                 .expand_as(rows_frames), 1e-12)
    bases = tangent_bases(field, layout.from_path(inner), layout)
    assert close(stack_out(layout, bases) @ stack_out(layout, bases).mT, p_ref, 1e-10)
    # err_M's residuals (the public function picks the layout by size)
    seg = steps._segments(field, layout.from_path(path), layout)
    resid = layout.to_path(layout.unflat(seg.resid, 1, (b, t - 1)))
    assert close(resid, naive_residuals(model, path), 1e-10)
    assert close(steps.segment_residuals(field, path), naive_residuals(model, path), 1e-10)
    # the length step: numpy's least squares of Σ_s ||Δ_s + U_{s+1}a_{s+1} − U_s a_s||²
    move = steps.length_step(path, layout.sub(frames, slice(None), slice(None, d)), layout)
    for i in (0, b - 1):
        u = tan[i].numpy()                                               # (n, D, d)
        n = t - 2
        a_mat = np.zeros(((t - 1) * dim, n * d))
        for s in range(t - 1):
            if s < n:                                                    # q_{s+1} = waypoint s
                a_mat[s * dim:(s + 1) * dim, s * d:(s + 1) * d] += u[s]
            if s >= 1:
                a_mat[s * dim:(s + 1) * dim, (s - 1) * d:s * d] -= u[s - 1]
        delta = (path[i, 1:] - path[i, :-1]).numpy().reshape(-1)
        a = np.linalg.lstsq(a_mat, -delta, rcond=None)[0].reshape(n, d)
        ref = torch.from_numpy(np.einsum("njk,nk->nj", u, a))
        assert close(move[i], ref, 1e-9)


@pytest.mark.parametrize("layout", [ROWS, COLS], ids=["rows", "cols"])
@pytest.mark.parametrize("b,t", SIZES)
@pytest.mark.parametrize("dim,d,per_kernel", DIMS[::3] + DIMS[1:2])
@pytest.mark.parametrize("free_end", [False, True])
def test_manifold_step_is_the_gauss_newton_step_of_autograd(layout, b, t, dim, d, per_kernel,
                                                            free_end):
    model = random_model(dim, d, 12, per_kernel)
    field = TangentField(model, torch.float64, torch.device("cpu"))
    path = random_paths(b, t, dim)
    moving = path[:, 1:] if free_end else path[:, 1:-1]
    n = moving.shape[1]
    frames = tangent_frames(field, layout.from_path(moving), layout=layout)
    step = steps.manifold_step(field, path, frames, layout=layout)      # (B, n, D)
    normals = stack_out(layout, frames)[..., d:]                         # (B, n, D, c)
    c = dim - d
    for i in (0, b - 1):
        v = normals[i]

        def residuals(x, v=v, i=i):
            q = path[i:i + 1].clone()
            q[0, 1:1 + n] = q[0, 1:1 + n] + (v @ x.reshape(n, c, 1))[..., 0]
            return naive_residuals(model, q).reshape(-1)
        zero = torch.zeros(n * c, dtype=torch.float64)
        jac = torch.autograd.functional.jacobian(residuals, zero)        # ((T−1) D, n c)
        x = torch.linalg.lstsq(jac, -residuals(zero)[:, None]).solution[:, 0]
        ref = (v @ x.reshape(n, c, 1))[..., 0]
        assert close(step[i], ref, 1e-6)


@pytest.mark.parametrize("b", [5, 1100])
@pytest.mark.parametrize("dim,d,per_kernel", DIMS[:3])
def test_newton_pull_is_the_newton_step_of_autograd(b, dim, d, per_kernel):
    """The Newton step on F(a) = U₀ᵀ P(x + U₀a)(q − x − U₀a) = 0 (U₀ the basis at x), with
    the Jacobian by autograd; from 1024 states on the kernel runs rows last."""
    model = random_model(dim, d, 12, per_kernel)
    field = TangentField(model, torch.float64, torch.device("cpu"))
    g = torch.Generator().manual_seed(3)
    x = torch.randn(b, dim, generator=g, dtype=torch.float64)
    q = x + 0.1 * torch.randn(b, dim, generator=g, dtype=torch.float64)
    assert (layouts.layout_for(field, b) is COLS) == (b >= layouts.WIDE_MIN_ROWS)
    move = newton_pull(field, x, q)
    u0 = tangent_bases(field, x)
    for i in (0, b // 2, b - 1):
        def f(a, i=i):
            y = x[i] + u0[i] @ a
            return u0[i].T @ (projector(model, y[None])[0] @ (q[i] - y))
        zero = torch.zeros(d, dtype=torch.float64)
        jac = torch.autograd.functional.jacobian(f, zero)
        a = torch.linalg.solve(jac, -f(zero)).detach()
        a0 = u0[i].T @ (q[i] - x[i])
        if float(a @ a) > 4.0 * float(a0 @ a0):       # the guarded case: the paper's step
            a = a0
        assert close(move[i], u0[i] @ a, 1e-8)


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
    # 150 queries of T = 10: 1200 interior waypoints, from WIDE_MIN_ROWS on (rows last)
    start, goal = sphere_queries(150, seed=11)
    assert 150 * 8 >= layouts.WIDE_MIN_ROWS
    batch = tm.geodesic(sphere_model, start, goal, num_points=10)
    assert bool(batch.converged.all())
    for i in (0, 77, 149):
        one = tm.geodesic(sphere_model, start[i], goal[i], num_points=10)
        assert torch.allclose(one.path[0], batch.path[i], atol=1e-9)
        assert int(one.iterations[0]) == int(batch.iterations[i])
        assert abs(float(one.manifold_error[0]) - float(batch.manifold_error[i])) < 1e-9


# ---------------------------------------------------------------------------- one definition
#: the planning kernels: each is defined in one module of the package
KERNELS = {"length_step", "manifold_step", "segment_residuals", "residual_jacobian",
           "tangent_frames", "tangent_bases", "orthonormalise", "householder_frame",
           "solve_upper", "solve_upper_transposed", "_solve_upper", "_solve_upper_transposed",
           "newton_pull", "_segments", "segments", "waypoint_frames", "tangent_projection",
           "householder_rows", "tangent_rows", "_newton_pull_rows_last", "_face_basis",
           "tangent_slopes"}


def _definitions() -> dict:
    """{function name: [modules defining it]} over torchmanifold/ (functions and methods)."""
    out: dict = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        names = {node.name for node in ast.walk(tree)
                 if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))}
        for name in names:
            out.setdefault(name, []).append(str(path.relative_to(PACKAGE)))
    return out


def test_no_planning_kernel_is_defined_in_two_modules():
    defs = _definitions()
    twice = {name: mods for name, mods in defs.items() if name in KERNELS and len(mods) > 1}
    assert not twice, f"kernels defined in more than one module: {twice}"
    assert not (PACKAGE / "planning" / "wide.py").exists()
    for name in ("length_step", "manifold_step", "orthonormalise", "householder_frame",
                 "solve_upper", "tangent_frames", "newton_pull"):
        assert name in defs, name                # the guard scans what it should


def test_the_layouts_hold_no_planning_maths():
    """The two layouts define the same primitive operations and nothing else, and the one
    dispatch between them is planning.layout.layout_for."""
    tree = ast.parse((PACKAGE / "_layout.py").read_text())
    def members(cls):
        names = {f.name for f in cls.body if isinstance(f, ast.FunctionDef)}
        for f in cls.body:                       # aliases (dot = staticmethod(row_dot))
            if isinstance(f, ast.Assign) and isinstance(f.value, ast.Call):
                names |= {t.id for t in f.targets if isinstance(t, ast.Name)}
        return names
    methods = {node.name: members(node) for node in tree.body if isinstance(node, ast.ClassDef)}
    assert methods["RowsFirst"] == methods["RowsLast"]
    assert not methods["RowsFirst"] & KERNELS
    callers = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
               if "WIDE_MIN_ROWS" in p.read_text()]
    assert sorted(callers) == ["planning/layout.py"]
