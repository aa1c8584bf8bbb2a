"""The path solvers' steps for wide batches, in a structure-of-arrays layout.

:mod:`.steps` holds its per-segment algebra in stacks of tiny matrices, (S, D, d) and the like:
on the CPU a batched product of S tiny matrices costs ~35 ns a matrix and a product broadcast
over a short last axis runs ~10× slower than a contiguous one, so for thousands of segments the
err_M step, the frames and the length step are bound by those few-element inner loops. Here the
small axes lead and the S = B(T−1) (or B(T−2)) rows trail, contiguous: every product is a
broadcast multiply and a sum over a leading axis (a vectorised loop over S), and the features
and their derivatives are (K, D) × (D, S) products — 3–5× faster per operation at
S ≈ 20 000 (end to end: bench/bench_geodesic.py --batching). Short contractions run as chains
of fused multiply-adds that allocate only their result, and the err_M step keeps its big tables
in a :class:`Scratch` over a solve's iterations: fresh memory of this size costs page faults.
The maths is that of :mod:`.steps` operation for operation, in another order of summation
(results equal to rounding, tests/planning/test_wide.py).

Layout: a vector per row is (D, S); a basis of k vectors per row is (k, D, S) (vector j is
[j, :, s]); paths are (D, B, T). The solvers switch here from :data:`WIDE_MIN_ROWS` rows on
(:func:`wide`), below which the few larger operations of :mod:`.steps` win; a piecewise model
(``field.layout``) stays there.
"""
from __future__ import annotations

import torch

from .._linalg import solve_block_tridiagonal_cols
from .frames import TangentField

#: segment rows from which a path step runs in this layout (below, :mod:`.steps`)
WIDE_MIN_ROWS = 1024


def wide(field: TangentField, rows: int) -> bool:
    """Whether a step over ``rows`` segments (or waypoints) of ``field`` runs here."""
    return rows >= WIDE_MIN_ROWS and field.layout is None


#: contractions over at most this many terms run as a chain of fused multiply-adds
CHAIN_TERMS = 4


def contract(a: torch.Tensor, b: torch.Tensor, dim: int, out=None) -> torch.Tensor:
    """Σ over ``dim`` of a·b (broadcasting): over a short axis as a chain of fused
    multiply-adds that allocates only the result (a broadcast product of the full size would
    be a temporary as large as the inputs, and fresh memory costs page faults at this size);
    ``out``: a buffer of the result's size."""
    n = max(a.shape[dim], b.shape[dim])
    if n > CHAIN_TERMS:
        return torch.sum(a * b, dim, out=out)
    a, b = a.unbind(dim) if a.shape[dim] == n else [a.squeeze(dim)] * n, \
        b.unbind(dim) if b.shape[dim] == n else [b.squeeze(dim)] * n
    out = torch.mul(a[0], b[0], out=out)
    for x, y in zip(a[1:], b[1:]):
        out.addcmul_(x, y)
    return out


def _like(scratch, name: str, a: torch.Tensor, b: torch.Tensor, dim: int):
    """A scratch buffer for :func:`contract` (a, b, dim)'s result (None without scratch)."""
    if scratch is None:
        return None
    shape = torch.broadcast_shapes(a.shape, b.shape)
    return scratch.get(name, shape[:dim] + shape[dim + 1:], a)


def _sigma(field: TangentField) -> torch.Tensor:
    """σ as a scalar or (K, 1), to broadcast over (K, S) features."""
    s = field.sigma
    return s[:, None] if s.dim() == 1 else s


class Scratch:
    """Buffers for the big per-row tables of :func:`manifold_step`, kept over the iterations
    of one solve: allocating them afresh each iteration costs page faults (the C allocator
    hands memory of this size back to the system when it is freed). A buffer serves any
    request up to its size (the batch shrinks as queries converge)."""

    def __init__(self):
        self.buffers: dict = {}

    def get(self, name: str, shape, like: torch.Tensor) -> torch.Tensor:
        """A contiguous (shape) tensor of like's dtype and device (uninitialised)."""
        numel = 1
        for n in shape:
            numel *= n
        buf = self.buffers.get(name)
        if buf is None or buf.numel() < numel or buf.dtype != like.dtype \
                or buf.device != like.device:
            buf = self.buffers[name] = like.new_empty(numel)
        return buf[:numel].view(shape)


def _out(scratch: "Scratch | None", name: str, shape, like: torch.Tensor):
    return None if scratch is None else scratch.get(name, shape, like)


