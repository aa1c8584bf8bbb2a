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
(:func:`.faces.face_frames`). A projection on a bound is a fixed point of the same iteration
(its pull is zero, so its bound coordinates stay held), which keeps projection idempotent there.
``ProjectionResult.at_limit`` flags the projections that lie on a limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch

from .._checks import check_states
from .._ops import nearest
from ..manifold.limits import JointLimits
from ..manifold.model import TangentSpaceModel
from .batch import in_chunks, released
from .frames import TangentField
from .projection_path import DEFAULT_TOL, ProjectionSettings, project_paths
from .support import hold_to_support, support_distance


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


def _from_data(model, field_, q, settings, limits):
    """Projections from the data (the default start): from the nearest training states, made
    anchor-consistent, and with a piecewise model preferring the interior piece where the
    projection ended on a bound: (start, path, converged, iterations)."""
    start, path, converged, iterations = _from_anchors(model, field_, q, settings, limits)
    if limits is None:
        return start, path, converged, iterations
    return _prefer_interior(model, field_, q, start, path, converged, iterations, settings,
                            limits)


def _settle(model, field_, start, path, converged, iterations, settings, limits,
            rounds: int = 3):
    """Replace projections that are not fixed points of projection by their own projection,
    until they are.

    Near a kink of the set of optima the path from a training state is a local search whose
    route depends on the target: the projection p of q may be reached only on the route that
    aims at q, and projecting p itself can then end elsewhere; so can a projection whose own
    nearest training state is still not its start after :func:`_consistent_anchor`'s rounds
    (far from the data, where the leaves of the field part). Where the projection of p — the
    whole default projection, :func:`_from_data`, the one projecting p again would run —
    converges to another point p', p' replaces p (a point the projection maps onto itself),
    for up to ``rounds`` rounds. Only those queries are checked: the converged ones whose path
    touched a bound or whose anchor is not their projection's own, so the others are unchanged.

    Returns:
        (start, path, converged, iterations), updated.
    """
    for _ in range(rounds):
        check = (nearest_anchor(model, path[:, -1]) != start).any(-1)
        if limits is not None:
            check = check | limits.at(path).flatten(1).any(-1)
        check = check & converged
        if not bool(check.any()):
            break
        idx = check.nonzero().squeeze(-1)
        end = path[idx, -1]
        s2, p2, c2, it2 = _from_data(model, field_, end, settings, limits)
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

    A large batch is projected :data:`~.batch.CHUNK_QUERIES` states at a time
    (:func:`~.batch.in_chunks`), so its working memory stays bounded.

    Returns:
        ProjectionResult: q (B, D), distance (B,), converged, iterations, path (B, T, D),
        ..., in ``q``'s dtype, on its device; ``path[:, 0]`` is the start and
        ``path[:, -1]`` the projection. With the default start, projecting a projection returns
        it, to the solver's tolerance (idempotent).

    Raises:
        ValueError: naming the argument: ``model`` not a :class:`TangentSpaceModel`; ``q`` or
            ``start`` not float32/float64 (B, D) with the model's D, NaN/Inf, or a ``start``
            of another shape, dtype or device than ``q``; a ``start`` outside the model's
            joint limits; a setting out of range (:class:`ProjectionSettings`).
        TypeError: an override that is no field of :class:`ProjectionSettings`.
    """
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    settings = replace(settings or ProjectionSettings(), **overrides)
    q = check_states("q", q, model.dim)
    if start is not None:
        start = check_states("start", start, model.dim, like=q, like_name="q")
        limits = JointLimits.of(model, q)
        if limits is not None:
            limits.check("start", start)
    return in_chunks(lambda qc, sc: _projection(model, qc, sc, settings), q.shape[0], q, start)


def _projection(model: TangentSpaceModel, q: torch.Tensor, start: torch.Tensor | None,
                settings: ProjectionSettings) -> ProjectionResult:
    """:func:`projection` of checked states (one chunk)."""
    limits = JointLimits.of(model, q)
    with torch.inference_mode():         # no autograd bookkeeping (see batch.released)
        field_ = TangentField.cached(model, q.dtype, q.device)
        if start is None:
            start, path, converged, iterations = _from_data(model, field_, q, settings, limits)
            start, path, converged, iterations = _settle(
                model, field_, start, path, converged, iterations, settings, limits)
        else:
            path, converged, iterations = _project_bounded(field_, q, start, settings, limits)
        bounded = None
        if settings.bound is not None:
            path, bounded = hold_to_support(model, path, settings.bound)
        out = path[:, -1]
        ell = model.mean_edge_length
        support = (support_distance(model, out[:, None], ell) if math.isfinite(ell) and ell > 0
                   else torch.full_like(out[:, 0], math.nan))
        at_limit = (limits.at(out).any(-1) if limits is not None
                    else torch.zeros_like(converged))
    start, path, converged, iterations, support, bounded, at_limit = released(
        start, path, converged, iterations, support, bounded, at_limit)
    out = path[:, -1]
    return ProjectionResult(q=out, distance=(q - out).norm(dim=-1), converged=converged,
                            iterations=iterations, start=start, path=path,
                            support_distance=support,
                            extrapolation=support > settings.support_radius, settings=settings,
                            bounded=bounded, at_limit=at_limit)


def project(model: TangentSpaceModel, q, start=None, **kwargs) -> torch.Tensor:
    """The closest on-manifold states: ``projection(model, q, start, **kwargs).q``.

    Use it where only the states are wanted (a controller's projection); :func:`projection`
    also reports convergence, the path and the support, and documents the arguments.

    Args:
        model: a fitted :class:`TangentSpaceModel`.
        q: (B, D) states (or (D,)); float32 or float64.
        start: optional (B, D) on-manifold starts; default: the nearest training states.
        **kwargs: ``settings=`` or :class:`ProjectionSettings` fields.

    Returns:
        (B, D) projections in ``q``'s dtype, on its device; within the model's joint limits.

    Raises:
        ValueError: as :func:`projection`.
        TypeError: as :func:`projection`.
    """
    return projection(model, q, start, **kwargs).q


def manifold_distance(model: TangentSpaceModel, q, start=None, **kwargs) -> torch.Tensor:
    """The paper's manifold metric (Fig. 7(b)): the distance from each state to its projection,
    ``projection(model, q, start, **kwargs).distance``.

    Args:
        model: a fitted :class:`TangentSpaceModel`.
        q: (B, D) states (or (D,)); float32 or float64.
        start: optional (B, D) on-manifold starts; default: the nearest training states.
        **kwargs: ``settings=`` or :class:`ProjectionSettings` fields.

    Returns:
        (B,) distances ||q − project(q)|| >= 0 in ``q``'s dtype, on its device (in state
        units, rad for joint states).

    Raises:
        ValueError: as :func:`projection`.
        TypeError: as :func:`projection`.
    """
    return projection(model, q, start, **kwargs).distance


def centre_distance(model: TangentSpaceModel, q) -> torch.Tensor:
    """The naive metric the paper compares against (Fig. 7(a)): the distance to the nearest
    RBF centre.

    Args:
        model: a fitted :class:`TangentSpaceModel`.
        q: (B, D) states (or (D,)); float32 or float64.

    Returns:
        (B,) distances >= 0 in ``q``'s dtype, on its device.

    Raises:
        ValueError: ``model`` not a :class:`TangentSpaceModel`, or ``q`` not finite
            float32/float64 (B, D) with the model's D.
    """
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    q = check_states("q", q, model.dim)
    return nearest(q, model.centres.to(q))[0]


__all__ = ["ProjectionResult", "centre_distance", "manifold_distance", "nearest_anchor", "project",
           "projection"]
