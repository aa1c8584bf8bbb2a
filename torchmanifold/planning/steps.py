"""The pieces of the path solvers: err_length and err_M of a path of waypoints and their steps
(§IV-A4), within the joint limits.

- :func:`length_step`: the exact minimiser of err_length over tangential moves of the interior
  waypoints (one block-tridiagonal solve);
- :func:`residual_jacobian` / :func:`manifold_step`: err_M's residuals (the part of each segment
  outside the tangent space at its midpoint), their exact Jacobian (with the turn of the tangent
  space) and a Gauss–Newton step over normal moves;
- joint limits: :func:`face_frames` (tangent spaces along the faces of the box the waypoints press
  on), :func:`segment_mask` (segments along a face or across a kink),
  :func:`bounded_manifold_step`;
- path measures: :func:`manifold_error`, :func:`support_distance`, :func:`straight_line`.

The geodesic (:mod:`.geodesic`), the projection (:mod:`.projection`), manifold IK (:mod:`.ik`)
and Algorithm 2 (:mod:`.obstacles`) are built from them.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .._linalg import _solve_upper, _solve_upper_transposed, solve_block_tridiagonal
from .._ops import matvec, nearest, rmatvec, row_dot
from ..manifold.limits import JointLimits
from ..manifold.model import TangentSpaceModel
from . import wide as _wide
from .batch import any_rows
from .frames import TangentField, householder_frame, orthonormalise, tangent_frames


def length_step(path: torch.Tensor, bases: torch.Tensor) -> torch.Tensor:
    """The tangential moves of the interior waypoints that minimise err_length exactly.

    min_a Σ_s ||Δ_s + U_{s+1} a_{s+1} − U_s a_s||² (U of the endpoints = 0) is a quadratic with
    the block-tridiagonal Hessian 2·[2I on the diagonal, −U_iᵀU_{i+1} beside it], positive
    definite like a discrete Laplacian with fixed ends.

    Args:
        path: (B, T, D), T >= 3; bases: (B, T−2, D, d) orthonormal tangent bases U_i at the
            interior waypoints.

    Returns:
        (B, T−2, D) moves U_i a_i.
    """
    b, n, d = path.shape[0], path.shape[1] - 2, bases.shape[-1]
    u = bases
    delta = path[:, 1:] - path[:, :-1]                                   # (B, T−1, D)
    rhs = rmatvec(u, delta[:, 1:] - delta[:, :-1])                       # (B, n, d)
    eye = torch.eye(d, dtype=path.dtype, device=path.device)
    diag = (2.0 * eye).expand(b, n, d, d)
    upper = -(u[:, :-1].transpose(-1, -2) @ u[:, 1:])
    return matvec(u, solve_block_tridiagonal(diag, upper, rhs))


@dataclass
class _Segments:
    """err_M's pieces for every segment s of a batch of paths, flattened to S = B(T−1) rows.

    delta (S, D) segment Δ_s; mids (S, D) midpoints; f (S, K) features; u (S, D, d) orthonormal
    tangent basis and r_tri (S, d, d) with H = U R; eps (S, d) with H ε = PΔ; resid (S, D)
    r_s = (I − P)Δ_s.
    """

    delta: torch.Tensor
    mids: torch.Tensor
    f: torch.Tensor
    u: torch.Tensor
    r_tri: torch.Tensor
    eps: torch.Tensor
    resid: torch.Tensor


def _segments(field: TangentField, path: torch.Tensor,
              seg_mask: "FaceSegments | None" = None) -> _Segments:
    dim = path.shape[-1]
    delta = (path[:, 1:] - path[:, :-1]).reshape(-1, dim)
    mids = (0.5 * (path[:, 1:] + path[:, :-1])).reshape(-1, dim)
    f = field.features(mids)
    h = field.tangent_of_features(f)                                     # (S, D, d)
    if seg_mask is not None:             # a segment along a face: its tangent space runs in it
        h = h * seg_mask.rows.reshape(-1, dim)[..., None]
    if seg_mask is None:
        u = orthonormalise(h)
        r_tri = u.transpose(-1, -2) @ h                                  # (S, d, d) upper
    else:
        # with several joints held along a face, the masked H can have fewer than d
        # independent columns: such a column is dropped (u_i = 0, R's row i the unit row:
        # ε_i = 0 solves H ε = PΔ, and R⁻ᵀ's component i meets only u_i = 0); Gram–Schmidt
        # made it a unit vector of rounding noise, and ε and the err_M step came out NaN
        u, keep = _face_basis(h)
        r_tri = u.transpose(-1, -2) @ h
        r_tri = r_tri * keep[:, :, None] + torch.diag_embed(1.0 - keep)
    coef = rmatvec(u, delta)                                             # UᵀΔ
    resid = delta - matvec(u, coef)
    if seg_mask is not None:             # segments across a kink carry no residual
        resid = resid * seg_mask.weight.reshape(-1, 1)
    return _Segments(delta, mids, f, u, r_tri, _solve_upper(r_tri, coef), resid)


def _face_basis(h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`~.frames.orthonormalise` (the same operations) for columns that may be linearly
    dependent: a column whose part orthogonal to the ones before is below 1e-8 of its norm
    becomes 0. h: (S, D, d) -> ((S, D, d) orthonormal or zero columns, (S, d) 1 kept, 0 not)."""
    tiny = torch.finfo(h.dtype).tiny
    cols_in = h.transpose(-1, -2).contiguous()                          # (S, d, D) rows
    cols: list[torch.Tensor] = []
    keep: list[torch.Tensor] = []
    for j in range(h.shape[-1]):
        v = cols_in[..., j, :]
        for _ in range(2):
            for u in cols:
                v = v - row_dot(u, v)[..., None] * u
        vv = row_dot(v, v)
        ok = (vv > 1e-16 * row_dot(cols_in[..., j, :], cols_in[..., j, :])).to(h.dtype)
        cols.append(v * torch.rsqrt(vv.clamp_min(tiny))[..., None] * ok[..., None])
        keep.append(ok)
    return torch.stack(cols, dim=-1), torch.stack(keep, dim=-1)


