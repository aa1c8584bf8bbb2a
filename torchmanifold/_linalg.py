"""Small batched linear algebra for the solvers: block-tridiagonal systems, small inverses and
triangular solves written as batched vector operations.

LAPACK factorises one small matrix at a time; the planners solve thousands of tiny systems per
iteration, so these run as a few batched operations over all of them (or over the blocks of one
system) instead.
"""
from __future__ import annotations

import torch

from ._ops import matvec, rmatvec


def block_tridiagonal(diag: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """A dense symmetric block-tridiagonal matrix, its blocks written through strided views.

    Args:
        diag: (B, n, k, k) diagonal blocks; upper: (B, n−1, k, k) blocks (i, i+1).

    Returns:
        (B, n k, n k) with blocks (i+1, i) = upper_iᵀ.
    """
    b, n, k, _ = diag.shape
    nk = n * k
    m = diag.new_zeros(b, nk, nk)
    strides = (nk * nk, k * (nk + 1), nk, 1)        # block i starts at element (i k, i k)
    m.as_strided((b, n, k, k), strides).copy_(diag)
    if n > 1:
        m.as_strided((b, n - 1, k, k), strides, k).copy_(upper)
        m.as_strided((b, n - 1, k, k), strides, k * nk).copy_(upper.transpose(-1, -2))
    return m


BLOCK_ELIMINATION_BATCH = 64   # from this many systems on, eliminate block by block


def solve_block_tridiagonal(diag: torch.Tensor, upper: torch.Tensor, rhs: torch.Tensor,
                            ridge: float = 0.0, method: str = "auto") -> torch.Tensor:
    """Solve symmetric positive (semi)definite block-tridiagonal systems, one per batch entry.

    ``"dense"``: a Cholesky factorisation of the assembled matrix — a handful of operations,
    the fastest for a few systems, but LAPACK factorises one system at a time, which dominates
    for thousands. ``"blocks"``: block elimination (the block Thomas algorithm), each step a few
    batched operations on the (B, k, k) blocks of all systems at once, with the k × k inverses by
    Gauss–Jordan as batched vector operations — a loop over the n blocks instead of over B
    systems. ``"auto"`` picks by batch size.

    Args:
        diag: (B, n, k, k); upper: (B, n−1, k, k); rhs: (B, n, k).
        ridge: added to the diagonal, relative to its mean (a Levenberg–Marquardt damping).
        method: ``"auto"``, ``"dense"`` or ``"blocks"``.

    Returns:
        (B, n, k); zeros for a system that is not positive definite (or not finite).
    """
    b, n, k, _ = diag.shape
    if ridge > 0:
        scale = diag.diagonal(dim1=-2, dim2=-1).mean((-1, -2)).clamp_min(torch.finfo(diag.dtype).tiny)
        eye = torch.eye(k, dtype=diag.dtype, device=diag.device)
        diag = diag + (ridge * scale)[:, None, None, None] * eye
    if method == "auto":
        method = "dense" if b < BLOCK_ELIMINATION_BATCH else "blocks"
    if method == "blocks":
        x, ok = _block_thomas(diag, upper, rhs)
        ok = ok & torch.isfinite(x).flatten(1).all(-1)
        return torch.where(ok[:, None, None], x, torch.zeros_like(x))
    if method != "dense":
        raise ValueError(f"method: expected 'auto', 'dense' or 'blocks', got {method!r}")
    chol, info = torch.linalg.cholesky_ex(block_tridiagonal(diag, upper))
    x = torch.cholesky_solve(rhs.reshape(b, n * k, 1), chol).reshape(b, n, k)
    return x * (info == 0)[:, None, None].to(x.dtype)


def _small_inverse(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverses of symmetric (B, k, k) matrices by Gauss–Jordan without pivoting (stable for
    positive definite ones), k steps of batched vector operations; closed forms for k <= 2.

    Returns:
        ((B, k, k) inverses, (B,) bool: every pivot was positive, i.e. a was positive definite).
    """
    k = a.shape[-1]
    if k == 1:
        return 1.0 / a, a[:, 0, 0] > 0
    if k == 2:
        p, q, r = a[:, 0, 0], a[:, 0, 1], a[:, 1, 1]
        det = p * r - q * q
        inv = torch.stack([torch.stack([r, -q], -1), torch.stack([-q, p], -1)], -2) / det[:, None, None]
        return inv, (p > 0) & (det > 0)
    eye = torch.eye(k, dtype=a.dtype, device=a.device).expand_as(a)
    aug = torch.cat([a, eye], -1)                                       # (B, k, 2k)
    ok = torch.ones(a.shape[0], dtype=torch.bool, device=a.device)
    for p in range(k):
        pivot = aug[:, p, p:p + 1]
        ok = ok & (pivot[:, 0] > 0)
        row = aug[:, p] / pivot                                         # (B, 2k)
        aug = aug - aug[:, :, p:p + 1] * row[:, None, :]
        aug[:, p] = row
    return aug[..., k:], ok


def _block_thomas(diag: torch.Tensor, upper: torch.Tensor, rhs: torch.Tensor):
    """Block Thomas elimination for :func:`solve_block_tridiagonal`: S_0 = D_0,
    S_i = D_i − U_{i−1}ᵀ S_{i−1}⁻¹ U_{i−1}, then back substitution.

    Returns:
        ((B, n, k) solutions, (B,) bool: every S_i was positive definite).
    """
    n = diag.shape[1]
    inverses, ys = [], []
    inv, ok = _small_inverse(diag[:, 0])
    y = rhs[:, 0]
    inverses.append(inv)
    ys.append(y)
    for i in range(1, n):
        c = upper[:, i - 1]
        w = inv @ c                                                      # S⁻¹ U
        inv, ok_i = _small_inverse(diag[:, i] - c.transpose(-1, -2) @ w)
        ok = ok & ok_i
        y = rhs[:, i] - rmatvec(w, y)
        inverses.append(inv)
        ys.append(y)
    xs = [matvec(inverses[-1], ys[-1])]
    for i in range(n - 2, -1, -1):
        xs.append(matvec(inverses[i], ys[i] - matvec(upper[:, i], xs[-1])))
    return torch.stack(xs[::-1], 1), ok


def _solve_upper(r: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """R x = z by back substitution, vectorised. r: (S, d, d) upper; z: (S, ..., d)."""
    d = r.shape[-1]
    rr = r.reshape(r.shape[0], *([1] * (z.dim() - 2)), d, d)
    x: list = [None] * d
    for i in reversed(range(d)):
        acc = z[..., i]
        for k in range(i + 1, d):
            acc = acc - rr[..., i, k] * x[k]
        x[i] = acc / rr[..., i, i]
    return torch.stack(x, -1)


def _solve_upper_transposed(r: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Rᵀ y = z by forward substitution, vectorised. r: (S, d, d) upper; z: (S, ..., d)."""
    d = r.shape[-1]
    rr = r.reshape(r.shape[0], *([1] * (z.dim() - 2)), d, d)
    y: list = [None] * d
    for i in range(d):
        acc = z[..., i]
        for k in range(i):
            acc = acc - rr[..., k, i] * y[k]
        y[i] = acc / rr[..., i, i]
    return torch.stack(y, -1)


__all__ = ["BLOCK_ELIMINATION_BATCH", "block_tridiagonal", "solve_block_tridiagonal"]
