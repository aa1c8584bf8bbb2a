"""Small batched linear algebra for the solvers: block-tridiagonal systems, small inverses and
triangular solves written as batched vector operations.

LAPACK factorises one small matrix at a time; the planners solve thousands of tiny systems per
iteration, so these run as a few batched operations over all of them (or over the blocks of one
system) instead.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from ._device import branches_on_data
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
    # the ridge: ridge × the mean of the diagonal, per system
    shift = (ridge * diag.diagonal(dim1=-2, dim2=-1).mean((-1, -2)).clamp_min(
        torch.finfo(diag.dtype).tiny)) if ridge > 0 else None
    if method == "auto":
        method = "dense" if b < BLOCK_ELIMINATION_BATCH else "blocks"
    if method == "blocks":
        if shift is not None:
            eye = torch.eye(k, dtype=diag.dtype, device=diag.device)
            diag = diag + shift[:, None, None, None] * eye
        x, ok = _block_thomas(diag, upper, rhs)
        ok = ok & torch.isfinite(x).flatten(1).all(-1)
        return torch.where(ok[:, None, None], x, torch.zeros_like(x))
    if method != "dense":
        raise ValueError(f"method: expected 'auto', 'dense' or 'blocks', got {method!r}")
    m = block_tridiagonal(diag, upper)
    if shift is not None:                # on the assembled diagonal, in place
        m.diagonal(dim1=-2, dim2=-1).add_(shift[:, None])
    chol, info = torch.linalg.cholesky_ex(m)
    x = torch.cholesky_solve(rhs.reshape(b, n * k, 1), chol).view(b, n, k)      # L Lᵀ x = rhs
    # (a product with 0 keeps NaN); nothing to zero where every factorisation succeeded and
    # the sum of x is finite (then every entry is; an overflow of the sum only takes the
    # exact test below)
    if branches_on_data(x) and not any(info.tolist()) and math.isfinite(float(x.sum())):
        return x
    ok = (info == 0) & torch.isfinite(x).flatten(1).all(-1)
    return torch.where(ok[:, None, None], x, torch.zeros_like(x))


class _Cached:
    """A small constant tensor per (dtype, device), made once."""

    def __init__(self, values):
        self.values = values
        self.cache: dict = {}

    def get(self, dtype, device):
        key = (dtype, device)
        v = self.cache.get(key)
        if v is None:
            with torch.inference_mode(False):
                v = self.cache[key] = torch.tensor(self.values, dtype=dtype, device=device)
        return v


_ADJ_SIGN = _Cached([[1.0, -1.0], [-1.0, 1.0]])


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
        # the adjugate [[r, −q], [−q, p]] as one flip and one product with ±1 (exact)
        inv = a.flip((-2, -1)) * _ADJ_SIGN.get(a.dtype, a.device) / det[:, None, None]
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

    The loop runs over the n blocks with a few operations on the (B, k, k) blocks of all
    systems each, so its cost is the count of operations per step: the blocks are split once
    (``unbind``), positive definiteness is checked once after the loop, and 1 × 1 blocks
    (k = 1) run as scalars (the same products, bit for bit).

    Returns:
        ((B, n, k) solutions, (B,) bool: every S_i was positive definite).
    """
    if diag.shape[-1] == 1:
        x, ok = _thomas(diag[..., 0, 0], upper[..., 0, 0], rhs[..., 0])
        return x[..., None], ok
    n = diag.shape[1]
    diags, uppers, rhss = diag.unbind(1), upper.unbind(1), rhs.unbind(1)
    inv, ok = _small_inverse(diags[0])
    oks = [ok]
    y = rhss[0]
    inverses, ys = [inv], [y]
    for i in range(1, n):
        c = uppers[i - 1]
        w = inv @ c                                                      # S⁻¹ U
        inv, ok_i = _small_inverse(diags[i] - c.transpose(-1, -2) @ w)
        oks.append(ok_i)
        y = rhss[i] - rmatvec(w, y)
        inverses.append(inv)
        ys.append(y)
    xs = [matvec(inverses[-1], ys[-1])]
    for i in range(n - 2, -1, -1):
        xs.append(matvec(inverses[i], ys[i] - matvec(uppers[i], xs[-1])))
    return torch.stack(xs[::-1], 1), torch.stack(oks, 1).all(1)