@dataclass
class FaceSegments:
    """How err_M measures the segments of paths that touch the joint limits.

    Attributes:
        rows: (B, T−1, D) 0 where both ends of the segment lie on the same bound of that joint
            (the segment runs along the face: its tangent space is H_θ with those rows zeroed),
            else 1.
        weight: (B, T−1) 0 for a segment with one end on a bound the other end is not on (it
            crosses the kink where the set of optima meets the face: neither the interior nor
            the face's tangent space holds it), else 1.
    """

    rows: torch.Tensor
    weight: torch.Tensor


#: whether segments that cross a kink carry no err_M residual (see :class:`FaceSegments`)
FREE_KINKS = True


def segment_mask(limits: JointLimits | None, path: torch.Tensor,
                 free_kinks: bool | None = None) -> "FaceSegments | None":
    """:class:`FaceSegments` of (B, T, D) paths; None when no segment touches a bound (or
    there are no limits)."""
    if limits is None:
        return None
    side = limits.side(path)
    touch = (side[:, 1:] != 0) | (side[:, :-1] != 0)
    if not any_rows(touch):
        return None
    along = (side[:, 1:] == side[:, :-1]) & (side[:, 1:] != 0)
    kink = ((side[:, 1:] != side[:, :-1]) & touch).any(-1)
    free_kinks = FREE_KINKS if free_kinks is None else free_kinks
    weight = (~kink).to(path.dtype) if free_kinks else torch.ones_like(kink, dtype=path.dtype)
    return FaceSegments((~along).to(path.dtype), weight)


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
    if seg_mask is None and _wide.wide(field, path.shape[0] * (path.shape[1] - 1)):
        return _wide.segment_residuals(field, path)
    seg = _segments(field, path, seg_mask)
    return seg.resid.reshape(path.shape[0], path.shape[1] - 1, -1)


