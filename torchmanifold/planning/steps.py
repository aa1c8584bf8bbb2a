"""The pieces of the path solvers: err_length and err_M of a path of waypoints and their steps
(§IV-A4), each written once over a memory layout (:mod:`torchmanifold._layout`, picked by
:func:`.layout.layout_for`).

- :func:`length_step`: the exact minimiser of err_length over tangential moves of the interior
  waypoints (one block-tridiagonal solve);
- :func:`residual_jacobian` / :func:`manifold_step`: err_M's residuals (the part of each segment
  outside the tangent space at its midpoint), their exact Jacobian (with the turn of the tangent
  space) and a Gauss–Newton step over normal moves;
- :func:`bounded_manifold_step`: the err_M step within the joint limits (the active set and
  how err_M measures segments on a face: :mod:`.faces`);
- path measures: :func:`manifold_error`, :func:`straight_line` (the data's support:
  :mod:`.support`).

A path is always (B, T, D); the frames and bases a kernel takes are stacks in its layout:
(B, n, D, k) rows first, (k, D, B, n) rows last. The geodesic (:mod:`.geodesic`), the
projection (:mod:`.projection`), manifold IK (:mod:`.ik`) and Algorithm 2 (:mod:`.obstacles`)
are built from them.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .._bases import orthonormalise, solve_upper, solve_upper_transposed
from .._layout import ROWS, Layout, Scratch, slots
from .._ops import row_dot
from ..manifold.limits import JointLimits
from .batch import any_rows
from .faces import _bounded_rows, _pick, segment_mask
from .frames import TangentField, tangent_frames
from .layout import layout_for


def length_step(path: torch.Tensor, bases: torch.Tensor, layout: Layout = ROWS
                ) -> torch.Tensor:
    """The tangential moves of the interior waypoints that minimise err_length exactly.

    min_a Σ_s ||Δ_s + U_{s+1} a_{s+1} − U_s a_s||² (U of the endpoints = 0) is a quadratic with
    the block-tridiagonal Hessian 2·[2I on the diagonal, −U_iᵀU_{i+1} beside it], positive
    definite like a discrete Laplacian with fixed ends.

    Args:
        path: (B, T, D), T >= 3; bases: orthonormal tangent bases U_i at the interior
            waypoints, (B, T−2, D, d) (rows last: (d, D, B, T−2)).

    Returns:
        (B, T−2, D) moves U_i a_i.
    """
    lo = layout
    u = bases
    p = lo.from_path(path)
    later, earlier = lo.LATER, lo.EARLIER                               # along T
    delta = p[later] - p[earlier]                                        # Δ (B, T−1)
    rhs = lo.coords(u, delta[later] - delta[earlier])
    upper = lo.gram(u[earlier], u[later]).neg_()
    diag = lo.eye(lo.count(u), lo.rows_of(rhs, 1), rhs, 2.0)
    step = lo.solve_block_tridiagonal(diag, upper, rhs)
    return lo.to_path(lo.combine(u, step))


@dataclass
class _Segments:
    """err_M's pieces for every segment s of a batch of paths, flattened to S = B(T−1) rows
    (vectors and stacks in the layout's form).

    delta (D per row) segment Δ_s; mids (D) midpoints; f (K) features; u (d vectors)
    orthonormal tangent basis and r_tri (d, d) with H = U R; eps (d) with H ε = PΔ (None where
    not wanted); resid (D) r_s = (I − P)Δ_s.
    """

    delta: torch.Tensor
    mids: torch.Tensor
    f: torch.Tensor
    u: torch.Tensor
    r_tri: torch.Tensor
    eps: torch.Tensor | None
    resid: torch.Tensor


def _segments(field: TangentField, p: torch.Tensor, layout: Layout = ROWS,
              seg_mask: "FaceSegments | None" = None, scratch: Scratch | None = None,
              eps: bool = True) -> _Segments:
    """:class:`_Segments` of paths p in the layout's form ((B, T, D) or (D, B, T)); without
    ``eps`` (the residuals alone wanted) its ε is None."""
    lo, slot = layout, slots(scratch)
    p1, p0 = p[lo.LATER], p[lo.EARLIER]                                  # along T
    delta = lo.flat(p1 - p0, 1)
    mids = lo.flat(0.5 * (p1 + p0), 1)
    f = field.features(mids, lo, slot.get("features"))
    h = field.tangent_of_features(f, lo, slot.get("h"))
    if seg_mask is None:
        u = orthonormalise(h, lo, signs=False)      # err_M and its Jacobian: basis-invariant
        r_tri = lo.gram(u, h, slot.get("r_tri"))                             # (d, d) upper
    else:
        # a segment along a face: its tangent space runs in it. With several joints held
        # along a face, the masked H can have fewer than d independent columns: such a
        # column is dropped (u_i = 0, R's row i the unit row: ε_i = 0 solves H ε = PΔ, and
        # R⁻ᵀ's component i meets only u_i = 0)
        h = lo.mask(h, lo.flat(lo.from_path(seg_mask.rows), 1))
        u, keep = orthonormalise(h, lo, drop=True)
        r_tri = lo.scale_rows(lo.gram(u, h), keep) + lo.diag(1.0 - keep)
    coef = lo.coords(u, delta, slot.get("u_delta"))                          # UᵀΔ
    resid = torch.sub(delta, lo.combine(u, coef, slot.get("resid")))
    if seg_mask is not None:             # segments across a kink carry no residual
        resid = lo.scale(resid, seg_mask.weight.reshape(-1))
    return _Segments(delta, mids, f, u, r_tri, solve_upper(r_tri, coef, lo) if eps else None,
                     resid)


def segment_residuals(model, path: torch.Tensor, limits: JointLimits | None = None
                      ) -> torch.Tensor:
    """The part of each segment outside the tangent space at its midpoint (err_M's residuals).

    Args:
        path: (B, T, D).
        limits: optional joint limits: a segment along a face is measured against the tangent
            space along that face (:func:`segment_mask`).

    Returns:
        (B, T−1, D) residuals r_s = (I − P(q̄_s))Δ_s, Δ_s = q_{s+1} − q_s, q̄_s its midpoint.
    """
    field = TangentField.of(model, path)
    seg_mask = segment_mask(limits, path)
    b, t = path.shape[:2]
    lo = layout_for(field, b * (t - 1), bounded=seg_mask is not None)
    resid = _segments(field, lo.from_path(path), lo, seg_mask, eps=False).resid
    return lo.to_path(lo.unflat(resid, 1, (b, t - 1)))


def manifold_error(model, path: torch.Tensor, limits: JointLimits | None = None) -> torch.Tensor:
    """The share of a path's segments off the learnt tangent spaces:
    sqrt(Σ ||(I − P(q̄))Δ||² / Σ ||Δ||²) over its segments; 0 for a path of one point.
    (B, T, D) -> (B,)."""
    r = segment_residuals(model, path, limits)
    seg2 = (path[:, 1:] - path[:, :-1]).pow(2).sum((1, 2))
    return torch.where(seg2 > 0, (r.pow(2).sum((1, 2)) / seg2.clamp_min(
        torch.finfo(path.dtype).tiny)).sqrt(), torch.zeros_like(seg2))


def residual_jacobian(model, path: torch.Tensor, v: torch.Tensor,
                      seg_mask: "FaceSegments | None" = None):
    """err_M's residuals and their exact Jacobian blocks with respect to normal moves.

    Moving waypoint q_s by v moves segment s's Δ by −v and its midpoint by v/2; moving q_{s+1}
    moves Δ by +v and the midpoint by v/2:

        ∂r_s/∂b_before = −N_s V − ½ dP[V]Δ_s,   ∂r_s/∂b_after = N_s V − ½ dP[V]Δ_s,

    with N = I − P and the turn of the projection as the midpoint moves by w, in closed form:
    H = U R, P = H G⁻¹Hᵀ, dH[w] = Σ_k Θ_k ∂f_k/∂q̄·w with ∂f_k/∂q̄ = −f_k (q̄ − μ_k)/σ², and

        dP[w]Δ = N dH[w] ε + U R⁻ᵀ dH[w]ᵀ r      (ε: H ε = PΔ; r = NΔ).

    The turn matters: with the projectors held fixed the Gauss–Newton step can raise err_M on a
    curved manifold. Both blocks are computed together (:func:`_jacobian_blocks`).

    Args:
        path: (B, T, D), T >= 3; v: (B, n, D, c) normal bases at the moving waypoints: the
            n = T−2 interior ones, or n = T−1 when the last waypoint moves too (a free end).
        seg_mask: optional :func:`segment_mask` (H's masked rows, and dH's, are 0).

    Returns:
        ((B, T−1, D) residuals, (B, T−1, D, c) ∂r_s/∂b of the waypoint before segment s,
        (B, T−1, D, c) ∂r_s/∂b of the waypoint after it); blocks of fixed waypoints are 0.
    """
    b, t, dim = path.shape
    c = v.shape[-1]
    field = TangentField.of(model, path)
    seg = _segments(field, path, ROWS, seg_mask)
    blocks = _jacobian_blocks(field, seg, v, t, ROWS, seg_mask)          # (S, 2c, D)
    shape = (b, t - 1, c, dim)
    before = blocks[:, :c].reshape(shape).transpose(-1, -2)
    after = blocks[:, c:].reshape(shape).transpose(-1, -2)
    return seg.resid.reshape(b, t - 1, dim), before, after


def _jacobian_blocks(field: TangentField, seg: _Segments, moves: torch.Tensor, t: int,
                     layout: Layout, seg_mask: "FaceSegments | None" = None,
                     scratch: Scratch | None = None) -> torch.Tensor:
    """:func:`residual_jacobian`'s blocks [∂r_s/∂b_beforeᵀ; ∂r_s/∂b_afterᵀ] as 2c vectors of D
    per segment, over rows (S, 2c) ((S, 2c, D); rows last (D, 2c, S)).

    With σ = −1 (before) and +1 (after) and w the moving direction, each block is
    y − U(Uᵀy + ½ R⁻ᵀ dHᵀ r) with y = σw − ½ dH ε."""
    lo, slot = layout, slots(scratch)
    w = lo.directions(moves, t)                                          # D per (S, 2c)
    sigma = _signs(w.shape[1] // 2, w)
    # dH along each direction w (the midpoint moves by w)
    dh = field.tangent_slopes(seg.f, seg.mids, w, lo, slot)             # (D, d) per (S, 2c)
    if seg_mask is not None:
        dh = lo.mask(dh, lo.inner(lo.flat(lo.from_path(seg_mask.rows), 1), 1))
    y = lo.combine_shared(dh, lo.inner(seg.eps, 1), slot.get("g"))           # dH ε
    ht = lo.coords(dh, lo.inner(seg.resid, 1), slot.get("ht"))               # dHᵀ r
    del dh
    half_turn = solve_upper_transposed(seg.r_tri, ht, lo, slot.get("half_turn")).mul_(0.5)
    y = y.mul_(-0.5).addcmul_(sigma, w)                                  # σw − ½ dH ε
    u = lo.inner(seg.u, 2)
    a = lo.coords_each(u, y, slot.get("a")).add_(half_turn)
    blocks = y.sub_(lo.combine_each(u, a, slot.get("ua")))
    if seg_mask is not None:
        blocks = lo.scale(blocks, lo.inner(seg_mask.weight.reshape(-1), 0))
    return blocks


_SIGNS: dict = {}


def _signs(c: int, like: torch.Tensor) -> torch.Tensor:
    """σ: (1, 2c, 1) −1 for the c directions before, +1 for the c after (cached, read only)."""
    key = (c, like.dtype, like.device)
    out = _SIGNS.get(key)
    if out is None:
        with torch.inference_mode(False):
            out = _SIGNS[key] = torch.cat([like.new_full((c,), -1.0),
                                           like.new_ones(c)]).view(1, 2 * c, 1)
    return out


def manifold_step(model, path: torch.Tensor, frames: torch.Tensor,
                  mask: torch.Tensor | None = None,
                  seg_mask: "FaceSegments | None" = None, layout: Layout = ROWS,
                  scratch: Scratch | None = None) -> torch.Tensor:
    """A Gauss–Newton step on err_M over normal moves q_i + V_i b_i of the moving waypoints.

    r_s(b) ≈ r_s + A_s b_s + C_s b_{s+1} (A, C from :func:`residual_jacobian`); the normal
    equations are block tridiagonal: C_{j}ᵀC_{j} + A_{j+1}ᵀA_{j+1} on the diagonal (segment j
    ends at moving waypoint j, segment j+1 starts there), A_{j+1}ᵀC_{j+1} beside it, right-hand
    side −(C_jᵀr_j + A_{j+1}ᵀr_{j+1}).

    With joint limits, a waypoint's coordinates held at a bound (``mask`` 0) do not move: its
    moves are M V_i b_i (M zeroes the held rows; the frames come from the masked tangent space,
    :func:`.frames.tangent_frames` with the mask, so M V_i spans the normal directions within
    the face), and ||(I − M) V_i b_i||² is added to the objective, which removes the null space
    of M V_i without biasing the moves.

    Args:
        path: (B, T, D), T >= 3; frames: the frames at the moving waypoints, (B, n, D, D)
            (rows last: (D, D, B, n)): the n = T−2 interior ones, or n = T−1 with the last
            waypoint free (projection).
        mask: optional (B, n, D) 1 for a free coordinate, 0 for one held at a bound.
        seg_mask: optional :func:`segment_mask` of the path.
        scratch: buffers kept over a solve's iterations (rows last).

    Returns:
        (B, n, D) moves V_i b_i.
    """
    lo = layout
    field = TangentField.of(model, path)
    b, t = path.shape[:2]
    d, dim = field.d, path.shape[-1]
    v = lo.sub(frames, slice(None), slice(d, None))                       # normal stack
    n, c = lo.rows_of(v, 2)[-1], dim - d
    moves = v if mask is None else lo.mask(v, lo.from_path(mask))
    seg = _segments(field, lo.from_path(path), lo, seg_mask, scratch)
    blocks = lo.swap(_jacobian_blocks(field, seg, moves, t, lo, seg_mask, scratch))
    # every product of the normal equations from two per segment: the Gram matrix of its
    # blocks [AᵀA, AᵀC; CᵀA, CᵀC] and [Aᵀr; Cᵀr] (A: before, C: after)
    slot = slots(scratch)
    gram = lo.unflat(lo.gram(blocks, blocks, slot.get("gram")), 2, (b, t - 1))
    # Aᵀr, Cᵀr: the blocks' components as a stack's vectors, r their coefficients
    proj = lo.unflat(lo.combine(lo.swap(blocks), seg.resid, slot.get("proj")), 1, (b, t - 1))
    first, after = slice(None, c), slice(c, None)
    head, tail = slice(None, n), slice(1, n + 1)
    # a free end (n = T−1): no segment starts at the last waypoint, which has no tail term;
    # the tail terms are added to the first T−2 waypoints' (all of them with both ends fixed)
    def tails(x, *small):
        return x if n == t - 2 else lo.pick(x, slice(None, t - 2), *small)
    diag = lo.pick(gram, head, after, after)         # gram's own (C C) blocks, added in place
    tails(diag, slice(None), slice(None)).add_(lo.pick(gram, tail, first, first))
    if mask is not None:                 # ||(I − M) V b||²: the held directions
        held = lo.mask(v, 1.0 - lo.from_path(mask))
        diag = diag + lo.gram(held, held)
    upper = lo.pick(gram, slice(1, n), first, after)                     # A_{j+1}ᵀC_{j+1}
    rhs = lo.pick(proj, head, after).neg()
    tails(rhs, slice(None)).sub_(lo.pick(proj, tail, first))
    step = lo.solve_block_tridiagonal(diag, upper, rhs, ridge=1e-9)
    return lo.to_path(lo.combine(moves, step))


def bounded_manifold_step(field: TangentField, limits: JointLimits | None, path: torch.Tensor,
                          frames: torch.Tensor, free_kinks: bool | None = None,
                          rows: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`manifold_step` within the joint limits.

    The coordinates on a bound are held (the set of optima runs along the bound, where the
    smooth field carries on past it): the step is taken with the frames of the tangent space
    along the face (:func:`tangent_frames` with the mask) and the segments along a face
    measured in it (:func:`segment_mask`); the caller makes it a box step. Queries with no
    waypoint on a bound take the unbounded step. (Releasing a coordinate whose unbounded step
    points back into the box was tried: the smooth field's unbounded step has no reliable sign
    on a face — on kuka_min_norm_wide it broke idempotence and moved no projection closer to
    the oracle.)

    Args:
        path: (B, T, D); frames: (B, n, D, D) unbounded frames at the moving waypoints (the
            n = T−2 interior ones, or n = T−1 with a free end); free_kinks: see
            :func:`segment_mask`; rows: optional (B,) bool, some waypoint of the path lies on a
            bound (``faces._bounded_rows(limits, path)``, when the caller has it).

    Returns:
        (B, n, D) moves; exactly :func:`manifold_step`'s for queries with nothing held.
    """
    n = frames.shape[1]
    if rows is None and limits is not None:
        rows = _bounded_rows(limits, path)
    if not any_rows(rows):
        return manifold_step(field, path, frames)
    fix = manifold_step(field, path, frames)
    moving = path[:, 1:1 + n]
    held = limits.side(moving) != 0
    mask = (~held).to(path.dtype)
    held_frames = tangent_frames(field, moving, mask)
    fix_held = manifold_step(field, path, held_frames, mask, segment_mask(limits, path, free_kinks))
    return _pick(rows, fix_held, fix)


def straight_line(start: torch.Tensor, goal: torch.Tensor, num_points: int) -> torch.Tensor:
    """(B, D), (B, D) -> (B, T, D) evenly spaced points on the segment."""
    frac = torch.linspace(0.0, 1.0, num_points, dtype=start.dtype, device=start.device)
    path = start[:, None] + frac[None, :, None] * (goal - start)[:, None]
    path[:, -1] = goal
    return path


def _moved(path: torch.Tensor, move: torch.Tensor, limits: JointLimits | None
           ) -> tuple[torch.Tensor, torch.Tensor, bool]:
    """Move the interior waypoints of (B, T, D) paths by (B, T−2, D), by box steps when there
    are limits; returns (the moved paths, the moves made, whether every moved waypoint is known
    to lie strictly inside the limits before and after the move: :meth:`JointLimits.move_inside`;
    True without limits)."""
    inner = path[:, 1:-1]
    inside = True
    if limits is not None:
        move, inside = limits.move_inside(inner, move)
    return torch.cat([path[:, :1], inner + move, path[:, -1:]], 1), move, inside


def _clip(move: torch.Tensor, limit: torch.Tensor | None) -> torch.Tensor:
    """Scale each waypoint's move (B, n, D) to at most limit (B,) (None: unchanged)."""
    if limit is None:
        return move
    size = row_dot(move, move).sqrt().clamp_min(torch.finfo(move.dtype).tiny)
    return move * (limit[:, None] / size).clamp(max=1.0)[..., None]


__all__ = ["bounded_manifold_step", "length_step", "manifold_error", "manifold_step",
           "residual_jacobian", "segment_residuals", "straight_line"]