def features(field: TangentField, x: torch.Tensor, scratch: Scratch | None = None
             ) -> torch.Tensor:
    """RBF features (the model's :func:`rbf_features`). x: (D, S) -> (K, S)."""
    k, s = field.centres.shape[0], x.shape[-1]
    f = torch.addmm(field._centre_sq[:, None], field.centres, x, alpha=-2.0,
                    out=_out(scratch, "features", (k, s), x))            # (K, S)
    two_var = 2.0 * _sigma(field) ** 2
    return f.add_(contract(x, x, 0)).clamp_min_(0.0).div_(-two_var).exp_()


def tangent_rows(field: TangentField, f: torch.Tensor, scale=None, out=None) -> torch.Tensor:
    """H_θ's columns as rows: (K, S...) features -> (d, D, S...), H[:, j] = out[j] (with
    ``scale``, a scalar or (K,), Θ_k scale_k; ``out`` a buffer of the result's size)."""
    theta = field.theta.permute(1, 0, 2).reshape(field.d * field.dim, -1)       # (d D, K)
    if scale is not None:
        theta = theta * scale
    flat = f.reshape(f.shape[0], -1)
    if out is not None:
        out = out.view(theta.shape[0], flat.shape[1])
    return torch.mm(theta, flat, out=out).reshape(field.d, field.dim, *f.shape[1:])


def orthonormalise(h: torch.Tensor) -> torch.Tensor:
    """Gram–Schmidt twice (:func:`.frames.orthonormalise`). h: (d, D, S) -> (d, D, S)."""
    tiny = torch.finfo(h.dtype).tiny
    cols: list[torch.Tensor] = []
    for j in range(h.shape[0]):
        v = h[j]
        for _ in range(2):
            for u in cols:
                v = v - contract(u, v, 0) * u
        cols.append(v * torch.rsqrt(contract(v, v, 0).clamp_min_(tiny)))
    return torch.stack(cols)


def householder_rows(h: torch.Tensor) -> torch.Tensor:
    """The frames of :func:`.frames.householder_frame` as rows: h (d, D, S) full-rank columns
    (as rows) -> (D, D, S) Qᵀ, whose rows 0 … d−1 span h's columns and the rest their normal."""
    d, dim, s = h.shape
    tiny = torch.finfo(h.dtype).tiny
    a = h.clone()
    q = None
    for k in range(d):
        x = a[k, k:]                                                     # (D−k, S)
        norm = contract(x, x, 0).sqrt_()
        sign = torch.where(x[0] >= 0, 1.0, -1.0).to(h.dtype)
        v = x.clone()
        v[0] += sign * norm                                              # x + sign(x₀)|x| e₁
        v = v * torch.rsqrt(contract(v, v, 0).clamp_min_(tiny))
        if k + 1 < d:                            # reflect the remaining columns
            rest = a[k + 1:, k:]
            a[k + 1:, k:] = rest - 2.0 * contract(rest, v[None], 1)[:, None] * v
        full = torch.cat([v.new_zeros(k, s), v]) if k else v            # (D, S)
        if q is None:                            # Qᵀ = I − 2vvᵀ
            q = -2.0 * full[:, None] * full[None]
            q.diagonal(dim1=0, dim2=1).add_(1.0)
        else:                                    # Qᵀ ← H_k Qᵀ
            q.addcmul_(full[:, None], contract(full[:, None], q, 0)[None], value=-2.0)
    return q


def tangent_frames(field: TangentField, x: torch.Tensor) -> torch.Tensor:
    """:func:`.frames.tangent_frames` as rows: x (D, S) states -> (D, D, S), rows 0 … d−1 an
    orthonormal tangent basis, rows d … D−1 a normal one."""
    return householder_rows(tangent_rows(field, features(field, x)))