def manifold_error(model, path: torch.Tensor, limits: JointLimits | None = None) -> torch.Tensor:
    """The share of a path's segments off the learnt tangent spaces:
    sqrt(Σ ||(I − P(q̄))Δ||² / Σ ||Δ||²) over its segments; 0 for a path of one point.
    (B, T, D) -> (B,)."""
    r = segment_residuals(model, path, limits)
    seg2 = (path[:, 1:] - path[:, :-1]).pow(2).sum((1, 2))
    return torch.where(seg2 > 0, (r.pow(2).sum((1, 2)) / seg2.clamp_min(
        torch.finfo(path.dtype).tiny)).sqrt(), torch.zeros_like(seg2))


def residual_jacobian(model, path: torch.Tensor, v: torch.Tensor,
                      seg_mask: torch.Tensor | None = None):
    """err_M's residuals and their exact Jacobian blocks with respect to normal moves.

    Moving waypoint q_s by v moves segment s's Δ by −v and its midpoint by v/2; moving q_{s+1}
    moves Δ by +v and the midpoint by v/2:

        ∂r_s/∂b_before = −N_s V − ½ dP[V]Δ_s,   ∂r_s/∂b_after = N_s V − ½ dP[V]Δ_s,

    with N = I − P and the turn of the projection as the midpoint moves by w, in closed form:
    H = U R, P = H G⁻¹Hᵀ, dH[w] = Σ_k Θ_k ∂f_k/∂q̄·w with ∂f_k/∂q̄ = −f_k (q̄ − μ_k)/σ², and

        dP[w]Δ = N dH[w] ε + U R⁻ᵀ dH[w]ᵀ r      (ε: H ε = PΔ; r = NΔ).

    The turn matters: with the projectors held fixed the Gauss–Newton step can raise err_M on a
    curved manifold. Both blocks are computed together, σ = −1 (before) and +1 (after):
    σN(V − ½σ dH ε) − ½ U R⁻ᵀ dHᵀ r.

    Args:
        path: (B, T, D), T >= 3; v: (B, n, D, c) normal bases at the moving waypoints: the
            n = T−2 interior ones, or n = T−1 when the last waypoint moves too (a free end).
        seg_mask: optional (B, T−1, D) :func:`segment_mask` (H's masked rows, and dH's, are 0).

    Returns:
        ((B, T−1, D) residuals, (B, T−1, D, c) ∂r_s/∂b of the waypoint before segment s,
        (B, T−1, D, c) ∂r_s/∂b of the waypoint after it); blocks of fixed waypoints are 0.
    """
    b, t, dim = path.shape
    c = v.shape[-1]
    resid, blocks = _jacobian_blocks(model, path, v, seg_mask)
    shape = (b, t - 1, c, dim)
    before = blocks[:, :, :c].reshape(shape).transpose(-1, -2)
    after = blocks[:, :, c:].reshape(shape).transpose(-1, -2)
    return resid, before, after