def _thomas(diag: torch.Tensor, upper: torch.Tensor, rhs: torch.Tensor):
    """The Thomas algorithm for tridiagonal systems (the blocks of :func:`_block_thomas` when
    k = 1). diag: (B, n); upper: (B, n−1); rhs: (B, n).

    Returns:
        ((B, n) solutions, (B,) bool: every pivot was positive).
    """
    n = diag.shape[1]
    diags, uppers, rhss = diag.unbind(1), upper.unbind(1), rhs.unbind(1)
    pivots = [diags[0]]
    inv = 1.0 / diags[0]
    y = rhss[0]
    inverses, ys = [inv], [y]
    for i in range(1, n):
        c = uppers[i - 1]
        w = inv * c
        s = diags[i] - c * w
        pivots.append(s)
        inv = 1.0 / s
        y = rhss[i] - y * w
        inverses.append(inv)
        ys.append(y)
    xs = [inverses[-1] * ys[-1]]
    for i in range(n - 2, -1, -1):
        xs.append(inverses[i] * (ys[i] - uppers[i] * xs[-1]))
    return torch.stack(xs[::-1], 1), (torch.stack(pivots, 1) > 0).all(1)


def solve_block_tridiagonal_cols(diag: torch.Tensor, upper: torch.Tensor, rhs: torch.Tensor,
                                 ridge: float = 0.0) -> torch.Tensor:
    """:func:`solve_block_tridiagonal` for systems laid out with the blocks' axes first and
    the systems last (a structure of arrays, :data:`torchmanifold._layout.COLS`).

    Block Thomas elimination as in :func:`_block_thomas`, each step a few broadcast products
    over the contiguous batch axis (instead of batched products of B tiny matrices), the k × k
    inverses in closed form for k <= 2 and by Gauss–Jordan otherwise.

    Args:
        diag: (k, k, B, n) diagonal blocks; upper: (k, k, B, n−1) blocks (i, i+1);
            rhs: (k, B, n).
        ridge: added to the diagonal, relative to its mean (a Levenberg–Marquardt damping).

    Returns:
        (k, B, n); zeros for a system that is not positive definite (or not finite).
    """
    k, b, n = rhs.shape
    if k <= 2 and n > 1 and branches_on_data(diag) and not diag.requires_grad \
            and not upper.requires_grad and not rhs.requires_grad:
        # on the CPU: numpy's overhead per operation is lower than torch's, and the
        # recursion is ~20 operations a block on (B,) rows — the same arithmetic on the same
        # memory (the CPU policy of _device: under the accelerators' policy the torch path runs)
        with np.errstate(all="ignore"):   # as torch: a bad system gives inf/NaN, zeroed below
            return torch.from_numpy(_solve_np(diag.numpy(), upper.numpy(), rhs.numpy(), ridge))
    # the blocks of step i contiguous: (n, k, k, B)
    diags = diag.permute(3, 0, 1, 2).contiguous()
    uppers = upper.permute(3, 0, 1, 2).contiguous()
    rhss = rhs.permute(2, 0, 1).contiguous()
    if ridge > 0:
        dd = diags.diagonal(dim1=1, dim2=2)                              # (n, B, k) view
        scale = dd.mean((0, 2)).clamp_min(torch.finfo(diag.dtype).tiny)   # (B,)
        dd += ridge * scale[:, None]
    if k == 1:
        x, ok = _thomas_cols(diags[:, 0, 0].unbind(0), uppers[:, 0, 0].unbind(0),
                             rhss[:, 0].unbind(0))
    else:
        x, ok = _block_thomas_cols(diags.unbind(0), uppers.unbind(0), rhss.unbind(0))
    ok = ok & torch.isfinite(x).all(-1).all(0)
    return torch.where(ok[:, None], x, torch.zeros_like(x))


