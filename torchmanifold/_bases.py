"""Orthonormal bases, complete orthogonal frames and triangular solves of small per-row systems,
each written once for both memory layouts (:mod:`torchmanifold._layout`).

LAPACK's QR and triangular solves run one small matrix at a time, which dominates a planner
that needs tens of thousands of (D × d) bases per step; Gram–Schmidt, Householder reflections
and substitutions written as batched vector operations are faster for the small d
and D of robot skills. Where the per-row work is small, the other way round: rows first
(:data:`~torchmanifold._layout.ROWS`) on the CPU, a few bases come from one LAPACK QR call
(:data:`LAPACK_ROWS`), and complete frames always do (LAPACK's Householder QR, the same
reflections as :func:`householder_frame`'s loop, in one call); on an accelerator the batched
vector operations serve every size.
"""
from __future__ import annotations

import math

import torch

from ._layout import ROWS, Layout, Slot


#: rows (rows first, on the CPU) below which :func:`orthonormalise`, :func:`solve_upper` and
#: :func:`solve_upper_transposed` are one LAPACK call each: its cost per row is higher than that
#: of the batched vector operations, but it is one call, not a few dozen
LAPACK_ROWS = 128


def _lapack(layout: Layout, x: torch.Tensor, small: int) -> bool:
    """Whether a rows-first CPU tensor of ``small`` small axes has fewer than LAPACK_ROWS
    rows."""
    return (layout is ROWS and x.device.type == "cpu"
            and x.numel() < LAPACK_ROWS * math.prod(x.shape[x.dim() - small:]))


def orthonormalise(h: torch.Tensor, layout: Layout = ROWS, drop: bool = False,
                   signs: bool = True):
    """Gram–Schmidt on a stack of vectors, each orthogonalised twice ("twice is enough"); rows
    first on the CPU with fewer than :data:`LAPACK_ROWS` rows (and not ``drop``), LAPACK's QR
    with its vectors' signs made Gram–Schmidt's (R's diagonal positive: the same basis).

    Args:
        h: a stack of k vectors per row: (..., D, k) columns (:data:`ROWS`) or (k, D, ...)
            (:data:`COLS`), full rank unless ``drop``.
        drop: the vectors may be linearly dependent: a vector whose part orthogonal to the ones
            before is below 1e-8 of its norm becomes 0.
        signs: False where any orthonormal basis of the span serves (a caller whose result does
            not depend on the basis): LAPACK's QR keeps its own signs.

    Returns:
        The orthonormal stack spanning the same space, same shape; with ``drop`` also the mask
        of the vectors kept (1) and dropped (0), (..., k) rows first, (k, ...) rows last.
    """
    if not drop and _lapack(layout, h, 2):
        q, r = torch.linalg.qr(h)                # Gram–Schmidt's signs: R's diagonal > 0
        return q * r.diagonal(dim1=-2, dim2=-1).sign().unsqueeze(-2) if signs else q
    tiny = torch.finfo(h.dtype).tiny
    vecs = layout.unstack(h)
    cols: list[torch.Tensor] = []
    keep: list[torch.Tensor] = []
    for h_j in vecs:
        v = h_j
        for _ in range(2):
            for u in cols:
                v = v - layout.scale(u, layout.dot(u, v))
        vv = layout.dot(v, v)
        inv = torch.rsqrt(vv.clamp_min(tiny))
        if drop:
            ok = (vv > 1e-16 * layout.dot(h_j, h_j)).to(h.dtype)
            inv = inv * ok
            keep.append(ok)
        cols.append(layout.scale(v, inv))
    basis = layout.stack(cols)
    return (basis, layout.join(keep)) if drop else basis