def _jacobian_blocks(model, path: torch.Tensor, v: torch.Tensor,
                     seg_mask: "FaceSegments | None" = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`residual_jacobian`'s residuals and blocks, the blocks as rows: ((B, T−1, D)
    residuals, (B, T−1, 2c, D) [∂r_s/∂b_beforeᵀ; ∂r_s/∂b_afterᵀ])."""
    field = TangentField.of(model, path)
    b, t, dim = path.shape
    c = v.shape[-1]
    seg = _segments(field, path, seg_mask)
    s_rows = seg.delta.shape[0]
    # per segment s the moving directions of waypoint s, then of waypoint s+1 (0 when fixed)
    vt = v.transpose(-1, -2)                                             # (B, n, c, D)
    rows = v.new_zeros(b, t - 1, 2 * c, dim)
    rows[:, 1:, :c] = vt[:, :t - 2]
    rows[:, :v.shape[1], c:] = vt
    rows = rows.reshape(s_rows, 2 * c, dim)                              # (S, 2c, D)
    sigma = torch.cat([rows.new_full((c,), -1.0), rows.new_ones(c)])[None, :, None]
    # dH along each direction w (the midpoint moves by w)
    along = matvec(rows, seg.mids)                                       # (S, 2c) q̄·w
    # (q̄ − μ)·w as one (S 2c, D) × (D, K) product (a broadcast batched one copies the centres)
    # ∂f_k/∂q̄·w = f_k (μ_k − q̄)·w / σ², in place on the fresh product
    coef = (rows.reshape(-1, dim) @ field.centres.T).reshape(s_rows, 2 * c, -1)   # (S, 2c, K)
    coef.sub_(along[:, :, None]).mul_((seg.f / (field.sigma * field.sigma))[:, None, :])
    dh = field.tangent_of_features(coef.reshape(s_rows * 2 * c, -1)).reshape(
        s_rows, 2 * c, dim, field.d)                                     # (S, 2c, D, d)
    if seg_mask is not None:
        dh = dh * seg_mask.rows.reshape(s_rows, 1, dim, 1)
    u = seg.u                                                            # (S, D, d)
    dh_eps = (dh.reshape(s_rows, 2 * c * dim, field.d) @ seg.eps[:, :, None]).reshape(
        s_rows, 2 * c, dim)                                              # dH ε
    y = rows - 0.5 * sigma * dh_eps                                      # V − ½σ dH ε
    half_turn = 0.5 * _solve_upper_transposed(seg.r_tri, rmatvec(dh, seg.resid[:, None, :]))
    # Uᵀ y and U z as (S, 2c, ·) products with U itself (a broadcast U would be copied 2c times)
    blocks = sigma * y - (sigma * (y @ u) + half_turn) @ u.transpose(-1, -2)   # (S, 2c, D)
    if seg_mask is not None:
        blocks = blocks * seg_mask.weight.reshape(s_rows, 1, 1)
    return seg.resid.reshape(b, t - 1, dim), blocks.reshape(b, t - 1, 2 * c, dim)


def manifold_step(model, path: torch.Tensor, frames: torch.Tensor,
                  mask: torch.Tensor | None = None,
                  seg_mask: torch.Tensor | None = None) -> torch.Tensor:
    """A Gauss–Newton step on err_M over normal moves q_i + V_i b_i of the moving waypoints.

    r_s(b) ≈ r_s + A_s b_s + C_s b_{s+1} (A, C from :func:`residual_jacobian`); the normal
    equations are block tridiagonal: C_{j}ᵀC_{j} + A_{j+1}ᵀA_{j+1} on the diagonal (segment j
    ends at moving waypoint j, segment j+1 starts there), A_{j+1}ᵀC_{j+1} beside it, right-hand
    side −(C_jᵀr_j + A_{j+1}ᵀr_{j+1}).

    With joint limits, a waypoint's coordinates held at a bound (``mask`` 0) do not move: its
    moves are M V_i b_i (M zeroes the held rows; the frames come from the masked tangent space,
    :func:`tangent_frames` with the mask, so M V_i spans the normal directions within the face),
    and ||(I − M) V_i b_i||² is added to the objective, which removes the null space of M V_i
    without biasing the moves.

    Args:
        path: (B, T, D), T >= 3; frames: (B, n, D, D) at the moving waypoints: the n = T−2
            interior ones, or n = T−1 with the last waypoint free (projection).
        mask: optional (B, n, D) 1 for a free coordinate, 0 for one held at a bound.
        seg_mask: optional (B, T−1, D) :func:`segment_mask` of the path.

    Returns:
        (B, n, D) moves V_i b_i.
    """
    d = model.d
    b, n = path.shape[0], frames.shape[1]
    v = frames[..., d:]                                                  # (B, n, D, c)
    moves = v if mask is None else v * mask[..., None]
    c = v.shape[-1]
    r, blocks = _jacobian_blocks(model, path, moves, seg_mask)          # (B, T−1, 2c, D)
    # every product of the normal equations from two per segment: the Gram matrix of its
    # blocks [AᵀA, AᵀC; CᵀA, CᵀC] and [Aᵀr; Cᵀr] (A: before, C: after)
    gram = blocks @ blocks.transpose(-1, -2)                             # (B, T−1, 2c, 2c)
    proj = matvec(blocks, r)                                             # (B, T−1, 2c)
    if n == path.shape[1] - 1:           # a free end: no segment starts at the last waypoint
        gram = torch.cat([gram, gram.new_zeros(b, 1, 2 * c, 2 * c)], 1)
        proj = torch.cat([proj, proj.new_zeros(b, 1, 2 * c)], 1)
    diag = gram[:, :n, c:, c:] + gram[:, 1:n + 1, :c, :c]                # CᵀC + A_nextᵀA_next
    if mask is not None:                 # ||(I − M) V b||²: the held directions
        held = v * (1.0 - mask)[..., None]
        diag = diag + held.transpose(-1, -2) @ held
    upper = gram[:, 1:n, :c, c:]                                         # A_{j+1}ᵀC_{j+1}
    rhs = -(proj[:, :n, c:] + proj[:, 1:n + 1, :c])                      # (B, n, c)
    step = solve_block_tridiagonal(diag, upper, rhs, ridge=1e-9)
    return matvec(moves, step)


# ---------------------------------------------------------------------------- joint limits
def face_frames(field: TangentField, limits: JointLimits, x: torch.Tensor,
                pull: torch.Tensor | None = None, along: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames of the tangent spaces along the faces of the joint-limit box the states press on.

    A coordinate at a bound is *held* (an active set) unless the move the solver wants there —
    ``pull`` projected onto the full tangent space — points back into the box *and* no path
    neighbour lies on the same bound (``along``). A zero pull holds it, so a converged state
    stays put. The neighbour rule keeps a run of waypoints along a face on it: the learnt field
    carries on smoothly past the bound, so leaving the face in its direction would leave the
    set of optima, which runs along the face there; only a waypoint that merely touches the
    bound between interior neighbours is released. Without ``pull`` every coordinate at a
    bound is held. The frames are those of H_θ with the held rows zeroed
    (:func:`tangent_frames` with the mask).

    Args:
        x: (B, n, D) states; pull: optional (B, n, D) the solver's descent directions;
            along: optional (B, n, D) bool, a path neighbour lies on the same bound.

    Returns:
        ((B, n, D, D) frames, (B, n, D) mask: 1 free, 0 held).
    """
    b, n, dim = x.shape
    h = field.tangent(x.reshape(-1, dim)).reshape(b, n, dim, field.d)
    side = limits.side(x)
    if pull is None:
        held = side != 0
    else:
        u = orthonormalise(h)
        p = matvec(u, rmatvec(u, pull))
        held = ((side > 0) & (p >= 0)) | ((side < 0) & (p <= 0))
        if along is not None:
            held = held | ((side != 0) & along)
    mask = (~held).to(x.dtype)
    return householder_frame(h * mask[..., None]), mask


