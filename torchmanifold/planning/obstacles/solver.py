"""The obstacle solver over the free one: ``tm.geodesic(..., obstacles=tm.Obstacles(...))``.

:func:`constrained_geodesic` checks the query (:class:`~torchmanifold.planning.geodesic.GeodesicQuery`)
and the obstacles (:func:`.problem.prepare`) before anything is planned, plans the free
geodesics (:func:`torchmanifold.planning.geodesic.solve`) and bends them around the obstacles
(:func:`bend`):

1. Algorithm 2 (:mod:`.avoid`) from the free paths;
2. the smooth detours (:mod:`.detours`): the cleared path smoothed on the manifold with the
   clearance as a constraint (``smooth_iter=0`` skips it);
3. the side choice (:mod:`.free_graph`): a query still not clear (Algorithm 2 went round the
   side where, in fk mode, a link sweeps through the sphere) is planned again from the shortest
   path over the training states whose robot is clear and relaxed by 1–2; the better result is
   kept (clear over not clear, else the larger clearance); ``free_graph=False`` skips it.

The clearance is checked on the **continuous path** (:mod:`.clearance`): every segment's exact
distance to every obstacle point; in fk mode the link capsules of every pose sampled along
every segment. Endpoints inside an obstacle (points: within r of an obstacle point; fk: a
robot point closer than the margin to a shape) are **flagged, not rejected**
(``endpoint_inside``): in a batch the other queries are still planned, and such a query ends
with ``clear`` False — its fixed endpoints cannot be moved out.
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import torch

from ..frames import TangentField
from ..geodesic import GeodesicQuery, GeodesicResult, solve
from ..faces import path_at_limit
from ..steps import manifold_error
from ..support import support_distance
from ..trajectory import path_length
from .avoid import avoid
from .clearance import is_clear, required_of, subset, term_list
from .detours import smooth_with
from .free_graph import free_graph_detours
from .problem import ObstacleProblem, prepare, terms
from .spec import Obstacles


@dataclass
class ConstrainedGeodesicResult(GeodesicResult):
    """Paths planned around obstacles (Algorithm 2), per query: the fields of
    :class:`~torchmanifold.planning.geodesic.GeodesicResult` for the constrained ``path``, and

    Attributes:
        unconstrained: (B, T, D) the free geodesic the obstacles bent.
        clear: (B,) bool, the whole continuous path clears the obstacles by the clearance
            (points: every segment at least r from every obstacle point, and with task-space
            shapes the task point of the path outside them; fk: every link capsule of every
            pose along the path at least the margin outside every shape) and neither endpoint
            is inside one (:mod:`.clearance`).
        min_clearance: (B,) the smallest distance of the continuous path to an obstacle point
            (points, state units) or the smallest signed distance of the robot to a shape over
            the path (fk, task units).
        clearance: (B,) the clearance asked for (r, or the margin).
        task_clearance: (B,) points mode with shapes: the smallest signed task-space distance
            of the path's task point to a shape; else None.
        endpoint_inside: (B,) bool, the start or goal lies in an obstacle (points: within r of
            an obstacle point; fk: closer than the margin to a shape) — flagged, never cleared.
        obstacle_iterations: (B,) Algorithm 2 iterations.
        smooth_iterations: (B,) accepted steps of the detour smoothing (:mod:`.detours`).
        free_graph: (B,) bool, the path kept was planned from the free training states
            (:mod:`.free_graph`: the direct detour did not come clear).
        obstacle_points, obstacle_mask: (B, M, D) state-space obstacle points and (B, M) bool
            the ones in use (points mode), else None.
    """

    unconstrained: torch.Tensor | None = None
    clear: torch.Tensor | None = None
    min_clearance: torch.Tensor | None = None
    endpoint_inside: torch.Tensor | None = None
    obstacle_iterations: torch.Tensor | None = None
    obstacle_points: torch.Tensor | None = None
    obstacle_mask: torch.Tensor | None = None
    clearance: torch.Tensor | None = None
    task_clearance: torch.Tensor | None = None
    smooth_iterations: torch.Tensor | None = None
    free_graph: torch.Tensor | None = None


def constrained_geodesic(model, start, goal, obstacles: Obstacles, num_points: int | None = None,
                         *, settings=None, initial=None, **overrides) -> ConstrainedGeodesicResult:
    """Geodesics around obstacles: the free solver's paths bent by :func:`bend`.

    Args:
        model, start, goal, num_points, settings, initial, overrides: as for
            :func:`torchmanifold.planning.geodesic.free_geodesic`.
        obstacles: :class:`~.spec.Obstacles`.

    Returns:
        A :class:`ConstrainedGeodesicResult`.

    Raises:
        ValueError: as the free solver, and naming the field of ``obstacles`` at fault.
    """
    query = GeodesicQuery.check(model, start, goal, num_points, settings=settings,
                                initial=initial, **overrides)
    problem = prepare(model, obstacles, query.start)
    free = solve(model, query)
    return bend(problem, model, free, query.ell, query.limits)


def _endpoints_inside(term, path0: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(B,) bool: the start or the goal lies within the clearance of an obstacle."""
    ends = torch.stack([path0[:, 0], path0[:, -1]], 1)
    inside = torch.zeros(path0.shape[0], dtype=torch.bool, device=path0.device)
    for t in term_list(term):
        inside |= (t.state_clearance(ends, idx) < required_of(t, idx, path0)[:, None]).any(-1)
    return inside


