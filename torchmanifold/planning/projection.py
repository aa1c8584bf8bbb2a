"""Projection onto the learnt manifold and the manifold distance (§IV-C, Figs. 5 and 7).

The paper projects a state q by gradient steps q' ← q' + α H'H'ᵀ(q − q') from an on-manifold
start (the nearest training state, or a given one such as the last tracked state). Taken alone
those tangent steps leave a curved manifold at second order in their length. Here the moving
point q' is the free end of a short path of T waypoints that starts at the on-manifold start, and
the path is kept on the manifold the way geodesics are (:mod:`.geodesic`): per iteration

1. the paper's step at the end, q' ← q' + α P(q')(q − q');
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
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch
from scipy.spatial import cKDTree

from .._checks import check_states
from .._ops import matvec, nearest, rmatvec, row_dot
from ..manifold.model import TangentSpaceModel
from .frames import TangentField, tangent_frames
from .geodesic import (length_step, manifold_step, straight_line, support_distance,
                       waypoint_support)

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
    """

    num_points: int = 6
    step: float = 1.0
    max_iter: int = 100
    tol: float | None = None
    support_radius: float = 2.0
    bound: float | None = None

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


def nearest_anchor(model: TangentSpaceModel, q: torch.Tensor) -> torch.Tensor:
    """The nearest training state of each query. q: (B, D) -> (B, D)."""
    anchors = model.anchors.to(q)
    return anchors[nearest(q, anchors)[1]]


def anchor_spacing(model: TangentSpaceModel) -> float:
    """The training states' spacing: the median distance from each to its nearest other one.

    A k-d tree query (O(N log N)), cached on the model for its current anchors, so that a
    bounded projection in a control loop does not search the anchors again every step.
    """
    anchors = model.anchors.detach()
    if anchors.shape[0] < 2:
        raise ValueError("model: the spacing of its training states needs at least two of them")
    key = (anchors.data_ptr(), anchors._version, tuple(anchors.shape))
    cached = getattr(model, "_anchor_spacing_cache", None)
    if cached is None or cached[0] != key:
        points = anchors.cpu().double().numpy()
        dist = cKDTree(points).query(points, k=2)[0][:, 1]          # the nearest other state
        cached = (key, float(torch.from_numpy(dist).median()))      # the lower middle one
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


def project_paths(field: TangentField, target: torch.Tensor, start: torch.Tensor,
                  settings: ProjectionSettings):
    """The iteration of the module docstring.

    Args:
        target: (B, D) the states to project; start: (B, D) on-manifold starts.

    Returns:
        ((B, T, D) paths whose last waypoint is the projection, (B,) converged, (B,) iterations).
    """
    b, t = target.shape[0], settings.num_points
    tol = settings.tol if settings.tol is not None else DEFAULT_TOL[target.dtype]
    scale = 1.0 + (target - start).norm(dim=-1)
    path = straight_line(start, start, t)                # every waypoint at the start
    converged = torch.zeros(b, dtype=torch.bool, device=target.device)
    iterations = torch.zeros(b, dtype=torch.long, device=target.device)
    idx = torch.arange(b, device=target.device)
    work, goal, tol_w = path, target, tol * scale
    for _ in range(settings.max_iter):
        end = work[:, -1]
        u_end = tangent_frames(field, end)[..., :field.d]                # (B, D, d)
        pull = matvec(u_end, rmatvec(u_end, goal - end))
        work = torch.cat([work[:, :-1], (end + settings.step * pull)[:, None]], 1)
        moved = row_dot(pull, pull).sqrt() * settings.step
        if t > 2:
            frames = tangent_frames(field, work[:, 1:-1])
            move = length_step(work, frames[..., :field.d])
            work = torch.cat([work[:, :1], work[:, 1:-1] + move, work[:, -1:]], 1)
            moved = moved + row_dot(move, move).amax(-1).sqrt()
        frames = tangent_frames(field, work[:, 1:])
        fix = manifold_step(field, work, frames)
        work = torch.cat([work[:, :1], work[:, 1:] + fix], 1)
        moved = moved + row_dot(fix, fix).amax(-1).sqrt()
        iterations[idx] += 1
        path[idx] = work
        done = moved <= tol_w
        if bool(done.any()):             # converged queries leave the batch
            converged[idx[done]] = True
            idx, work, goal, tol_w = idx[~done], work[~done], goal[~done], tol_w[~done]
            if idx.numel() == 0:
                break
    return path, converged, iterations


def _consistent_anchor(model, field_, q, start, path, converged, iterations, settings,
                       rounds: int = 3):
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
        p2, c2, it2 = project_paths(field_, q[idx], own[idx], settings)
        start, path = start.clone(), path.clone()
        converged, iterations = converged.clone(), iterations + 0
        start[idx], path[idx], converged[idx] = own[idx], p2, c2
        iterations[idx] = iterations[idx] + it2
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

    Returns:
        :class:`ProjectionResult`.

    Raises:
        ValueError: wrong shapes or dimension, NaN/Inf, mismatched dtypes, bad settings.
    """
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    settings = replace(settings or ProjectionSettings(), **overrides)
    q = check_states("q", q, model.dim)
    with torch.no_grad():
        field_ = TangentField(model, q.dtype, q.device)
        if start is None:
            start = nearest_anchor(model, q)
            path, converged, iterations = project_paths(field_, q, start, settings)
            start, path, converged, iterations = _consistent_anchor(
                model, field_, q, start, path, converged, iterations, settings)
        else:
            start = check_states("start", start, model.dim, like=q, like_name="q")
            path, converged, iterations = project_paths(field_, q, start, settings)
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
                            bounded=bounded)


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
           "hold_to_support", "manifold_distance", "nearest_anchor", "project", "project_paths",
           "projection"]