def tangent_projection(field: TangentField, x: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """P(x) v, the projection onto the tangent space at x, of (S, D) states and vectors:
    (S, D). (:func:`.frames.tangent_bases` U, then U Uᵀ v.)"""
    u = orthonormalise(tangent_rows(field, features(field, x.T)))         # (d, D, S)
    return contract(u, contract(u, v.T[None], 1)[:, None], 0).T


def waypoint_frames(field: TangentField, path: torch.Tensor) -> torch.Tensor:
    """:func:`tangent_frames` at the interior waypoints of (B, T, D) paths: (D, D, B, T−2)."""
    b, t, dim = path.shape
    x = path[:, 1:-1].permute(2, 0, 1).reshape(dim, -1)
    return tangent_frames(field, x).reshape(dim, dim, b, t - 2)


def _solve_upper(r: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """R x = z per row by back substitution. r: (d, d, S) upper; z: (d, ..., S)."""
    d = r.shape[0]
    x: list = [None] * d
    for i in reversed(range(d)):
        acc = z[i]
        for k in range(i + 1, d):
            acc = acc - r[i, k] * x[k]
        x[i] = acc / r[i, i]
    return torch.stack(x)


def _solve_upper_transposed(r: torch.Tensor, z: torch.Tensor, out=None) -> torch.Tensor:
    """Rᵀ y = z per row by forward substitution. r: (d, d, S) upper; z: (d, ..., S); out: a
    buffer of z's shape."""
    d = r.shape[0]
    y: list = [None] * d
    for i in range(d):
        acc = z[i]
        for k in range(i):
            acc = acc - r[k, i] * y[k]
        y[i] = acc / r[i, i]
    return torch.stack(y, out=out)


def segments(field: TangentField, p: torch.Tensor, scratch: Scratch | None = None):
    """err_M's per-segment pieces (:func:`.steps._segments`) of paths p (D, B, T).

    Returns:
        (delta (D, S), mids (D, S), f (K, S), u (d, D, S) orthonormal tangent rows, r_tri
        (d, d, S) with H = U R, eps (d, S) with H ε = PΔ, resid (D, S) (I − P)Δ), S = B(T−1).
    """
    dim = p.shape[0]
    delta = (p[:, :, 1:] - p[:, :, :-1]).reshape(dim, -1)
    mids = (0.5 * (p[:, :, 1:] + p[:, :, :-1])).reshape(dim, -1)
    f = features(field, mids, scratch)
    h = tangent_rows(field, f, out=_out(scratch, "h", (field.d, dim, f.shape[1]), f))
    # h: (d, D, S)
    u = orthonormalise(h)
    r_tri = contract(u[:, None], h[None], 2, _like(scratch, "r_tri", u[:, None], h[None], 2))
    coef = contract(u, delta[None], 1, _like(scratch, "u_delta", u, delta[None], 1))   # UᵀΔ
    resid = torch.sub(delta, contract(u, coef[:, None], 0, _like(scratch, "resid", u,
                                                                  coef[:, None], 0)))
    return delta, mids, f, u, r_tri, _solve_upper(r_tri, coef), resid


def segment_residuals(field: TangentField, path: torch.Tensor) -> torch.Tensor:
    """:func:`.steps.segment_residuals` without limits: (B, T, D) -> (B, T−1, D)."""
    b, t, dim = path.shape
    resid = segments(field, path.permute(2, 0, 1).contiguous())[-1]
    return resid.reshape(dim, b, t - 1).permute(1, 2, 0)


def manifold_step(field: TangentField, path: torch.Tensor, normals: torch.Tensor,
                  scratch: Scratch | None = None) -> torch.Tensor:
    """:func:`.steps.manifold_step` without limits: a Gauss–Newton step on err_M over normal
    moves of the moving waypoints (its docstring has the maths).

    Args:
        path: (B, T, D), T >= 3; normals: (c, D, B, n) orthonormal normal rows at the n = T−2
            interior waypoints (or n = T−1 with the last waypoint free), c = D − d.

    Returns:
        (B, n, D) moves.
    """
    b, t, dim = path.shape
    c, n, t1 = normals.shape[0], normals.shape[-1], t - 1
    p = path.permute(2, 0, 1).contiguous()                               # (D, B, T)
    delta, mids, f, u, r_tri, eps, resid = segments(field, p, scratch)
    s_rows = delta.shape[-1]
    # per segment s the moving directions of waypoint s, then of waypoint s+1 (0 when fixed)
    vt = normals.transpose(0, 1)                                         # (D, c, B, n)
    w = p.new_zeros(dim, 2, c, b, t1)
    w[:, 0, :, :, 1:] = vt[..., :t1 - 1]
    w[:, 1, :, :, :n] = vt
    w = w.reshape(dim, 2 * c, s_rows)                                    # (D, 2c, S)
    # dH along each direction w (the midpoint moves by w): ∂f_k/∂q̄·w = f_k (μ_k − q̄)·w / σ²,
    # 1/σ² folded into Θ; the big temporaries are freed as soon as they are used
    k = field.centres.shape[0]
    coef = torch.mm(field.centres, w.reshape(dim, -1),
                    out=_out(scratch, "coef", (k, 2 * c * s_rows), w)).view(k, 2 * c, s_rows)
    # coef: (K, 2c, S) μ·w
    coef.sub_(contract(w, mids[:, None], 0, _like(scratch, "mids_w", w, mids[:, None], 0)))
    coef.mul_(f[:, None])
    del f
    dh = tangent_rows(field, coef, scale=1.0 / field.sigma ** 2,
                      out=_out(scratch, "dh", (field.d * dim, 2 * c * s_rows), coef))
    # dh: (d, D, 2c, S)
    del coef
    g = contract(dh, eps[:, None, None], 0,                              # dH ε (D, 2c, S)
                 _like(scratch, "g", dh, eps[:, None, None], 0))
    ht = contract(dh, resid[None, :, None], 1,                           # dHᵀ r (d, 2c, S)
                  _like(scratch, "ht", dh, resid[None, :, None], 1))
    del dh
    half_turn = _solve_upper_transposed(r_tri, ht, _out(scratch, "half_turn", ht.shape, ht))
    half_turn.mul_(0.5)                                                  # (d, 2c, S)
    # y = σw − ½ dH ε with σ = −1 before, +1 after; blocks = y − U(Uᵀy + ½ R⁻ᵀ dHᵀ r)
    y = g.mul_(-0.5)
    y[:, :c] -= w[:, :c]
    y[:, c:] += w[:, c:]
    a = contract(u[:, :, None], y[None], 1, _like(scratch, "a", u[:, :, None], y[None], 1))
    a.add_(half_turn)                                                    # (d, 2c, S)
    blocks = y.sub_(contract(u[:, :, None], a[:, None], 0,               # (D, 2c, S)
                             _like(scratch, "ua", u[:, :, None], a[:, None], 0)))
    gram = contract(blocks[:, :, None], blocks[:, None], 0,
                    _like(scratch, "gram", blocks[:, :, None], blocks[:, None], 0))
    gram = gram.reshape(2 * c, 2 * c, b, t1)
    proj = contract(blocks, resid[:, None], 0, _like(scratch, "proj", blocks, resid[:, None], 0))
    proj = proj.reshape(2 * c, b, t1)
    if n == t1:                          # a free end: no segment starts at the last waypoint
        gram = torch.cat([gram, gram.new_zeros(2 * c, 2 * c, b, 1)], -1)
        proj = torch.cat([proj, proj.new_zeros(2 * c, b, 1)], -1)
    diag = gram[c:, c:, :, :n] + gram[:c, :c, :, 1:n + 1]
    upper = gram[:c, c:, :, 1:n]
    rhs = -(proj[c:, :, :n] + proj[:c, :, 1:n + 1])
    step = solve_block_tridiagonal_cols(diag, upper, rhs, ridge=1e-9)   # (c, B, n)
    return contract(normals, step[:, None], 0).permute(1, 2, 0)


def length_step(path: torch.Tensor, tangents: torch.Tensor) -> torch.Tensor:
    """:func:`.steps.length_step`: the tangential moves of the interior waypoints that
    minimise err_length exactly.

    Args:
        path: (B, T, D), T >= 3; tangents: (d, D, B, T−2) orthonormal tangent rows.

    Returns:
        (B, T−2, D) moves.
    """
    d = tangents.shape[0]
    p = path.permute(2, 0, 1)                                            # (D, B, T)
    delta = p[:, :, 1:] - p[:, :, :-1]
    lap = delta[:, :, 1:] - delta[:, :, :-1]                             # Δ_{i+1} − Δ_i
    rhs = contract(tangents, lap[None], 1)                               # (d, B, n)
    upper = contract(tangents[:, None, :, :, :-1], tangents[None, :, :, :, 1:], 2).neg_()
    diag = torch.zeros_like(rhs[:, None]).expand(d, d, *rhs.shape[1:]).clone()
    diag.diagonal(dim1=0, dim2=1).fill_(2.0)
    step = solve_block_tridiagonal_cols(diag, upper, rhs)                 # (d, B, n)
    return contract(tangents, step[:, None], 0).permute(1, 2, 0)


__all__ = ["WIDE_MIN_ROWS", "features", "householder_rows", "length_step", "manifold_step",
           "orthonormalise", "segment_residuals", "segments", "tangent_frames",
           "tangent_projection", "tangent_rows", "waypoint_frames", "wide"]
