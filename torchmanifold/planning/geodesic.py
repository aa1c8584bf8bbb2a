"""Geodesic paths on a learnt skill manifold: ``tm.geodesic`` (§IV-A2–4, Algorithm 1, Fig. 2).

A path of T waypoints q_1 … q_T with both ends fixed is planned in two phases:

1. **Initialisation** (Algorithm 1): both ends grow towards each other by geodesic steps of the
   training data's mean neighbour distance ℓ — the direction to the other end projected onto the
   tangent space, H Hᵀ diff/|diff| — until they are within ℓ of each other (or stop getting closer);
   the grown polyline is resampled to T waypoints by arc length.
2. **Optimisation** of the two errors of §IV-A4, each in its own subspace, per waypoint:

   - err_length = Σ ||q_i − q_{i−1}||², along the tangent space at each waypoint: the exact
     minimiser over tangential moves q_i + U_i a_i (U_i an orthonormal tangent basis), one
     block-tridiagonal (T−2)d × (T−2)d solve — a Newton step where the paper takes a gradient step;
   - err_M = Σ_i ||(I − P(q̄_i))(q_{i+1} − q_i)||², the part of each segment that leaves the
     tangent space at its midpoint q̄_i (Eq. 1 with ε eliminated), along the normal space at each
     waypoint: Gauss–Newton steps (the Jacobian includes the turn of the tangent space), each one block-tridiagonal
     (T−2)(D−d) solve each. This keeps ("sticks") the waypoints on the manifold.

   At convergence the discrete acceleration of the path is normal to the manifold (a discrete
   geodesic) and the segments lie in the tangent spaces.

Everything is batched over queries; the only Python loops are over iterations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch

from .._checks import check_states
from .._ops import matvec, nearest, rmatvec, row_dot
from ..manifold.limits import JointLimits
from ..manifold.model import TangentSpaceModel
from .frames import (TangentField, householder_frame, orthonormalise, tangent_bases,
                     tangent_frames)
from .trajectory import path_length, resample_path

INITS = ("algorithm1", "straight")
DEFAULT_TOL = {torch.float64: 1e-7, torch.float32: 1e-4}


@dataclass(frozen=True)
class GeodesicSettings:
    """Settings of :func:`geodesic`.

    Attributes:
        num_points: T waypoints, endpoints included (>= 2).
        init: ``"algorithm1"`` (the paper's growth from both ends) or ``"straight"`` (the straight
            line in state space).
        max_iter: optimisation iterations at most.
        tol: a query has converged when no waypoint moves by more than tol × the mean segment
            length in an iteration; None: 1e-7 for float64, 1e-4 for float32.
        retraction_steps: Gauss–Newton steps on err_M after each length step.
        step_length: ℓ of Algorithm 1; None: the model's mean neighbour distance.
        max_init_steps: growth steps of Algorithm 1 at most (each end).
        support_radius: a query is flagged as extrapolation when a waypoint lies farther than
            support_radius × ℓ from every training state.
    """

    num_points: int = 20
    init: str = "algorithm1"
    max_iter: int = 100
    tol: float | None = None
    retraction_steps: int = 1
    step_length: float | None = None
    max_init_steps: int = 1000
    support_radius: float = 2.0

    def __post_init__(self):
        if not isinstance(self.num_points, int) or self.num_points < 2:
            raise ValueError(f"num_points: expected an integer >= 2, got {self.num_points!r}")
        if self.init not in INITS:
            raise ValueError(f"init: expected one of {INITS}, got {self.init!r}")
        for name in ("max_iter", "retraction_steps", "max_init_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
        if self.tol is not None and not self.tol > 0:
            raise ValueError(f"tol: expected a positive number or None, got {self.tol!r}")
        if self.step_length is not None and not (self.step_length > 0
                                                 and math.isfinite(self.step_length)):
            raise ValueError(f"step_length: expected a positive number or None, "
                             f"got {self.step_length!r}")
        if not self.support_radius > 0:
            raise ValueError(f"support_radius: expected a positive number, "
                             f"got {self.support_radius!r}")


@dataclass
class GeodesicResult:
    """Planned paths, per query.

    Attributes:
        path: (B, T, D) waypoints; path[:, 0] is the start and path[:, -1] the goal, exactly.
        length: (B,) polyline length.
        converged: (B,) bool, the step tolerance was met within max_iter.
        iterations: (B,) optimisation iterations run (0 for a trivial path).
        manifold_error: (B,) sqrt(Σ||(I − P(q̄))Δ||² / Σ||Δ||²): the share of the path's
            segments that leaves the learnt tangent spaces (0 for a path on the manifold).
        support_distance: (B,) the largest distance from a waypoint to its nearest training state,
            in units of ℓ.
        extrapolation: (B,) bool, support_distance > settings.support_radius: the query leaves the
            data's support, where the model is not to be trusted.
        initial: (B, T, D) the initial path (Algorithm 1 or the straight line).
        settings: the settings used.
        at_limit: (B,) bool, some waypoint lies on a joint limit of the model (every waypoint
            lies within them; all False for a model without limits).

    With ``obstacles`` (Algorithm 2, :mod:`.obstacles`) ``path`` is the constrained path and:

        unconstrained: (B, T, D) the geodesic before the obstacles were taken into account.
        clear: (B,) bool, every interior waypoint clears the obstacles (points: no obstacle
            point within βℓ; fk: every robot point at least ``margin`` outside every shape) and
            neither endpoint is inside one.
        min_clearance: (B,) the smallest distance of an interior waypoint to an obstacle point
            (points, state units) or the smallest signed distance of a robot point to a shape
            (fk, task units).
        endpoint_inside: (B,) bool, the start or goal lies in an obstacle (points: within ℓ of
            an obstacle point; fk: inside a shape) — flagged, never cleared.
        obstacle_iterations: (B,) Algorithm 2 iterations.
        obstacle_points, obstacle_mask: (B, M, D) state-space obstacle points and (B, M) bool
            the ones in use (points mode), else None.
    """

    path: torch.Tensor
    length: torch.Tensor
    converged: torch.Tensor
    iterations: torch.Tensor
    manifold_error: torch.Tensor
    support_distance: torch.Tensor
    extrapolation: torch.Tensor
    initial: torch.Tensor
    settings: GeodesicSettings = field(default_factory=GeodesicSettings)
    at_limit: torch.Tensor | None = None
    unconstrained: torch.Tensor | None = None
    clear: torch.Tensor | None = None
    min_clearance: torch.Tensor | None = None
    endpoint_inside: torch.Tensor | None = None
    obstacle_iterations: torch.Tensor | None = None
    obstacle_points: torch.Tensor | None = None
    obstacle_mask: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.path.shape[0]


# ---------------------------------------------------------------------------- linear algebra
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
    u = orthonormalise(h)
    r_tri = u.transpose(-1, -2) @ h                                      # (S, d, d) upper
    coef = rmatvec(u, delta)                                             # UᵀΔ
    resid = delta - matvec(u, coef)
    if seg_mask is not None:             # segments across a kink carry no residual
        resid = resid * seg_mask.weight.reshape(-1, 1)
    return _Segments(delta, mids, f, u, r_tri, _solve_upper(r_tri, coef), resid)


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
    if not bool(touch.any()):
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
    seg = _segments(TangentField.of(model, path), path, segment_mask(limits, path))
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
    field = TangentField.of(model, path)
    b, t, dim = path.shape
    c = v.shape[-1]
    seg = _segments(field, path, seg_mask)
    s_rows = seg.delta.shape[0]
    zero = v.new_zeros(b, 1, dim, c)
    moving = torch.cat([zero, v] + ([zero] if v.shape[1] == t - 2 else []), 1)   # (B, T, D, c)
    rows = torch.cat([moving[:, :-1].reshape(-1, dim, c),              # waypoint s of segment s
                      moving[:, 1:].reshape(-1, dim, c)],               # waypoint s+1
                     -1).transpose(1, 2)                                 # (S, 2c, D)
    sigma = torch.cat([rows.new_full((c,), -1.0), rows.new_ones(c)])[None, :, None]
    # dH along each direction w (the midpoint moves by w)
    along = matvec(rows, seg.mids)                                       # (S, 2c) q̄·w
    proj = along[:, :, None] - rows @ field.centres.T                    # (S, 2c, K) (q̄ − μ)·w
    coef = -seg.f[:, None, :] * proj / (field.sigma * field.sigma)
    dh = field.tangent_of_features(coef.reshape(s_rows * 2 * c, -1)).reshape(
        s_rows, 2 * c, dim, field.d)                                     # (S, 2c, D, d)
    if seg_mask is not None:
        dh = dh * seg_mask.rows.reshape(s_rows, 1, dim, 1)
    u = seg.u[:, None]                                                   # (S, 1, D, d)
    y = rows - 0.5 * sigma * matvec(dh, seg.eps[:, None, :])             # V − ½σ dH ε
    half_turn = 0.5 * _solve_upper_transposed(seg.r_tri, rmatvec(dh, seg.resid[:, None, :]))
    blocks = sigma * y - matvec(u, sigma * rmatvec(u, y) + half_turn)    # (S, 2c, D)
    shape = (b, t - 1, c, dim)
    if seg_mask is not None:
        blocks = blocks * seg_mask.weight.reshape(s_rows, 1, 1)
    before = blocks[:, :c].reshape(shape).transpose(-1, -2)
    after = blocks[:, c:].reshape(shape).transpose(-1, -2)
    return seg.resid.reshape(b, t - 1, dim), before, after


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
    r, before, after = residual_jacobian(model, path, moves, seg_mask)
    if n == path.shape[1] - 1:           # a free end: no segment starts at the last waypoint
        before = torch.cat([before, before.new_zeros(b, 1, *before.shape[2:])], 1)
        r_next = torch.cat([r, r.new_zeros(b, 1, r.shape[-1])], 1)
    else:
        r_next = r
    a_next, c_here = before[:, 1:n + 1], after[:, :n]                    # (B, n, D, c) each
    diag = c_here.transpose(-1, -2) @ c_here + a_next.transpose(-1, -2) @ a_next
    if mask is not None:                 # ||(I − M) V b||²: the held directions
        held = v * (1.0 - mask)[..., None]
        diag = diag + held.transpose(-1, -2) @ held
    upper = a_next[:, :-1].transpose(-1, -2) @ after[:, 1:n]
    rhs = -(rmatvec(c_here, r[:, :n]) + rmatvec(a_next, r_next[:, 1:n + 1]))   # (B, n, c)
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
    if rows is None or not bool(rows.any()):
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
    for p in paths:
        at = limits.at(p).flatten(1).any(-1)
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


# ---------------------------------------------------------------------------- phases
def algorithm1(model, start: torch.Tensor, goal: torch.Tensor, ell: float,
               num_points: int, max_steps: int, limits: JointLimits | None = None
               ) -> torch.Tensor:
    """The initial path of Algorithm 1, batched.

    Both ends take geodesic steps towards each other — ℓ times the direction to the other end
    projected onto the tangent space (at most a third of the gap, so they never cross) — until
    they are within ℓ, stop getting closer, or max_steps is reached; the two grown halves are
    joined and resampled to T waypoints by arc length. With joint limits every step is a box
    step (:meth:`JointLimits.step`) and an end on a bound grows along the face (the tangent
    space with the bound coordinates held, :func:`face_frames`), so the grown ends, and the
    resampled path between them, stay within the limits. (The paper's recursion grows each half
    towards the midpoint of the gap; the midpoint lies on the segment joining the two ends, so the
    projected step directions are the same.)

    Args:
        start, goal: (B, D); ell: step length ℓ; num_points: T.

    Returns:
        (B, T, D) with the exact endpoints.
    """
    left, right = start, goal
    lefts, rights = [left], [right]
    prev = torch.full(start.shape[:1], math.inf, dtype=start.dtype, device=start.device)
    active = torch.ones(start.shape[0], dtype=torch.bool, device=start.device)
    field = TangentField.of(model, start)
    for _ in range(max_steps):
        diff = right - left
        dist = diff.norm(dim=-1)
        active = active & (dist >= ell) & (dist < prev)
        if not bool(active.any()):
            break
        prev = torch.where(active, dist, prev)
        unit = diff / dist.clamp_min(torch.finfo(dist.dtype).tiny)[:, None]
        ends = torch.stack([left, right], 1)
        if limits is not None and bool(limits.at(ends).any()):
            # an end on a bound grows along the face: the learnt field continues past the bound,
            # and the set of optima runs along it
            u = face_frames(field, limits, ends)[0][..., :field.d]
        else:
            u = tangent_bases(field, ends)                               # (B, 2, D, d)
        dirs = torch.stack([unit, -unit], 1)
        steps = matvec(u, rmatvec(u, dirs))                              # (B, 2, D)
        size = torch.minimum(torch.full_like(dist, ell), dist / 3.0)
        steps = steps * (size * active)[:, None, None]
        if limits is None:
            left, right = left + steps[:, 0], right + steps[:, 1]
        else:
            steps = limits.move(torch.stack([left, right], 1), steps)
            left, right = left + steps[:, 0], right + steps[:, 1]
        lefts.append(left)
        rights.append(right)
    polyline = torch.cat([torch.stack(lefts, 1), torch.stack(rights[::-1], 1)], 1)
    return resample_path(polyline, num_points)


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


def optimise_path(model, path: torch.Tensor, settings: GeodesicSettings, *,
                  trust: float | None = None, length_steps: bool = True,
                  limits: JointLimits | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The two-step optimisation of §IV-A4 from an initial path; endpoints stay fixed.

    Args:
        path: (B, T, D) initial paths, T >= 3.
        trust: clip every waypoint's move (each length step and each err_M step) to trust × the
            path's mean segment length (None: unclipped). On a winding curve (d = 1) a
            waypoint's tangent *line* leaves the curve within a fraction of a segment, and the
            exact length step, the minimiser of a model linearised at each waypoint, then sends
            waypoints along it across the tube (:mod:`.demonstration`'s graph paths).
        length_steps: take the err_length steps (False: only the err_M steps, which move the
            path onto the learnt tangent spaces without shortening it).
        limits: optional joint limits (the path must start inside them): every move is a box
            step, the length step of a waypoint on a bound runs along the face its descent
            presses on and the err_M step holds its bound coordinates (:func:`face_frames`),
            and segments along a face are measured against the face's tangent space. Queries
            with no waypoint on a bound take exactly the unbounded steps.

    Returns:
        ((B, T, D) paths, (B,) converged, (B,) iterations).
    """
    b = path.shape[0]
    tol = settings.tol if settings.tol is not None else DEFAULT_TOL[path.dtype]
    active = torch.ones(b, dtype=torch.bool, device=path.device)
    iterations = torch.zeros(b, dtype=torch.long, device=path.device)
    path = path.clone()
    field = TangentField.of(model, path)
    idx = torch.arange(b, device=path.device)     # the queries still iterating
    work = path
    for _ in range(settings.max_iter):
        limit = None
        if trust is not None:
            steps = work[:, 1:] - work[:, :-1]
            limit = trust * row_dot(steps, steps).sqrt().mean(-1)                # (B',)
        # one frame per interior waypoint and iteration: its tangent part for the length step,
        # its normal part for the err_M step (whose Jacobian is taken at the moved path)
        rows = None if limits is None else _bounded_rows(limits, work)
        if rows is not None and bool(rows.any()):
            inner = work[:, 1:-1]
            lap = work[:, 2:] - 2.0 * inner + work[:, :-2]      # the length step's descent
            frames = face_frames(field, limits, inner, lap, neighbours_along(limits, work))[0]
        else:
            frames = tangent_frames(field, work[:, 1:-1])
        moved = work.new_zeros(work.shape[0])
        if length_steps:
            move = _clip(length_step(work, frames[..., :field.d]), limit)
            work, move = _moved(work, move, limits)
            moved = row_dot(move, move).amax(-1).sqrt()
        for _ in range(settings.retraction_steps):
            fix = _clip(bounded_manifold_step(field, limits, work, frames), limit)
            work, fix = _moved(work, fix, limits)
            moved = moved + row_dot(fix, fix).amax(-1).sqrt()
        iterations[idx] += 1
        steps = work[:, 1:] - work[:, :-1]
        done = moved <= tol * row_dot(steps, steps).sqrt().mean(-1)
        path[idx] = work
        if bool(done.any()):             # converged queries leave the batch
            active[idx[done]] = False
            idx, work = idx[~done], work[~done]
            if idx.numel() == 0:
                break
    return path, ~active, iterations