def bounded_manifold_step(field: TangentField, limits: JointLimits | None, path: torch.Tensor,
                          frames: torch.Tensor, free_kinks: bool | None = None) -> torch.Tensor:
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
            :func:`segment_mask`.

    Returns:
        (B, n, D) moves; exactly :func:`manifold_step`'s for queries with nothing held.
    """
    n = frames.shape[1]
    rows = None if limits is None else _bounded_rows(limits, path)
    if not any_rows(rows):
        return manifold_step(field, path, frames)
    fix = manifold_step(field, path, frames)
    moving = path[:, 1:1 + n]
    held = limits.side(moving) != 0
    mask = (~held).to(path.dtype)
    held_frames = tangent_frames(field, moving, mask)
    fix_held = manifold_step(field, path, held_frames, mask, segment_mask(limits, path, free_kinks))
    return _pick(rows, fix_held, fix)


def neighbours_along(limits: JointLimits, path: torch.Tensor) -> torch.Tensor:
    """(B, T, D) -> (B, T−2, D) bool: a neighbour of the interior waypoint lies on the same
    bound of that joint as the waypoint."""
    side = limits.side(path)
    mid = side[:, 1:-1]
    return (mid != 0) & ((side[:, :-2] == mid) | (side[:, 2:] == mid))


def _bounded_rows(limits: JointLimits, *paths: torch.Tensor) -> torch.Tensor:
    """(B,) bool: some waypoint of the query lies on a bound in any of the (B, T, D) paths."""
    out = None
    lo, hi = limits.lower + limits.atol, limits.upper - limits.atol
    for p in paths:              # limits.at(p) (side != 0) in two comparisons
        at = ((p <= lo) != (p >= hi)).flatten(1).any(-1)
        out = at if out is None else out | at
    return out


def _pick(rows: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per query, a where rows else b (any trailing shape)."""
    return torch.where(rows.view(-1, *([1] * (a.dim() - 1))), a, b)