def _detours(problem: ObstacleProblem, model, field, term, path0, cap, inside, limits):
    """Algorithm 2, the smoothing and the free-graph retry for T > 2: ((B, T, D) paths,
    (B,) Algorithm 2 iterations, (B,) smoothing iterations, (B,) bool taken from the graph)."""
    settings = problem.settings
    b, t, _ = path0.shape
    idx = torch.arange(b, device=path0.device)
    smooth_iters = torch.zeros(b, dtype=torch.long, device=path0.device)
    via_graph = torch.zeros(b, dtype=torch.bool, device=path0.device)
    path, _, _, iters = avoid(field, path0, term, cap, settings, limits, inside)
    moved = (iters > 0) | ~is_clear(term, path, idx)
    if settings.smooth_iter > 0 and t > 3 and bool(moved.any()):
        sel = moved.nonzero().squeeze(-1)
        path[sel], smooth_iters[sel] = smooth_with(field, settings, subset(term, sel), path[sel],
                                                   path_length(path0[sel]), limits,
                                                   problem.task_point)
    retry = ~is_clear(term, path, idx) & ~inside
    if settings.free_graph and t > 3 and bool(retry.any()):
        sel = retry.nonzero().squeeze(-1)
        better, cand, c_iters, c_smooth = free_graph_detours(model, field, problem, term, sel,
                                                             path, path0, cap, limits)
        take = sel[better]
        path[take], iters[take], smooth_iters[take] = cand, c_iters, c_smooth
        via_graph[take] = True
    return path, iters, smooth_iters, via_graph


def bend(problem: ObstacleProblem, model, result: GeodesicResult, ell: float, limits=None
         ) -> ConstrainedGeodesicResult:
    """Bend the free paths of ``result`` around the obstacles (see the module docstring).

    Args:
        problem: from :func:`.problem.prepare`; model: the TangentSpaceModel; result: the free
            GeodesicResult; ell: the model's ℓ; limits: the model's joint limits in the path's
            dtype, or None.

    Returns:
        The :class:`ConstrainedGeodesicResult`: the free result's fields for the bent ``path``
        (its ``length``, ``manifold_error``, ``support_distance``, ``extrapolation``,
        ``at_limit`` recomputed) and the obstacle fields.
    """
    path0 = result.path
    b, t, _ = path0.shape
    field = TangentField(model, path0.dtype, path0.device)
    idx = torch.arange(b, device=path0.device)
    with torch.no_grad():
        term, required, cap = terms(problem, path0, ell)
        inside = _endpoints_inside(term, path0, idx)
        if t > 2:
            path, iters, smooth_iters, via_graph = _detours(problem, model, field, term, path0,
                                                            cap, inside, limits)
        else:
            path, iters = path0.clone(), torch.zeros(b, dtype=torch.long, device=path0.device)
            smooth_iters, via_graph = iters.clone(), torch.zeros_like(inside)
        clear = is_clear(term, path, idx) & ~inside
        parts = term_list(term)
        min_clear = parts[0].path_clearance(path, idx)
        task_clear = parts[1].path_clearance(path, idx) if len(parts) > 1 else None
        error = manifold_error(field, path, limits)
        support = support_distance(model, path, ell)
    if bool(inside.any()):
        warnings.warn(f"obstacles: {int(inside.sum())} of {b} queries start or end inside an "
                      f"obstacle; their fixed endpoints cannot be cleared (see "
                      f"result.endpoint_inside)", stacklevel=4)
    base = {f.name: getattr(result, f.name) for f in dataclasses.fields(GeodesicResult)}
    return ConstrainedGeodesicResult(**(base | dict(
        path=path, length=path_length(path), manifold_error=error, support_distance=support,
        extrapolation=support > result.settings.support_radius,
        at_limit=path_at_limit(limits, path), unconstrained=path0, clear=clear,
        min_clearance=min_clear, clearance=required, task_clearance=task_clear,
        endpoint_inside=inside, obstacle_iterations=iters, smooth_iterations=smooth_iters,
        free_graph=via_graph, obstacle_points=problem.points, obstacle_mask=problem.mask)))


def path_clearance(model, path: torch.Tensor, obstacles, *,
                   problem: ObstacleProblem | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Check given paths against obstacles on the continuous path (as ``res.clear`` does).

    Args:
        model: the TangentSpaceModel; path: (B, T, D) paths (T >= 1; a single state is a path
            of one pose); obstacles: :class:`~.spec.Obstacles` (or a (M, D) / (B, M, D) tensor
            of state-space points); problem: an already prepared :class:`ObstacleProblem`
            (then ``obstacles`` is not used and may be None).

    Returns:
        ((B,) bool clear, (B,) the smallest clearance over the path (points: state units; fk:
        task units), (B,) the clearance asked for).
    """
    if not isinstance(path, torch.Tensor) or path.dim() != 3:
        shape = tuple(path.shape) if isinstance(path, torch.Tensor) else type(path).__name__
        raise ValueError(f"path: expected (B, T, D) paths, got {shape}")
    if path.shape[1] == 1:
        path = path.expand(-1, 2, -1)
    if problem is None:
        problem = prepare(model, Obstacles.of(obstacles), path[:, 0])
    ell = model.mean_edge_length
    idx = torch.arange(path.shape[0], device=path.device)
    with torch.no_grad():
        term, required, _ = terms(problem, path, ell if math.isfinite(ell) else 1.0)
        clear = is_clear(term, path, idx)
        return clear, term_list(term)[0].path_clearance(path, idx), required


__all__ = ["ConstrainedGeodesicResult", "bend", "constrained_geodesic", "path_clearance"]