def _solve_np(diag, upper, rhs, ridge: float):
    """:func:`solve_block_tridiagonal_cols` in numpy for k <= 2 (same arguments, arrays)."""
    k = rhs.shape[0]
    diags = np.ascontiguousarray(np.moveaxis(diag, -1, 0))              # (n, k, k, B)
    uppers = np.ascontiguousarray(np.moveaxis(upper, -1, 0))
    rhss = np.ascontiguousarray(np.moveaxis(rhs, -1, 0))                # (n, k, B)
    if ridge > 0:
        dd = np.einsum("nkkb->nkb", diags)                               # a writable view
        scale = np.maximum(dd.mean((0, 1)), np.finfo(diag.dtype).tiny)   # (B,)
        dd += (ridge * scale).astype(diag.dtype)
    x, ok = (_thomas_np if k == 1 else _block_thomas_2_np)(diags, uppers, rhss)
    ok &= np.isfinite(x).all((0, 2))
    return np.where(ok[:, None], x, np.zeros((), x.dtype))


def _thomas_cols(diags, uppers, rhss):
    """The Thomas algorithm (:func:`_thomas`) on lists of (B,) diagonals, off-diagonals and
    right-hand sides, in three fused operations a step (m = c/s, s' = d − c m, y' = r − m y).

    Returns:
        ((1, B, n) solutions, (B,) bool: every pivot was positive).
    """
    n = len(diags)
    pivots, ys = [diags[0]], [rhss[0]]
    for i in range(1, n):
        m = uppers[i - 1] / pivots[-1]
        pivots.append(torch.addcmul(diags[i], uppers[i - 1], m, value=-1.0))
        ys.append(torch.addcmul(rhss[i], ys[-1], m, value=-1.0))
    xs = [ys[-1] / pivots[-1]]
    for i in range(n - 2, -1, -1):
        xs.append(torch.addcmul(ys[i], uppers[i], xs[-1], value=-1.0).div_(pivots[i]))
    ok = (torch.stack(pivots) > 0).all(0)
    return torch.stack(xs[::-1], -1)[None], ok


def _thomas_np(diags, uppers, rhss):
    """:func:`_thomas_cols` in numpy: diags (n, 1, 1, B), uppers (n−1, 1, 1, B), rhss
    (n, 1, B) arrays -> ((1, B, n) solutions, (B,) bool: every pivot was positive)."""
    d, u, r = diags[:, 0, 0], uppers[:, 0, 0], rhss[:, 0]
    n = d.shape[0]
    piv, y, x = np.empty_like(d), np.empty_like(r), np.empty_like(r)
    piv[0], y[0] = d[0], r[0]
    m = np.empty_like(d[0])
    for i in range(1, n):
        np.divide(u[i - 1], piv[i - 1], out=m)
        np.subtract(d[i], u[i - 1] * m, out=piv[i])
        np.subtract(r[i], m * y[i - 1], out=y[i])
    np.divide(y[-1], piv[-1], out=x[-1])
    for i in range(n - 2, -1, -1):
        np.subtract(y[i], u[i] * x[i + 1], out=x[i])
        x[i] /= piv[i]
    return x.T[None], (piv > 0).all(0)


