"""Small batched linear-algebra operations shared by the model and the solvers.

On the CPU a reduction over a short last axis (2 … 11 entries here) runs several times slower as
``sum`` or ``norm`` than as a product with a vector of ones, and a batched product of tiny
matrices (``bmm``) slower than a broadcast product reduced that way; the solvers call these tens
of times per iteration on tens of thousands of rows.
"""
from __future__ import annotations

import torch


def row_dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Σ_last a·b as a matmul: (..., n), (..., n) -> (...,) (broadcasting)."""
    return (a * b) @ torch.ones(a.shape[-1], dtype=a.dtype, device=a.device)


def matvec(m: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """m v for stacks of small matrices: (..., p, q), (..., q) -> (..., p)."""
    return row_dot(m, v[..., None, :])


def rmatvec(m: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """mᵀ v: (..., p, q), (..., p) -> (..., q)."""
    return row_dot(m.transpose(-1, -2), v[..., None, :])


def squared_distances(x: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """||x − p||² for all pairs as ||x||² + ||p||² − 2 x·p: (B, D), (N, D) -> (B, N), >= 0."""
    part = torch.addmm(row_dot(points, points), x, points.T, alpha=-2.0)
    return (part + row_dot(x, x)[:, None]).clamp_min(0.0)


def nearest(x: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The nearest of ``points`` to each row of x: ((B,) distance, (B,) index).

    ||x||² is added after the minimum (it does not change which point is nearest), which saves
    one pass over the (B, N) table.
    """
    part = torch.addmm(row_dot(points, points), x, points.T, alpha=-2.0)          # (B, N)
    best, idx = part.min(-1)
    return (best + row_dot(x, x)).clamp_min(0.0).sqrt(), idx
