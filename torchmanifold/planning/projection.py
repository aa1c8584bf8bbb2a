"""Projection onto the learnt manifold and the manifold distance (§IV-C, Figs. 5 and 7).

The paper projects a state q by gradient steps q' ← q' + α H'H'ᵀ(q − q') from an on-manifold
start (the nearest training state, or a given one such as the last tracked state). Taken alone
those tangent steps leave a curved manifold at second order in their length. Here the moving
point q' is the free end of a short path of T waypoints that starts at the on-manifold start, and
the path is kept on the manifold the way geodesics are (:mod:`.geodesic`): per iteration

1. the paper's step at the end, q' ← q' + α P(q')(q − q') — by default with the turn of the
   tangent space included, a Newton step (:func:`newton_pull`; ``newton=False``: the paper's
   step alone, which converges linearly, at a rate of about curvature × distance);
2. the interior waypoints are spread evenly along the path (the exact err_length step over
   tangential moves, both ends held);
3. a Gauss–Newton step on err_M over normal moves of the interior waypoints *and the end*, which
   pulls the end back onto the manifold the start lies on.

At convergence q − q' is normal to the manifold at q' (a closest point), and the path from the
start to q' lies on the manifold. The manifold distance is ||q − q'||.

The learnt manifold is only known near its training states: for a state far from the data (a
random pose) the closest point of the learnt manifold often lies beyond them, where the model
extrapolates. ``bound`` holds the projection to the data's support: the path from the start
is cut at its last waypoint within ``bound`` × the training states' spacing (their median
nearest-neighbour distance) of a training state, and that waypoint is the projection.

**Joint limits.** For a model with limits the projection is the closest point of the learnt
manifold *within the limits*: where the path reaches a bound it continues along it (the set of
optima of a skill that saturates a limit runs along the face). Every move of the iteration is a
box step, the end's step and the interior's spreading hold the coordinates on a bound whose
descent presses outwards, and the err_M step holds all coordinates on a bound
(:func:`.geodesic.face_frames`). A projection on a bound is a fixed point of the same iteration
(its pull is zero, so its bound coordinates stay held), which keeps projection idempotent there.
``ProjectionResult.at_limit`` flags the projections that lie on a limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch

from .._checks import check_states
from .._ops import matvec, nearest, rmatvec, row_dot
from ..manifold.graph import knn
from ..manifold.model import TangentSpaceModel
from ..manifold.limits import JointLimits
from .batch import ActiveBatch, any_rows
from .._linalg import _solve_upper_transposed
from . import wide as _wide
from .frames import TangentField, orthonormalise, tangent_bases, tangent_frames
from .steps import (_bounded_rows, bounded_manifold_step, face_frames, length_step,
                    neighbours_along, straight_line, support_distance, waypoint_support)


DEFAULT_TOL = {torch.float64: 1e-9, torch.float32: 1e-5}


@dataclass(frozen=True)
class ProjectionSettings:
    """Settings of :func:`projection`.

    Attributes:
        num_points: T waypoints of the path from the start to the projection (>= 2).
        step: α of the paper's update, in (0, 1].
        max_iter: iterations at most.
        tol: converged when no waypoint moves by more than tol × (1 + ||q − start||);
            None: 1e-9 (float64), 1e-5 (float32).
        support_radius: flag a projection farther than this many ℓ (the data's mean neighbour
            distance) from every training state.
        bound: None (the closest point of the learnt manifold, wherever it is), or hold the
            projection within this many training-state spacings (:func:`anchor_spacing`) of a
            training state (see the module docstring); more ``num_points`` place the cut finer.
        newton: the end's move where no waypoint lies on a joint limit: True, the Newton step
            of :func:`newton_pull` (the tangent space's turn included: quadratic convergence,
            about half the iterations); False, the paper's step α P(q')(q − q') alone (linear
            convergence). Both have the same fixed points.
    """

    num_points: int = 6
    step: float = 1.0
    max_iter: int = 100
    tol: float | None = None
    support_radius: float = 2.0
    bound: float | None = None
    newton: bool = True

    def __post_init__(self):
        if not isinstance(self.num_points, int) or self.num_points < 2:
            raise ValueError(f"num_points: expected an integer >= 2, got {self.num_points!r}")
        if not 0 < self.step <= 1:
            raise ValueError(f"step: expected 0 < step <= 1, got {self.step!r}")
        if not isinstance(self.max_iter, int) or self.max_iter < 0:
            raise ValueError(f"max_iter: expected a non-negative integer, got {self.max_iter!r}")
        if self.tol is not None and not self.tol > 0:
            raise ValueError(f"tol: expected a positive number or None, got {self.tol!r}")
        if not self.support_radius > 0:
            raise ValueError(f"support_radius: expected a positive number, "
                             f"got {self.support_radius!r}")
        if self.bound is not None and not self.bound > 0:
            raise ValueError(f"bound: expected None or a positive number, got {self.bound!r}")
        if not isinstance(self.newton, bool):
            raise ValueError(f"newton: expected True or False, got {self.newton!r}")


@dataclass
class ProjectionResult:
    """Projections of B states.

    Attributes:
        q: (B, D) the closest on-manifold states.
        distance: (B,) ||state − q||, the manifold distance.
        converged: (B,) bool; iterations: (B,) iterations run.
        start: (B, D) the on-manifold starts (nearest training states unless given).
        path: (B, T, D) the on-manifold path from the start to q.
        support_distance: (B,) distance from q to the nearest training state, in units of ℓ.
        extrapolation: (B,) bool, support_distance > settings.support_radius: the projection
            lies beyond the data, where the model is not to be trusted.
        settings: the settings used.
        bounded: (B,) bool, the path was cut at the data's support (``settings.bound``); None
            without a bound.
        at_limit: (B,) bool, the projection lies on a joint limit of the model (all False for
            a model without limits; projections always lie within them).
    """

    q: torch.Tensor
    distance: torch.Tensor
    converged: torch.Tensor
    iterations: torch.Tensor
    start: torch.Tensor
    path: torch.Tensor
    support_distance: torch.Tensor
    extrapolation: torch.Tensor
    settings: ProjectionSettings = field(default_factory=ProjectionSettings)
    bounded: torch.Tensor | None = None
    at_limit: torch.Tensor | None = None


def nearest_anchor(model: TangentSpaceModel, q: torch.Tensor) -> torch.Tensor:
    """The nearest training state of each query. q: (B, D) -> (B, D)."""
    anchors = model.anchors.to(q)
    return anchors[nearest(q, anchors)[1]]


def anchor_spacing(model: TangentSpaceModel) -> float:
    """The training states' spacing: the median distance from each to its nearest other one.

    A k-d tree query (O(N log N)) on the CPU, a search on the anchors' device elsewhere
    (:func:`~torchmanifold.manifold.graph.knn`), cached on the model for its current anchors,
    so that a bounded projection in a control loop does not search the anchors again every step.
    """
    anchors = model.anchors.detach()
    if anchors.shape[0] < 2:
        raise ValueError("model: the spacing of its training states needs at least two of them")
    key = (anchors.data_ptr(), anchors._version, tuple(anchors.shape))
    cached = getattr(model, "_anchor_spacing_cache", None)
    if cached is None or cached[0] != key:
        nearest_other = knn(anchors, 2)[:, 1].to(anchors.device)   # a k-d tree on the CPU
        dist = (anchors.double() - anchors.double()[nearest_other]).norm(dim=-1)
        cached = (key, float(dist.median()))                        # the lower middle one
        object.__setattr__(model, "_anchor_spacing_cache", cached)
    return cached[1]


def hold_to_support(model: TangentSpaceModel, path: torch.Tensor, radius: float
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """Cut paths from on-manifold starts at their last waypoint within ``radius`` × the
    training states' spacing of one of them, repeating it to the end.

    Args:
        path: (B, T, D) paths whose first waypoint is a training state (or near one).

    Returns:
        ((B, T, D) cut paths, (B,) bool: cut).
    """
    b, t, _ = path.shape
    gap = waypoint_support(model, path, anchor_spacing(model))              # (B, T)
    out = gap > radius
    out[:, 0] = False                                                      # the start is kept
    cut = out.any(1)
    last = torch.where(cut, out.to(torch.int8).argmax(1) - 1, torch.full_like(cut, t - 1,
                                                                        dtype=torch.long))
    keep = torch.minimum(torch.arange(t, device=path.device)[None], last[:, None])   # (B, T)
    return path.gather(1, keep[..., None].expand_as(path)), cut


def newton_pull(field: TangentField, x: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """The tangential move of x towards the closest point to q: a Newton step on Uᵀ(q − x) = 0.

    The paper's step P(x)(q − x) ignores that the tangent space turns as x moves: on a manifold
    of curvature κ it over- or undershoots by the factor 1 ± κ·dist, so the iteration converges
    only linearly. Along a tangential move U a, Uᵀ d[P r] = (M − I) a with r = q − x and
    M[:, j] = R⁻ᵀ dH[u_j]ᵀ N r (H = U R, N = I − UUᵀ; the second fundamental form applied to
    the normal part of r), so the Newton move is U a with (I − M) a = Uᵀ r. Where that system
    is singular or its move more than twice the paper's (x near a centre of curvature, where the
    stationary point is no minimum) the paper's move is taken. Both vanish at the same points.

    Args:
        x: (B, D) on-manifold states; q: (B, D) targets.

    Returns:
        (B, D) moves U a.
    """
    b, dim = x.shape
    d = field.d
    if _wide.wide(field, b):
        return _newton_pull_rows_last(field, x, q)
    f = field.features(x)                                                # (B, K)
    h = field.tangent_of_features(f)                                     # (B, D, d)
    u = orthonormalise(h)
    ut = u.transpose(-1, -2)                                             # (B, d, D)
    r_tri = ut @ h                                                       # (B, d, d) upper
    r = q - x
    a0 = rmatvec(u, r)                                                   # Uᵀ r
    normal = r - matvec(u, a0)                                           # N r
    # dH along each u_j: ∂f_k/∂x·u_j = f_k (μ_k − x)·u_j / σ²
    coef = (ut.reshape(-1, dim) @ field.centres.T).reshape(b, d, -1)     # (B, d, K) μ_k·u_j
    coef.sub_(matvec(ut, x)[:, :, None]).mul_((f / (field.sigma * field.sigma))[:, None, :])
    dh = field.tangent_of_features(coef.reshape(b * d, -1)).reshape(b, d, dim, d)
    m = _solve_upper_transposed(r_tri, rmatvec(dh, normal[:, None, :]))   # (B, j, i)
    eye = torch.eye(d, dtype=x.dtype, device=x.device)
    a, _ = torch.linalg.solve_ex(eye - m.transpose(-1, -2), a0)
    ok = torch.isfinite(a).all(-1) & (row_dot(a, a) <= 4.0 * row_dot(a0, a0))
    return matvec(u, torch.where(ok[:, None], a, a0))


def _newton_pull_rows_last(field: TangentField, x: torch.Tensor, q: torch.Tensor
                           ) -> torch.Tensor:
    """:func:`newton_pull` for a wide batch, the rows last (:mod:`.wide`): the same maths.
    x, q: (B, D) -> (B, D)."""
    d = field.d
    xt, r = x.T.contiguous(), (q - x).T.contiguous()                     # (D, B)
    f = _wide.features(field, xt)                                        # (K, B)
    h = _wide.tangent_rows(field, f)                                     # (d, D, B)
    u = _wide.orthonormalise(h)
    r_tri = (u[:, None] * h[None]).sum(2)                                # R[i, j] = u_i·h_j
    a0 = (u * r).sum(1)                                                  # Uᵀ r (d, B)
    normal = r - (u * a0[:, None]).sum(0)                                # N r (D, B)
    # ∂f_k/∂x·u_j = f_k (μ_k − x)·u_j / σ²: (K, d, B)
    coef = (field.centres @ u.transpose(0, 1).reshape(x.shape[1], -1)).reshape(-1, d, x.shape[0])
    coef.sub_((u * xt).sum(1)).mul_((f / _wide._sigma(field) ** 2)[:, None])
    dh = _wide.tangent_rows(field, coef)                                 # (d_i, D, d_j, B)
    m = _wide._solve_upper_transposed(r_tri, (dh * normal[:, None]).sum(1))   # M[i, j] (d, d, B)
    eye = torch.eye(d, dtype=x.dtype, device=x.device)
    a, _ = torch.linalg.solve_ex(eye - m.permute(2, 0, 1), a0.T)       # (B, d)
    a0 = a0.T
    ok = torch.isfinite(a).all(-1) & (row_dot(a, a) <= 4.0 * row_dot(a0, a0))
    a = torch.where(ok[:, None], a, a0)
    return (u * a.T[:, None]).sum(0).T


def project_paths(field: TangentField, target: torch.Tensor, start: torch.Tensor,
                  settings: ProjectionSettings, limits: JointLimits | None = None,
                  release: bool = True):
    """The iteration of the module docstring.

    Args:
        target: (B, D) the states to project; start: (B, D) on-manifold starts (inside the
            limits, when there are limits).
        limits: optional joint limits (see the module docstring); queries whose path touches
            no bound take exactly the unbounded steps.
        release: the active-set strategy at the bounds: True, a waypoint on a bound leaves it
            when its pull points back into the box (:func:`.geodesic.face_frames`; a waypoint
            that comes straight back is held from then on); False, a coordinate that reaches a
            bound stays on it.

    Returns:
        ((B, T, D) paths whose last waypoint is the projection, (B,) converged, (B,) iterations).
    """
    b, t = target.shape[0], settings.num_points
    tol = settings.tol if settings.tol is not None else DEFAULT_TOL[target.dtype]
    scale = 1.0 + (target - start).norm(dim=-1)
    path = straight_line(start, start, t)                # every waypoint at the start
    converged = torch.zeros(b, dtype=torch.bool, device=target.device)
    iterations = torch.zeros(b, dtype=torch.long, device=target.device)
    batch = ActiveBatch(b, target.device)
    work, goal, tol_w = path, target, tol * scale
    stuck = torch.zeros_like(path, dtype=torch.bool)        # (B, T, D) bounds held for good
    for _ in range(settings.max_iter):
        end = work[:, -1]
        rows = None if limits is None else _bounded_rows(limits, work)
        # a waypoint on a bound is released when its pull points back into the box — unless
        # it was released before and came straight back to the bound (the pull and the err_M
        # step disagree: the closest point is on the bound), which would repeat forever
        if any_rows(rows):
            side0 = limits.side(work)
            along_end = stuck[:, -1:]
            frames_end, end_mask = face_frames(field, limits, end[:, None],
                                               (goal - end)[:, None] if release else None,
                                               along_end)
            u_end = frames_end[:, 0]
            released = torch.zeros_like(stuck)
            released[:, -1] = (side0[:, -1] != 0) & (end_mask[:, 0] > 0)
            u_end = u_end[..., :field.d]                                 # (B, D, d)
            pull = settings.step * matvec(u_end, rmatvec(u_end, goal - end))
            if settings.newton:          # the queries with nothing on a bound: as unbounded
                pull = torch.where(rows[:, None], pull,
                                   settings.step * newton_pull(field, end, goal))
        elif settings.newton:
            pull = settings.step * newton_pull(field, end, goal)
        else:
            u_end = tangent_bases(field, end)
            pull = settings.step * matvec(u_end, rmatvec(u_end, goal - end))
        if limits is not None:
            pull = limits.move(end, pull)
        work = torch.cat([work[:, :-1], (end + pull)[:, None]], 1)
        moved = row_dot(pull, pull).sqrt()
        if t > 2:
            inner = work[:, 1:-1]
            if any_rows(rows):
                lap = work[:, 2:] - 2.0 * inner + work[:, :-2]
                frames, inner_mask = face_frames(field, limits, inner, lap if release else None,
                                                 neighbours_along(limits, work) | stuck[:, 1:-1])
                released[:, 1:-1] = (side0[:, 1:-1] != 0) & (inner_mask > 0)
                move = length_step(work, frames[..., :field.d])
            elif _wide.wide(field, inner.shape[0] * inner.shape[1]):   # rows last (.wide)
                x = inner.permute(2, 0, 1).reshape(inner.shape[-1], -1)
                tangents = _wide.orthonormalise(_wide.tangent_rows(field, _wide.features(field, x)))
                move = _wide.length_step(work, tangents.reshape(*tangents.shape[:2],
                                                                *inner.shape[:2]))
            else:
                move = length_step(work, tangent_bases(field, inner))
            if limits is not None:
                move = limits.move(inner, move)
            work = torch.cat([work[:, :1], inner + move, work[:, -1:]], 1)
            moved = moved + row_dot(move, move).amax(-1).sqrt()
        moving = work[:, 1:]
        if _wide.wide(field, moving.shape[0] * moving.shape[1]) and not any_rows(
                None if limits is None else _bounded_rows(limits, work)):
            # a wide batch with nothing on a bound: the unbounded step with the rows last
            x = moving.permute(2, 0, 1).reshape(moving.shape[-1], -1)
            normals = _wide.tangent_frames(field, x)[field.d:]                  # (c, D, S)
            fix = _wide.manifold_step(field, work, normals.reshape(*normals.shape[:2],
                                                                    *moving.shape[:2]))
        else:
            frames = tangent_frames(field, moving)
            # a kink segment is measured: it ties the end on a bound to the path's leaf
            fix = bounded_manifold_step(field, limits, work, frames, free_kinks=False)
        if limits is not None:
            fix = limits.move(work[:, 1:], fix)
        work = torch.cat([work[:, :1], work[:, 1:] + fix], 1)
        moved = moved + row_dot(fix, fix).amax(-1).sqrt()
        if any_rows(rows):
            back = (limits.side(work) == side0) & (side0 != 0)
            stuck = (stuck | released) & back
        iterations[batch.idx] += 1
        path[batch.idx] = work
        done = moved <= tol_w
        if bool(done.any()):             # converged queries leave the batch
            converged[batch.idx] = done  # (the rows still iterating are all unconverged)
            work, goal, tol_w, stuck = batch.leave(done, work, goal, tol_w, stuck)
            if batch.empty:
                break
    return path, converged, iterations


def _project_bounded(field: TangentField, target: torch.Tensor, start: torch.Tensor,
                     settings: ProjectionSettings, limits: JointLimits | None):
    """:func:`project_paths` with both active-set strategies, the closer result per query.

    A bounded projection is a local search over a set with corners: from the same start,
    releasing bound coordinates can find an interior closest point that holding them misses,
    and holding them keeps a projection on the bound that releasing lets wander along the
    learnt field's smooth continuation. Both run (only the queries whose path touched a bound
    run twice); per query the converged result closer to the target wins (the released one on
    ties). A projection is a fixed point of the strategy that found it, and at distance 0
    nothing is closer, so projecting it again returns it.

    Returns:
        ((B, T, D) paths, (B,) converged, (B,) iterations).
    """
    path, converged, iterations = project_paths(field, target, start, settings, limits, True)
    if limits is None:
        return path, converged, iterations
    touched = limits.at(path).flatten(1).any(-1)
    if not bool(touched.any()):
        return path, converged, iterations
    idx = touched.nonzero().squeeze(-1)
    p2, c2, it2 = project_paths(field, target[idx], start[idx], settings, limits, False)
    d1 = (path[idx, -1] - target[idx]).norm(dim=-1)
    d2 = (p2[:, -1] - target[idx]).norm(dim=-1)
    tie = 1e-12 * (1.0 + d1)
    better = (c2 & ~converged[idx]) | ((c2 == converged[idx]) & (d2 < d1 - tie))
    path, converged, iterations = path.clone(), converged.clone(), iterations.clone()
    take = idx[better]
    path[take], converged[take] = p2[better], c2[better]
    iterations[idx] = iterations[idx] + it2
    return path, converged, iterations


def _consistent_anchor(model, field_, q, start, path, converged, iterations, settings,
                       rounds: int = 3, limits: JointLimits | None = None):
    """Re-project from the projection's own nearest training state where it is not the start.

    The learnt tangent field is not exactly integrable, so paths from different training states
    end on slightly different "leaves"; re-projecting a projected state from *its* nearest
    training state could then move it. Where the anchor of q and the anchor of its projection
    differ, q is projected again from the latter, up to ``rounds`` times, and the result whose
    anchor is its own nearest training state is kept (else the closest one).

    Returns:
        (start, path, converged, iterations), updated.
    """
    for _ in range(rounds):
        own = nearest_anchor(model, path[:, -1])
        moved = (own != start).any(-1)
        if not bool(moved.any()):
            break
        idx = moved.nonzero().squeeze(-1)
        p2, c2, it2 = _project_bounded(field_, q[idx], own[idx], settings, limits)
        start, path = start.clone(), path.clone()
        converged, iterations = converged.clone(), iterations + 0
        start[idx], path[idx], converged[idx] = own[idx], p2, c2
        iterations[idx] = iterations[idx] + it2
    return start, path, converged, iterations


def _from_anchors(model, field_, q, settings, limits):
    """Projections from the nearest training states, made anchor-consistent:
    (start, path, converged, iterations)."""
    start = nearest_anchor(model, q)
    if limits is not None:               # training states, within the limits up to rounding
        start = limits.check("model.anchors", start)
    path, converged, iterations = _project_bounded(field_, q, start, settings, limits)
    return _consistent_anchor(model, field_, q, start, path, converged, iterations, settings,
                              limits=limits)


def _settle(model, field_, start, path, converged, iterations, settings, limits,
            rounds: int = 3):
    """Replace bounded projections that are not fixed points of projection by their own
    projection, until they are.

    Near a kink of the set of optima the path from a training state is a local search whose
    route depends on the target: the projection p of q may be reached only on the route that
    aims at q, and projecting p itself can then end elsewhere. Where the projection of p (from
    p's anchor) converges to another point p', p' replaces p — it is a point the projection
    maps onto itself — for up to ``rounds`` rounds. Only queries whose path touched a bound are
    checked, so unbounded projections are unchanged.

    Returns:
        (start, path, converged, iterations), updated.
    """
    for _ in range(rounds):
        touched = limits.at(path).flatten(1).any(-1) & converged
        if not bool(touched.any()):
            break
        idx = touched.nonzero().squeeze(-1)
        end = path[idx, -1]
        s2, p2, c2, it2 = _from_anchors(model, field_, end, settings, limits)
        tol = settings.tol if settings.tol is not None else DEFAULT_TOL[end.dtype]
        moved = (p2[:, -1] - end).abs().amax(-1) > tol
        take = moved & c2
        iterations = iterations.clone()
        iterations[idx] = iterations[idx] + it2
        if not bool(take.any()):
            break
        rows = idx[take]
        start, path = start.clone(), path.clone()
        start[rows], path[rows] = s2[take], p2[take]
    return start, path, converged, iterations


def _prefer_interior(model, field_, q, start, path, converged, iterations, settings, limits):
    """A piecewise model (:mod:`~torchmanifold.manifold.pieces`): where the projection ended
    on a bound, project again from the nearest training state *off* the limits, and keep that
    projection where it converged strictly inside them.

    A face piece is fitted on its own states only and continues along the bound past the kink
    where it meets the interior piece; a path that starts on the face cannot leave it (the
    face's tangent spaces lie in the bound). The interior piece ends at the kink, so a
    projection onto it that converged inside the limits is a closest point of the union there,
    and the face is used where the interior's path runs into the bound and on along it.

    Returns:
        (start, path, converged, iterations), updated.
    """
    inner = model.kernel_piece is not None
    off = ~limits.at(model.anchors.to(q)).any(-1) if inner else None
    ended = limits.at(path[:, -1]).any(-1)
    if not inner or not bool(ended.any()) or not bool(off.any()):
        return start, path, converged, iterations
    idx = ended.nonzero().squeeze(-1)
    anchors = model.anchors.to(q)[off]
    s2 = anchors[nearest(q[idx], anchors)[1]]
    p2, c2, it2 = _project_bounded(field_, q[idx], s2, settings, limits)
    take = c2 & ~limits.at(p2[:, -1]).any(-1)
    iterations = iterations.clone()
    iterations[idx] = iterations[idx] + it2
    if bool(take.any()):
        rows = idx[take]
        start, path, converged = start.clone(), path.clone(), converged.clone()
        start[rows], path[rows], converged[rows] = s2[take], p2[take], True
    return start, path, converged, iterations


def projection(model: TangentSpaceModel, q, start=None, *,
               settings: ProjectionSettings | None = None, **overrides) -> ProjectionResult:
    """Project states onto the learnt manifold (§IV-C), with per-query convergence.

    Args:
        model: a fitted :class:`TangentSpaceModel`.
        q: (B, D) states (or (D,)); float32 or float64.
        start: optional (B, D) on-manifold starts (e.g. the last tracked states); default: the
            nearest training state of each query, which anchors the projection to the data —
            and then, where the projection's own nearest training state is another one, again
            from that one (:func:`_consistent_anchor`), which makes projection idempotent.
        settings: :class:`ProjectionSettings`; keyword overrides replace fields.

    With joint limits on the model the projection and its path lie within them (see the module
    docstring); ``q`` itself may lie outside (a perturbed state), a given ``start`` may not.

    Returns:
        :class:`ProjectionResult`.

    Raises:
        ValueError: wrong shapes or dimension, NaN/Inf, mismatched dtypes, bad settings, a
            ``start`` outside the model's joint limits.
    """
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    settings = replace(settings or ProjectionSettings(), **overrides)
    q = check_states("q", q, model.dim)
    limits = JointLimits.of(model, q)
    with torch.no_grad():
        field_ = TangentField(model, q.dtype, q.device)
        if start is None:
            start, path, converged, iterations = _from_anchors(model, field_, q, settings, limits)
            if limits is not None:
                start, path, converged, iterations = _settle(
                    model, field_, start, path, converged, iterations, settings, limits)
                start, path, converged, iterations = _prefer_interior(
                    model, field_, q, start, path, converged, iterations, settings, limits)
        else:
            start = check_states("start", start, model.dim, like=q, like_name="q")
            if limits is not None:
                limits.check("start", start)
            path, converged, iterations = _project_bounded(field_, q, start, settings, limits)
        bounded = None
        if settings.bound is not None:
            path, bounded = hold_to_support(model, path, settings.bound)
        out = path[:, -1]
        ell = model.mean_edge_length
        support = (support_distance(model, out[:, None], ell) if math.isfinite(ell) and ell > 0
                   else torch.full_like(out[:, 0], math.nan))
    return ProjectionResult(q=out, distance=(q - out).norm(dim=-1), converged=converged,
                            iterations=iterations, start=start, path=path,
                            support_distance=support,
                            extrapolation=support > settings.support_radius, settings=settings,
                            bounded=bounded,
                            at_limit=(limits.at(out).any(-1) if limits is not None
                                      else torch.zeros_like(converged)))


def project(model: TangentSpaceModel, q, start=None, **kwargs) -> torch.Tensor:
    """The closest on-manifold states: (B, D) -> (B, D). See :func:`projection` (which also
    reports convergence) for the arguments."""
    return projection(model, q, start, **kwargs).q


def manifold_distance(model: TangentSpaceModel, q, start=None, **kwargs) -> torch.Tensor:
    """The paper's manifold metric: the distance from each state to its projection.
    (B, D) -> (B,)."""
    return projection(model, q, start, **kwargs).distance


def centre_distance(model: TangentSpaceModel, q) -> torch.Tensor:
    """The naive metric the paper compares against (Fig. 7(a)): the distance to the nearest
    RBF centre. (B, D) -> (B,)."""
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    q = check_states("q", q, model.dim)
    return nearest(q, model.centres.to(q))[0]


__all__ = ["ProjectionResult", "ProjectionSettings", "anchor_spacing", "centre_distance",
           "hold_to_support", "manifold_distance", "nearest_anchor", "newton_pull", "project",
           "project_paths", "projection"]
