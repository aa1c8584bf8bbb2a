"""Orthonormal tangent bases and full frames of the learnt tangent spaces, for the solvers.

LAPACK's QR runs one small matrix at a time, which dominates a planner that needs tens of
thousands of (D × d) bases per step; Gram–Schmidt written as batched vector operations is many
times faster for the small d and D of robot skills, and forward-mode differentiable (the geodesic
solver differentiates err_M's residuals through it).
"""
from __future__ import annotations

import torch

from ..manifold.model import TangentSpaceModel


def orthonormalise(h: torch.Tensor) -> torch.Tensor:
    """Gram–Schmidt on the columns, each orthogonalised twice ("twice is enough").

    Args:
        h: (..., D, d) full-rank columns.

    Returns:
        (..., D, d) orthonormal columns spanning the same space.
    """
    tiny = torch.finfo(h.dtype).tiny
    cols: list[torch.Tensor] = []
    for j in range(h.shape[-1]):
        v = h[..., j]
        for _ in range(2):
            for u in cols:
                v = v - (u * v).sum(-1, keepdim=True) * u
        cols.append(v / v.norm(dim=-1, keepdim=True).clamp_min(tiny))
    return torch.stack(cols, dim=-1)


def complete_frame(u: torch.Tensor) -> torch.Tensor:
    """Extend orthonormal columns to an orthogonal matrix.

    The normal directions come from the coordinate axes by pivoted Gram–Schmidt: at each step the
    axis whose part outside the current span is largest. ``rest`` stays the projector onto the
    complement of the span so far, so the squared length of axis k's part is its diagonal entry.

    Args:
        u: (..., D, d) orthonormal columns.

    Returns:
        (..., D, D) orthogonal; the first d columns are u.
    """
    dim, d = u.shape[-2], u.shape[-1]
    tiny = torch.finfo(u.dtype).tiny
    eye = torch.eye(dim, dtype=u.dtype, device=u.device)
    rest = eye - u @ u.transpose(-1, -2)            # (..., D, D): column k = e_k minus its span part
    cols = [u]
    for _ in range(dim - d):
        pick = rest.diagonal(dim1=-2, dim2=-1).argmax(-1)                 # (...,)
        v = torch.take_along_dim(rest, pick[..., None, None].expand(*pick.shape, dim, 1), dim=-1)
        v = v / v.norm(dim=-2, keepdim=True).clamp_min(tiny)           # (..., D, 1)
        for _ in range(2):
            for c in cols:
                v = v - c @ (c.transpose(-1, -2) @ v)
            v = v / v.norm(dim=-2, keepdim=True).clamp_min(tiny)
        cols.append(v)
        rest = rest - v @ (v.transpose(-1, -2) @ rest)
    return torch.cat(cols, dim=-1)


def tangent_bases(model: TangentSpaceModel, x: torch.Tensor) -> torch.Tensor:
    """Orthonormal bases of span H_θ. x: (..., D) -> (..., D, d)."""
    shape = x.shape
    h = model.tangent(x.reshape(-1, shape[-1]))
    return orthonormalise(h).reshape(*shape, model.d)


def tangent_frames(model: TangentSpaceModel, x: torch.Tensor) -> torch.Tensor:
    """Orthogonal frames whose first d columns span the tangent space, the rest its normal.

    Args:
        x: (..., D) states.

    Returns:
        (..., D, D).
    """
    return complete_frame(tangent_bases(model, x))


__all__ = ["complete_frame", "orthonormalise", "tangent_bases", "tangent_frames"]