# ---------------------------------------------------------------------------- public
def step_length_of(model: TangentSpaceModel, settings: GeodesicSettings) -> float:
    """ℓ: the settings' step_length, else the model's mean neighbour distance."""
    if settings.step_length is not None:
        return float(settings.step_length)
    ell = model.mean_edge_length
    if not (math.isfinite(ell) and ell > 0):
        raise ValueError("step_length: the model has no mean neighbour distance "
                         "(mean_edge_length); pass step_length=ℓ explicitly")
    return ell


def waypoint_support(model: TangentSpaceModel, path: torch.Tensor, ell: float) -> torch.Tensor:
    """(B, T, D) -> (B, T) each waypoint's distance to its nearest anchor, in units of ℓ."""
    b, t, dim = path.shape
    dist, _ = nearest(path.reshape(b * t, dim), model.anchors.to(path))
    return dist.reshape(b, t) / ell


def support_distance(model: TangentSpaceModel, path: torch.Tensor, ell: float) -> torch.Tensor:
    """(B, T, D) -> (B,) the largest distance of a waypoint to its nearest anchor, in units of ℓ."""
    return waypoint_support(model, path, ell).amax(-1)


def geodesic(model: TangentSpaceModel, start, goal, num_points: int | None = None, *,
             settings: GeodesicSettings | None = None, obstacles=None,
             obstacle_mode: str | None = None, task=None, obstacle_settings=None,
             **overrides) -> GeodesicResult:
    """Geodesic paths on the learnt manifold between start and goal states (§IV-A).

    Args:
        model: a fitted :class:`TangentSpaceModel`.
        start: (B, D) start states (or (D,) for one query); float32 or float64, on any device.
        goal: (B, D) goal states, same dtype and device as ``start``.
        num_points: T waypoints including both ends (default 20).
        settings: :class:`GeodesicSettings`; keyword overrides (``max_iter=...``) replace fields.
        obstacles: Algorithm 2 (:mod:`.obstacles`): (M, D) state-space obstacle points for all
            queries or (B, M, D) per query; or task-space ``Sphere``/``Box`` shapes (a list).
        obstacle_mode: ``"points"`` (the paper's: shapes are sampled and mapped onto the
            manifold) or ``"fk"`` (signed distance of the robot's points through forward
            kinematics); default points for tensors, fk for shapes.
        task: for shapes: the Skill (or a map (S, D) -> (S, m), or (S, P, m) robot points).
        obstacle_settings: :class:`~.obstacles.ObstacleSettings` (β, γ, iterations, smoothing).

    Returns:
        A :class:`GeodesicResult` with ``path`` (B, T, D), ``length``, ``converged``,
        ``iterations``, ``manifold_error`` and the ``extrapolation`` flag, per query. A query whose
        start equals its goal gets the trivial path (T copies, length 0, converged, 0 iterations).

    With joint limits on the model (``model.lower``/``model.upper``) every waypoint of the
    initial and the optimised path stays within them (:func:`optimise_path`), and
    ``at_limit`` flags the paths that touch one.

    Raises:
        ValueError: a wrong shape or dimension, NaN/Inf, mismatched dtypes or devices,
            num_points < 2, a setting out of range, or a start or goal outside the model's
            joint limits.
    """
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    settings = settings or GeodesicSettings()
    if num_points is not None:
        overrides["num_points"] = num_points
    settings = replace(settings, **overrides) if overrides else settings
    dim = model.dim
    start = check_states("start", start, dim)
    goal = check_states("goal", goal, dim, like=start)
    limits = JointLimits.of(model, start)
    if limits is not None:
        limits.check("start", start)
        limits.check("goal", goal)
    ell = step_length_of(model, settings)
    t = settings.num_points
    if obstacles is not None:
        from . import obstacles as _obstacles
        problem = _obstacles.prepare(model, obstacles, start, mode=obstacle_mode, task=task,
                                     settings=obstacle_settings)
    elif obstacle_mode is not None or task is not None or obstacle_settings is not None:
        raise ValueError("obstacles: obstacle_mode, task and obstacle_settings need obstacles")

    with torch.no_grad():
        field = TangentField(model, start.dtype, start.device)
        if settings.init == "algorithm1":
            initial = algorithm1(field, start, goal, ell, t, settings.max_init_steps, limits)
        else:
            initial = straight_line(start, goal, t)
        trivial = (goal - start).norm(dim=-1) == 0
        initial[trivial] = start[trivial, None].expand(-1, t, -1)
        if t > 2:
            path, converged, iterations = optimise_path(field, initial, settings, limits=limits)
        else:
            path = initial.clone()
            converged = torch.ones(start.shape[0], dtype=torch.bool, device=start.device)
            iterations = torch.zeros(start.shape[0], dtype=torch.long, device=start.device)
        path[trivial] = initial[trivial]
        converged = converged | trivial
        iterations = torch.where(trivial, torch.zeros_like(iterations), iterations)
        error = manifold_error(field, path, limits)
        support = support_distance(model, path, ell)
    result = GeodesicResult(path=path, length=path_length(path), converged=converged,
                            iterations=iterations, manifold_error=error, support_distance=support,
                            extrapolation=support > settings.support_radius, initial=initial,
                            settings=settings, at_limit=path_at_limit(limits, path))
    if obstacles is not None:
        result = _obstacles.apply(problem, model, result, ell, limits)
    return result


__all__ = ["GeodesicResult", "GeodesicSettings", "algorithm1", "block_tridiagonal", "geodesic",
           "length_step", "manifold_error", "manifold_step", "optimise_path", "segment_residuals",
           "residual_jacobian", "straight_line", "support_distance"]