def _block_thomas_2_np(diags, uppers, rhss):
    """:func:`_block_thomas_cols` for 2 × 2 blocks in numpy, entry by entry, the Schur
    complements S_i symmetric (their (0, 1) entry stands for both): diags (n, 2, 2, B), uppers
    (n−1, 2, 2, B), rhss (n, 2, B) arrays -> ((2, B, n) solutions, (B,) bool: every S_i was
    positive definite)."""
    n = diags.shape[0]
    i00, i01, i11 = (np.empty_like(diags[:, 0, 0]) for _ in range(3))     # S_i⁻¹
    p00, pdet = np.empty_like(i00), np.empty_like(i00)
    y0, y1 = np.empty_like(rhss[:, 0]), np.empty_like(rhss[:, 0])
    s00, s01, s11 = diags[0, 0, 0], diags[0, 0, 1], diags[0, 1, 1]
    y0[0], y1[0] = rhss[0, 0], rhss[0, 1]
    for i in range(n):
        if i:
            (c00, c01), (c10, c11) = uppers[i - 1]
            a, b, e = i00[i - 1], i01[i - 1], i11[i - 1]
            w00, w01 = a * c00 + b * c10, a * c01 + b * c11                # S⁻¹ U
            w10, w11 = b * c00 + e * c10, b * c01 + e * c11
            s00 = diags[i, 0, 0] - (c00 * w00 + c10 * w10)
            s01 = diags[i, 0, 1] - (c00 * w01 + c10 * w11)
            s11 = diags[i, 1, 1] - (c01 * w01 + c11 * w11)
            y0[i] = rhss[i, 0] - (w00 * y0[i - 1] + w10 * y1[i - 1])
            y1[i] = rhss[i, 1] - (w01 * y0[i - 1] + w11 * y1[i - 1])
        det = s00 * s11 - s01 * s01
        p00[i], pdet[i] = s00, det
        np.divide(s11, det, out=i00[i])
        np.divide(s00, det, out=i11[i])
        np.divide(s01, det, out=i01[i])
        np.negative(i01[i], out=i01[i])
    x0, x1 = np.empty_like(y0), np.empty_like(y1)
    x0[-1] = i00[-1] * y0[-1] + i01[-1] * y1[-1]
    x1[-1] = i01[-1] * y0[-1] + i11[-1] * y1[-1]
    for i in range(n - 2, -1, -1):
        (c00, c01), (c10, c11) = uppers[i]
        z0 = y0[i] - (c00 * x0[i + 1] + c01 * x1[i + 1])
        z1 = y1[i] - (c10 * x0[i + 1] + c11 * x1[i + 1])
        x0[i] = i00[i] * z0 + i01[i] * z1
        x1[i] = i01[i] * z0 + i11[i] * z1
    return np.stack([x0.T, x1.T]), ((p00 > 0) & (pdet > 0)).all(0)


def _small_inverse_cols(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`_small_inverse` for (k, k, B) matrices laid out batch last.

    Returns:
        ((k, k, B) inverses, (B,) bool: every pivot was positive).
    """
    k = a.shape[0]
    if k == 2:
        p, q, r, s = a[0, 0], a[0, 1], a[1, 0], a[1, 1]
        det = p * s - q * r
        inv = torch.stack([torch.stack([s, -q]), torch.stack([-r, p])]) / det
        return inv, (p > 0) & (det > 0)
    eye = torch.eye(k, dtype=a.dtype, device=a.device)[:, :, None].expand_as(a)
    aug = torch.cat([a, eye], 1)                                         # (k, 2k, B)
    ok = torch.ones(a.shape[-1], dtype=torch.bool, device=a.device)
    for p in range(k):
        pivot = aug[p, p]
        ok = ok & (pivot > 0)
        row = aug[p] / pivot                                             # (2k, B)
        aug = aug - aug[:, p:p + 1] * row[None]
        aug[p] = row
    return aug[:, k:], ok


def _block_thomas_cols(diags, uppers, rhss):
    """:func:`_block_thomas` on lists of (k, k, B) blocks and (k, B) right-hand sides.

    Returns:
        ((k, B, n) solutions, (B,) bool: every S_i was positive definite).
    """
    n = len(diags)
    inv, ok = _small_inverse_cols(diags[0])
    y = rhss[0]
    inverses, ys = [inv], [y]
    for i in range(1, n):
        c = uppers[i - 1]
        w = (inv[:, :, None] * c[None]).sum(1)                           # S⁻¹ U
        inv, ok_i = _small_inverse_cols(diags[i] - (c[:, :, None] * w[:, None]).sum(0))
        ok = ok & ok_i
        y = rhss[i] - (w * y[:, None]).sum(0)                            # r − Wᵀ y
        inverses.append(inv)
        ys.append(y)
    xs = [(inverses[-1] * ys[-1][None]).sum(1)]
    for i in range(n - 2, -1, -1):
        z = ys[i] - (uppers[i] * xs[-1][None]).sum(1)
        xs.append((inverses[i] * z[None]).sum(1))
    return torch.stack(xs[::-1], -1), ok


__all__ = ["BLOCK_ELIMINATION_BATCH", "block_tridiagonal", "solve_block_tridiagonal",
           "solve_block_tridiagonal_cols"]