def householder_frame(h: torch.Tensor, layout: Layout = ROWS) -> torch.Tensor:
    """The orthogonal factor Q of a complete QR of a stack of d vectors, by Householder
    reflections: as batched vector operations, or rows first on the CPU by LAPACK's Householder
    QR (the same reflections, x + sign(x₀)|x| e₁, in one call).

    Args:
        h: (..., D, d) full-rank columns (:data:`ROWS`) or (d, D, ...) (:data:`COLS`).

    Returns:
        Q as a stack of D vectors, (..., D, D) or (D, D, ...): vectors 0 … d−1 span h's, the
        rest their normal.
    """
    if layout is ROWS and h.device.type == "cpu":
        return torch.linalg.qr(h, mode="complete").Q
    rows = layout.rows_of(h, 2)
    h = layout.flat(h, 2)
    d = layout.count(h)
    tiny = torch.finfo(h.dtype).tiny
    a = layout.copy(h)                               # each vector contiguous
    q = None
    for k in range(d):
        x = layout.sub(a, slice(k, None), k)                             # vector k from k on
        v = x.clone()
        x0 = layout.comp(v, 0)                                           # x + sign(x₀)|x| e₁
        norm = layout.dot(x, x).sqrt_()
        x0.add_(torch.where(x0 >= 0, norm, norm.neg()))
        v = layout.scale(v, torch.rsqrt(layout.dot(v, v).clamp_min(tiny)))
        if k + 1 < d:                            # reflect the remaining vectors
            rest = layout.sub(a, slice(k, None), slice(k + 1, None))
            rest.copy_(rest - 2.0 * layout.outer(v, layout.coords(rest, v)))
        full = layout.pad_front(v, k) if k else v                        # (D,) per row
        if q is None:                            # Q = I − 2vvᵀ
            q = layout.add_eye_(-2.0 * layout.outer(full, full))
        else:                                    # Q ← Q H_k = Q − 2 (Q v) vᵀ
            q = layout.add_outer_(q, layout.combine(q, full), full, -2.0)
    return layout.unflat(q, 2, rows)


def _broadcast(r: torch.Tensor, z: torch.Tensor, layout: Layout) -> torch.Tensor:
    """r with size-1 rows axes for z's inner rows axes."""
    for _ in range(z.dim() - (r.dim() - 1)):
        r = layout.inner(r, 2)
    return r


def solve_upper(r: torch.Tensor, z: torch.Tensor, layout: Layout = ROWS) -> torch.Tensor:
    """R x = z per row by back substitution (rows first on the CPU with fewer than
    :data:`LAPACK_ROWS` rows, LAPACK's triangular solve).

    Args:
        r: (d, d) upper triangular per row ((S, d, d) or (d, d, S)); z: (d,) per row, with
            optional inner rows axes ((S, ..., d) or (d, ..., S)).

    Returns:
        x, z's shape.
    """
    if _lapack(layout, r, 2):
        return _triangular(r, z, upper=True)
    rs = layout.entries(_broadcast(r, z, layout))
    zs = layout.comps(z)
    d = len(zs)
    x: list = [None] * d
    for i in reversed(range(d)):
        acc = zs[i]
        for k in range(i + 1, d):
            acc = acc - rs[i][k] * x[k]
        x[i] = acc / rs[i][i]
    return layout.join(x)


def solve_upper_transposed(r: torch.Tensor, z: torch.Tensor, layout: Layout = ROWS,
                           out: Slot | None = None) -> torch.Tensor:
    """Rᵀ y = z per row by forward substitution (arguments as :func:`solve_upper`; ``out``:
    a :class:`~torchmanifold._layout.Slot` for the result, rows-last only)."""
    if _lapack(layout, r, 2):
        return _triangular(r.transpose(-1, -2), z, upper=False)
    rs = layout.entries(_broadcast(r, z, layout))
    zs = layout.comps(z)
    d = len(zs)
    y: list = [None] * d
    for i in range(d):
        acc = zs[i]
        for k in range(i):
            acc = acc - rs[k][i] * y[k]
        y[i] = acc / rs[i][i]
    if out is not None and layout is not ROWS:
        return torch.stack(y, out=out.get(z.shape, z))
    return layout.join(y)


def _triangular(r: torch.Tensor, z: torch.Tensor, upper: bool) -> torch.Tensor:
    """r x = z rows first by LAPACK: r (*rows, d, d) triangular, z (*rows, ..., d) -> x, z's
    shape (z's inner rows axes as right-hand sides of one solve)."""
    rows = r.shape[:-2]
    m = math.prod(z.shape[len(rows):-1])                                   # right-hand sides
    rhs = z.reshape(*rows, m, r.shape[-1]).transpose(-1, -2)               # (*rows, d, M)
    return torch.linalg.solve_triangular(r, rhs, upper=upper).transpose(-1, -2).reshape(z.shape)


__all__ = ["LAPACK_ROWS", "householder_frame", "orthonormalise", "solve_upper",
           "solve_upper_transposed"]