def path_at_limit(limits: JointLimits | None, path: torch.Tensor) -> torch.Tensor:
    """(B, T, D) -> (B,) bool: some waypoint lies on a joint limit (all False without limits)."""
    if limits is None:
        return torch.zeros(path.shape[0], dtype=torch.bool, device=path.device)
    return limits.at(path).flatten(1).any(-1)


def straight_line(start: torch.Tensor, goal: torch.Tensor, num_points: int) -> torch.Tensor:
    """(B, D), (B, D) -> (B, T, D) evenly spaced points on the segment."""
    frac = torch.linspace(0.0, 1.0, num_points, dtype=start.dtype, device=start.device)
    path = start[:, None] + frac[None, :, None] * (goal - start)[:, None]
    path[:, -1] = goal
    return path


def _moved(path: torch.Tensor, move: torch.Tensor, limits: JointLimits | None
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """Move the interior waypoints of (B, T, D) paths by (B, T−2, D), by box steps when there
    are limits; returns (the moved paths, the moves made)."""
    inner = path[:, 1:-1]
    if limits is None:
        new = inner + move
    else:
        move = limits.move(inner, move)
        new = inner + move
    return torch.cat([path[:, :1], new, path[:, -1:]], 1), move


def _clip(move: torch.Tensor, limit: torch.Tensor | None) -> torch.Tensor:
    """Scale each waypoint's move (B, n, D) to at most limit (B,) (None: unchanged)."""
    if limit is None:
        return move
    size = row_dot(move, move).sqrt().clamp_min(torch.finfo(move.dtype).tiny)
    return move * (limit[:, None] / size).clamp(max=1.0)[..., None]


def waypoint_support(model: TangentSpaceModel, path: torch.Tensor, ell: float) -> torch.Tensor:
    """(B, T, D) -> (B, T) each waypoint's distance to its nearest anchor, in units of ℓ."""
    b, t, dim = path.shape
    dist, _ = nearest(path.reshape(b * t, dim), model.anchors.to(path))
    return dist.reshape(b, t) / ell


def support_distance(model: TangentSpaceModel, path: torch.Tensor, ell: float) -> torch.Tensor:
    """(B, T, D) -> (B,) the largest distance of a waypoint to its nearest anchor, in units of ℓ."""
    return waypoint_support(model, path, ell).amax(-1)


__all__ = ["FaceSegments", "bounded_manifold_step", "face_frames", "length_step",
           "manifold_error", "manifold_step", "neighbours_along", "path_at_limit",
           "residual_jacobian", "segment_mask", "segment_residuals", "straight_line",
           "support_distance", "waypoint_support"]
