"""One small symmetric positive definite system per edge, batched with the edge index last.

Fitting solves a (d × d) system (HᵀH + λI) per neighbour pair in every iteration: thousands of
4 × 4 matrices. Batched LAPACK calls pay a per-matrix dispatch cost there, while a
Cholesky factorisation written as d vectorised column steps over the edge axis costs a few
whole-array operations per column. Layout: a batch of matrices is (..., d, d, E), of vectors
(..., d, E); leading dimensions broadcast. (The path solvers' substitutions are
:func:`torchmanifold._bases.solve_upper` and :func:`~torchmanifold._bases.solve_upper_transposed`.)
"""
from __future__ import annotations

import torch


def cholesky(m: torch.Tensor) -> torch.Tensor:
    """Lower Cholesky factor of each SPD matrix.

    Args:
        m: (..., d, d, E) symmetric positive definite matrices (only the lower triangle is read).

    Returns:
        (..., d, d, E) L with L Lᵀ = m, zero above the diagonal.
    """
    d = m.shape[-2]
    out = torch.zeros_like(m)
    for j in range(d):
        pivot = m[..., j, j, :]
        if j:
            pivot = pivot - out[..., j, :j, :].pow(2).sum(-2)
        diag = pivot.sqrt()
        out[..., j, j, :] = diag
        if j + 1 < d:
            col = m[..., j + 1:, j, :]
            if j:
                col = col - (out[..., j + 1:, :j, :] * out[..., j:j + 1, :j, :]).sum(-2)
            out[..., j + 1:, j, :] = col / diag[..., None, :]
    return out


def solve_lower(chol: torch.Tensor, b: torch.Tensor, transpose: bool = False) -> torch.Tensor:
    """y with L y = b (forward substitution), or with Lᵀ y = b when ``transpose`` (back
    substitution).

    Args:
        chol: (..., d, d, E) lower triangular L.
        b: (..., d, E), broadcasting with chol's leading dimensions.
        transpose: solve with Lᵀ.

    Returns:
        (..., d, E) y.
    """
    d = chol.shape[-2]
    shape = torch.broadcast_shapes(chol.shape[:-3], b.shape[:-2]) + b.shape[-2:]
    y = torch.empty(shape, dtype=b.dtype, device=b.device)
    for step, i in enumerate(reversed(range(d)) if transpose else range(d)):
        rhs = b[..., i, :]
        if step:
            if transpose:                   # row i of Lᵀ is column i of L
                known = (chol[..., i + 1:, i, :] * y[..., i + 1:, :]).sum(-2)
            else:
                known = (chol[..., i, :i, :] * y[..., :i, :]).sum(-2)
            rhs = rhs - known
        y[..., i, :] = rhs / chol[..., i, i, :]
    return y


def spd_solve(m: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """x with m x = b for SPD m: (..., d, d, E), (..., d, E) -> (..., d, E)."""
    chol = cholesky(m)
    return solve_lower(chol, solve_lower(chol, b), transpose=True)
