"""Constrained geodesics that avoid obstacles on the learnt manifold (§IV-B, Algorithm 2, Figs. 3–4).

An unconstrained geodesic (:func:`torchmanifold.geodesic`) is bent around obstacles by the
paper's spring system, per iteration and for all queries at once:

1. **forces** on every interior waypoint q_i: springs to its two neighbours, |f| = L − ||q_j − q_i||
   (repulsive below the rest length L, attractive above it), averaged; and the obstacle term,
   averaged over the obstacle points o_k within βℓ of q_i, |f| = βℓ − ||q_i − o_k||, away from o_k;
2. the mean force is **projected onto the tangent space**, H Hᵀ f̄ (orthonormal bases), and the
   waypoint moves by γ times it;
3. **curvature smoothing** (§IV-B2): C^i = (q_{i+1} − 2q_i + q_{i−1}) / s², its mean C̄ over the
   path; each waypoint moves by w s²/2 (C^i − C̄) projected onto the tangent space — the descent
   direction of ½Σ||C^i − C̄||² (a discrete Laplacian smoothing towards uniform curvature);
4. a Gauss–Newton step on err_M (:func:`.geodesic.manifold_step`) keeps the waypoints on the
   learnt manifold; the endpoints never move.

A query stops when every interior waypoint is clear of the obstacles (no obstacle point within
ℓ, the clearance — the repulsion reaches further, βℓ, since it fades to zero at its range: the
paper's 𝒪 = ∅), or when no waypoint moves by more than tol × the mean segment length.

Two kinds of obstacles (``obstacle_mode``):

- ``"points"`` (the paper's): obstacle points O in state space, (M, D) for all queries or
  (B, M, D) per query. Task-space shapes (:class:`Sphere`, :class:`Box`, :mod:`.shapes`)
  become such points by sampling the solid (its surface and interior) and mapping every sample
  onto the manifold with :func:`manifold_ik` (:mod:`.ik`: Gauss–Newton on ||task(q) − x||² over
  tangent moves from the nearest training state, kept on the manifold) — the "no-go patch" M ∩ O.
- ``"fk"`` (beyond the paper): the shapes' signed distance to the robot's points (the task point,
  e.g. the tip, or several link origins) through forward kinematics. The obstacle term is the
  Gauss–Newton move, restricted to the tangent space, that brings the violation
  v(q) = Σ_p max(0, margin − sd_p(q)) to zero (its gradient by autograd), capped at ℓ per step;
  a waypoint is clear when every robot point is at least ``margin`` outside every shape.

Endpoints inside an obstacle (points: within βℓ of an obstacle point; fk: a robot point inside a
shape) are **flagged, not rejected** (``endpoint_inside``): in a batch the other queries are still
planned, and such a query ends with ``clear`` False — its fixed endpoints cannot be moved out.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable

import torch

from .._checks import FLOAT_DTYPES, check_finite
from .._ops import row_dot
from .batch import ActiveBatch
from .frames import TangentField, tangent_frames
from .ik import (ManifoldIKResult, _task_points, link_points,  # noqa: F401  (re-exported)
                 manifold_ik, task_jacobian)
from .shapes import Box, Sphere, _as_shapes  # noqa: F401  (re-exported)
from .steps import bounded_manifold_step, manifold_error, path_at_limit, support_distance
from .trajectory import path_length

MODES = ("points", "fk")


# ---------------------------------------------------------------------------- settings / result
@dataclass(frozen=True)
class ObstacleSettings:
    """Settings of the constrained geodesic (Algorithm 2).

    Attributes:
        beta: β > 1: the obstacle term acts within βℓ of an obstacle point (points mode) or
            within β × margin of a shape (fk mode), and a waypoint is clear at ℓ (margin) —
            the term fades to 0 at its range, so clearing needs the range beyond the clearance.
            A range that covers an obstacle's whole patch (β ≈ 4 with ℓ the path's spacing)
            also pushes waypoints deep inside it, where nearby points alone balance out.
        step: γ, the step along the projected mean force, in (0, 1].
        max_iter: iterations at most.
        smoothing: w >= 0, the curvature-smoothing step (0: none).
        tol: a query stops when no waypoint moves by more than tol × its mean segment length.
        length: ℓ of Algorithm 2 (state units): ``"spacing"`` (default), each query's
            unconstrained mean segment length; None, the model's mean neighbour distance (the
            paper's, a coarse unit for paths much finer than the data: 0.42 rad for
            arm3_weighted against 0.08 rad between waypoints); or a number.
        rest_length: L of the springs: None, each path's current mean segment length (the springs
            then keep the waypoints evenly spaced without pulling the path back through the
            obstacle); a number: a fixed L (the paper uses ℓ).
        margin: fk mode: the clearance (task units) every robot point keeps from every shape.
        retraction_steps: Gauss–Newton steps on err_M after each update.
        sideways: keep only the obstacle term's part across the path (within the tangent
            space). Its part along the path only bunches the waypoints up on either side of an
            obstacle — one long segment across it — against the springs; the paper keeps it.
        one_side: with ``sideways``, flip the pushes that point against the sum of a query's
            pushes, so that the whole path goes round the obstacle on one side; without it the
            waypoints either side of an obstacle's centre are pushed to opposite sides and the
            path zigzags across it.
        num_samples: task-space shapes in points mode: samples per shape (its surface and
            interior) mapped onto the manifold.
        seed: seed of those samples.
    """

    beta: float = 4.0
    step: float = 0.5
    max_iter: int = 300
    smoothing: float = 0.3
    tol: float = 1e-6
    length: float | str | None = "spacing"
    rest_length: float | None = None
    margin: float = 0.01
    retraction_steps: int = 1
    sideways: bool = True
    one_side: bool = True
    num_samples: int = 200
    seed: int = 0

    def __post_init__(self):
        if not (isinstance(self.beta, (int, float)) and self.beta > 1 and math.isfinite(self.beta)):
            raise ValueError(f"beta: expected a number > 1 (the obstacle range is βℓ, β ∈ (1, ∞)), "
                             f"got {self.beta!r}")
        if not (isinstance(self.step, (int, float)) and 0 < self.step <= 1):
            raise ValueError(f"step: expected 0 < step <= 1, got {self.step!r}")
        for name in ("max_iter", "retraction_steps", "num_samples", "seed"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
        if self.num_samples < 1:
            raise ValueError(f"num_samples: expected a positive integer, got {self.num_samples!r}")
        if not (isinstance(self.smoothing, (int, float)) and 0 <= self.smoothing <= 1):
            raise ValueError(f"smoothing: expected 0 <= smoothing <= 1, got {self.smoothing!r}")
        if not (isinstance(self.tol, (int, float)) and self.tol > 0):
            raise ValueError(f"tol: expected a positive number, got {self.tol!r}")
        if self.length is not None and self.length != "spacing" and not (
                isinstance(self.length, (int, float)) and self.length > 0
                and math.isfinite(self.length)):
            raise ValueError(f"length: expected None, 'spacing' or a positive number, "
                             f"got {self.length!r}")
        if self.rest_length is not None and not (isinstance(self.rest_length, (int, float))
                                                 and self.rest_length > 0):
            raise ValueError(f"rest_length: expected None or a positive number, "
                             f"got {self.rest_length!r}")
        if not (isinstance(self.margin, (int, float)) and self.margin >= 0):
            raise ValueError(f"margin: expected a non-negative number, got {self.margin!r}")


def shape_points(model, task: Callable, shapes: list, batch: int, settings: ObstacleSettings,
                 dtype, device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Task-space shapes as state-space obstacle points on the manifold (points mode).

    Returns:
        ((B, M, D) points, (B, M) bool: the sample was mapped, (B, M, m) the task samples).
    """
    g = torch.Generator().manual_seed(settings.seed)
    samples = []
    for s in shapes:
        x = s.sample(settings.num_samples, g).to(dtype=dtype, device=device)   # (Bs, n, m)
        samples.append(x.expand(batch, -1, -1))
    x = torch.cat(samples, 1)                                            # (B, M, m)
    b, m_pts, m = x.shape
    sol = manifold_ik(model, task, x.reshape(-1, m), tol=1e-4 * max(1.0, float(x.abs().max())))
    return sol.q.reshape(b, m_pts, -1), sol.ok.reshape(b, m_pts), x


# ---------------------------------------------------------------------------- the solver
class _PointObstacles:
    """The points-mode obstacle term of Algorithm 2."""

    def __init__(self, points: torch.Tensor, mask: torch.Tensor, unit: torch.Tensor, beta: float):
        self.points, self.mask = points, mask                           # (B, M, D), (B, M)
        self.unit, self.radius = unit, beta * unit                       # ℓ, βℓ: (B,)

    def distances(self, x: torch.Tensor, idx: torch.Tensor):
        """x (b, n, D) -> ((b, n, M, D) x − o, (b, n, M) distances; masked points at inf)."""
        diff = x[:, :, None, :] - self.points[idx][:, None]
        dist = diff.norm(dim=-1)
        dist = torch.where(self.mask[idx][:, None], dist, torch.full_like(dist, math.inf))
        return diff, dist

    def clearance(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """(b, n, D) -> (b, n) the distance to the nearest obstacle point minus ℓ."""
        return self.distances(x, idx)[1].amin(-1) - self.unit[idx, None]

    def force(self, x: torch.Tensor, idx: torch.Tensor, bases: torch.Tensor, ell: torch.Tensor):
        """The mean repulsion of the points within βℓ: (b, n, D) (not yet projected)."""
        diff, dist = self.distances(x, idx)
        r = self.radius[idx, None, None]
        push = (r - dist).clamp_min(0.0)                                 # βℓ − ||q − o||, in range
        inrange = (push > 0).to(x.dtype)
        unit = diff / dist.clamp_min(torch.finfo(x.dtype).tiny)[..., None]
        total = (push[..., None] * unit).sum(-2)
        return total / inrange.sum(-1).clamp_min(1.0)[..., None]


class _FKObstacles:
    """The fk-mode obstacle term: signed distance of the robot's points to task-space shapes."""

    def __init__(self, shapes: list, task: Callable, margin: float, beta: float):
        self.shapes, self.task, self.margin, self.range = shapes, task, margin, beta * margin

    def signed(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """(b, n, D) -> (b, n) the smallest signed distance of a robot point to a shape."""
        b, n, dim = x.shape
        pts = _task_points(self.task, x.reshape(b * n, dim))             # (b n, P, m)
        pts = pts.reshape(b, n * pts.shape[1], -1)
        sd = torch.stack([s.signed_distance(pts, idx) for s in self.shapes], 0).amin(0)
        return sd.reshape(b, n, -1).amin(-1)

    def clearance(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        return self.signed(x, idx) - self.margin

    def force(self, x: torch.Tensor, idx: torch.Tensor, bases: torch.Tensor, ell: torch.Tensor):
        """The tangent Gauss–Newton move that zeroes Σ_p max(0, β margin − sd_p), capped at ℓ."""
        b, n, dim = x.shape
        with torch.enable_grad():
            q = x.detach().requires_grad_(True)
            pts = _task_points(self.task, q.reshape(b * n, dim))
            pts = pts.reshape(b, n * pts.shape[1], -1)
            sd = torch.stack([s.signed_distance(pts, idx) for s in self.shapes], 0)    # (k, b, n P)
            viol = (self.range - sd).clamp_min(0.0)
            viol = viol.reshape(viol.shape[0], b, n, -1).sum((0, -1))            # (b, n)
            grad = torch.autograd.grad(viol.sum(), q)[0]
        g_t = (bases @ (bases.transpose(-1, -2) @ grad[..., None]))[..., 0]      # (b, n, D)
        g2 = row_dot(g_t, g_t)
        move = -(viol / g2.clamp_min(torch.finfo(x.dtype).tiny))[..., None] * g_t
        move = torch.where((g2 > 0)[..., None], move, torch.zeros_like(move))
        size = move.norm(dim=-1, keepdim=True)
        cap = ell[:, None, None]
        return move * (cap / torch.maximum(size, cap))


def _spring_force(path: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
    """The mean spring force on each interior waypoint from its two neighbours.

    Args:
        path: (b, T, D); rest: (b,) rest lengths L.

    Returns:
        (b, T−2, D): ½[(s_i − L) u_i − (s_{i−1} − L) u_{i−1}], u_i the unit segment i → i+1.
    """
    delta = path[:, 1:] - path[:, :-1]
    s = row_dot(delta, delta).sqrt()
    unit = delta / s.clamp_min(torch.finfo(path.dtype).tiny)[..., None]
    f = (s - rest[:, None])[..., None] * unit                           # (b, T−1, D)
    return 0.5 * (f[:, 1:] - f[:, :-1])


def _curvature_move(path: torch.Tensor) -> torch.Tensor:
    """s²/2 (C^i − C̄) of §IV-B2 for the interior waypoints: (b, T, D) -> (b, T−2, D)."""
    lap = path[:, 2:] - 2.0 * path[:, 1:-1] + path[:, :-2]               # s² C^i
    return 0.5 * (lap - lap.mean(1, keepdim=True))


def _project(bases: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """U Uᵀ v: (…, D, d), (…, D) -> (…, D)."""
    return (bases @ (bases.transpose(-1, -2) @ v[..., None]))[..., 0]


def _default_side(bases: torch.Tensor, along: torch.Tensor) -> torch.Tensor:
    """A deterministic sideways direction for an obstacle that lies exactly on a path (no push
    has a sideways part): the first tangent basis vector not along the path, made
    perpendicular to it, its sign aligned with the middle waypoint's. (b, n, D, d), (b, n, D)
    -> (b, n, D) unit vectors."""
    tiny = torch.finfo(bases.dtype).tiny
    best = None
    for k in range(bases.shape[-1]):
        e = bases[..., k]
        e = e - row_dot(e, along)[..., None] * along
        if best is None:
            best = e
        else:
            best = torch.where((row_dot(best, best) < 1e-6)[..., None], e, best)
    best = best / row_dot(best, best).sqrt().clamp_min(tiny)[..., None]
    ref = best[:, best.shape[1] // 2:best.shape[1] // 2 + 1]
    return torch.where((row_dot(best, ref.expand_as(best)) < 0)[..., None], -best, best)


def _checked(path: torch.Tensor) -> torch.Tensor:
    """The states a clear path keeps out of the obstacles: the interior waypoints and the
    midpoints of all segments, so that no segment jumps across an obstacle. (b, T, D) ->
    (b, 2T − 3, D)."""
    return torch.cat([path[:, 1:-1], 0.5 * (path[:, 1:] + path[:, :-1])], 1)


def avoid(field: TangentField, path: torch.Tensor, term, ell: torch.Tensor,
          settings: ObstacleSettings, limits=None):
    """Algorithm 2 from initial paths; endpoints stay fixed; batched over queries.

    Args:
        field: the model's tangent field; path: (B, T, D) initial (unconstrained) paths, T >= 3.
        term: the obstacle term (points or fk); ell: (B,) ℓ per query.
        limits: optional :class:`~torchmanifold.manifold.limits.JointLimits` (the path inside
            them): the force and smoothing moves are box steps, and the err_M step holds the
            coordinates on a bound (:func:`.geodesic.face_frames`), so no waypoint leaves them.

    Returns:
        ((B, T, D) paths, (B,) bool clear, (B,) bool converged (stopped by tol), (B,) iterations).
    """
    b = path.shape[0]
    path = path.clone()
    dev = path.device
    iterations = torch.zeros(b, dtype=torch.long, device=dev)
    stopped = torch.zeros(b, dtype=torch.bool, device=dev)
    clear = torch.zeros(b, dtype=torch.bool, device=dev)
    batch = ActiveBatch(b, dev)
    work = path
    d = field.d
    fixed_rest = settings.rest_length
    for it in range(settings.max_iter + 1):
        inner = work[:, 1:-1]
        is_clear = (term.clearance(_checked(work), batch.idx) >= 0).all(-1)
        clear[batch.idx] = is_clear
        if it == settings.max_iter or bool(is_clear.all()):
            break
        if bool(is_clear.any()):          # clear queries leave the batch (the paper's 𝒪 = ∅)
            keep = ~is_clear
            (work,) = batch.leave(~keep, work)
            inner = work[:, 1:-1]
        delta = work[:, 1:] - work[:, :-1]
        spacing = row_dot(delta, delta).sqrt().mean(-1)                 # (b,)
        frames = tangent_frames(field, inner)
        bases = frames[..., :d]
        rest = spacing if fixed_rest is None else torch.full_like(spacing, fixed_rest)
        push = _project(bases, term.force(inner, batch.idx, bases, ell[batch.idx]))
        if settings.sideways:            # drop the obstacle term's share along the path
            along = _project(bases, work[:, 2:] - work[:, :-2])
            along = along / row_dot(along, along).sqrt().clamp_min(torch.finfo(work.dtype).tiny)[..., None]
            raw = push
            push = push - row_dot(push, along)[..., None] * along
            if settings.one_side:        # every waypoint goes round on the query's main side
                side = push.sum(1, keepdim=True)                        # (b, 1, D)
                size = row_dot(raw, raw).sqrt()                          # (b, n)
                weak = row_dot(side, side)[:, 0].sqrt() <= 1e-6 * size.sum(1)
                if bool((weak & (size.sum(1) > 0)).any()):   # an obstacle dead on the path
                    push = torch.where(weak[:, None, None], _default_side(bases, along)
                                       * size[..., None], push)
                    side = push.sum(1, keepdim=True)
                flip = row_dot(push, side.expand_as(push)) < 0
                push = torch.where(flip[..., None], -push, push)
        move = settings.step * (push + _project(bases, _spring_force(work, rest)))
        if settings.smoothing > 0:
            moved_path = torch.cat([work[:, :1], inner + move, work[:, -1:]], 1)
            move = move + settings.smoothing * _project(bases, _curvature_move(moved_path))
        if limits is not None:
            move = limits.move(inner, move)
        work = torch.cat([work[:, :1], inner + move, work[:, -1:]], 1)
        total = move
        for _ in range(settings.retraction_steps):
            fix = bounded_manifold_step(field, limits, work, tangent_frames(field, work[:, 1:-1]))
            if limits is not None:
                fix = limits.move(work[:, 1:-1], fix)
            work = torch.cat([work[:, :1], work[:, 1:-1] + fix, work[:, -1:]], 1)
            total = total + fix
        iterations[batch.idx] += 1
        path[batch.idx] = work
        small = row_dot(total, total).amax(-1).sqrt() <= settings.tol * spacing
        if bool(small.any()):
            stopped[batch.idx[small]] = True
            (work,) = batch.leave(small, work)
            if batch.empty:
                break
    return path, clear, stopped, iterations


# ---------------------------------------------------------------------------- public boundary
@dataclass
class ObstacleProblem:
    """Checked obstacles of one :func:`torchmanifold.geodesic` call (see :func:`prepare`).

    Attributes:
        mode: ``"points"`` or ``"fk"``.
        points: (B, M, D) state-space obstacle points (points mode), else None.
        mask: (B, M) bool, the points in use (task samples the manifold IK could not map are
            dropped).
        task_samples: (B, M, m) the task-space samples the points were mapped from, or None.
        shapes: the task-space shapes, or None.
        task: the robot-points map of fk mode (or of the points' mapping), or None.
        settings: :class:`ObstacleSettings`.
    """

    mode: str
    points: torch.Tensor | None
    mask: torch.Tensor | None
    task_samples: torch.Tensor | None
    shapes: list | None
    task: Callable | None
    settings: ObstacleSettings


def _task_of(task):
    if task is None:
        return None
    if hasattr(task, "task") and callable(task.task):     # a Skill
        return task.task
    if callable(task):
        return task
    raise ValueError(f"task: expected a Skill or a callable (S, D) -> (S, m) or (S, P, m), "
                     f"got {type(task).__name__}")


def prepare(model, obstacles, start: torch.Tensor, *, mode: str | None = None, task=None,
            settings: ObstacleSettings | None = None) -> ObstacleProblem:
    """Check the ``obstacles`` of a geodesic call early, before anything is planned.

    Args:
        model: the TangentSpaceModel; start: (B, D) checked start states (dtype, device, B).
        obstacles: (M, D) or (B, M, D) state-space points; or a :class:`Sphere` / :class:`Box`
            or a list of them (task space, m-dimensional; per-query shapes have (B, m) centres).
        mode: ``"points"`` or ``"fk"``; default ``"points"`` for point tensors and ``"fk"`` for
            shapes.
        task: for shapes: a Skill or a map (S, D) -> (S, m) (the task point) or (S, P, m)
            (several robot points, fk mode; e.g. :func:`link_points`).

    Raises:
        ValueError: naming ``obstacles``, ``obstacle_mode``, ``task`` or the setting at fault.
    """
    settings = settings or ObstacleSettings()
    if not isinstance(settings, ObstacleSettings):
        raise ValueError(f"obstacle_settings: expected an ObstacleSettings, got "
                         f"{type(settings).__name__}")
    if mode is not None and mode not in MODES:
        raise ValueError(f"obstacle_mode: expected one of {MODES}, got {mode!r}")
    b, dim = start.shape
    shapes = _as_shapes(obstacles)
    fn = _task_of(task)
    if shapes is None:
        if not isinstance(obstacles, torch.Tensor):
            raise ValueError(f"obstacles: expected a (M, {dim}) or (B, M, {dim}) tensor of "
                             f"state-space points, or Sphere/Box task-space shapes, got "
                             f"{type(obstacles).__name__}")
        if mode == "fk":
            raise ValueError("obstacle_mode: 'fk' needs task-space shapes (Sphere/Box) as "
                             "obstacles, got a tensor of state-space points")
        if obstacles.dtype not in FLOAT_DTYPES:
            raise ValueError(f"obstacles: expected a float32 or float64 tensor, got {obstacles.dtype}")
        pts = obstacles
        if pts.dim() == 2:
            pts = pts[None]
        if pts.dim() != 3 or pts.shape[-1] != dim or pts.shape[1] < 1 or pts.shape[0] not in (1, b):
            raise ValueError(f"obstacles: expected shape (M, {dim}) or ({b}, M, {dim}) — points "
                             f"in the D={dim} state space, the same for all queries or one set "
                             f"per query — got {tuple(obstacles.shape)}")
        check_finite("obstacles", pts)
        pts = pts.to(dtype=start.dtype, device=start.device).expand(b, -1, -1)
        mask = torch.ones(pts.shape[:2], dtype=torch.bool, device=start.device)
        return ObstacleProblem("points", pts, mask, None, None, fn, settings)
    mode = mode or "fk"
    if fn is None:
        raise ValueError("task: task-space obstacles (Sphere/Box) need the task map — pass "
                         "task=skill (or a callable (S, D) -> (S, m))")
    with torch.no_grad():
        probe = _task_points(fn, start[:1])
    m = probe.shape[-1]
    for i, s in enumerate(shapes):
        if s.dim != m:
            raise ValueError(f"obstacles[{i}]: a {s.dim}-D {type(s).__name__} for an m={m} task "
                             f"space (the task map returns {m} coordinates)")
        if s.batch() not in (1, b):
            raise ValueError(f"obstacles[{i}]: {s.batch()} per-query shapes for {b} queries")
    if mode == "points":
        if probe.shape[1] != 1:
            raise ValueError("task: points mode maps task samples onto the manifold with the "
                             "task point; give a task map (S, D) -> (S, m)")
        points, mask, samples = shape_points(model, fn, shapes, b, settings, start.dtype,
                                             start.device)
        if not bool(mask.any(-1).all()):
            raise ValueError("obstacles: no sample of a query's shapes could be mapped onto the "
                             "learnt manifold (the shapes lie outside the skill's reach)")
        return ObstacleProblem("points", points, mask, samples, shapes, fn, settings)
    return ObstacleProblem("fk", None, None, None, shapes, fn, settings)


def apply(problem: ObstacleProblem, model, result, ell: float, limits=None):
    """Bend the unconstrained paths of ``result`` around the obstacles (Algorithm 2).

    Args:
        problem: from :func:`prepare`; model: the TangentSpaceModel; result: the unconstrained
            GeodesicResult; ell: the model's ℓ; limits: the model's joint limits in the
            path's dtype, or None.

    Returns:
        The fields of a :class:`~.geodesic.ConstrainedGeodesicResult` that Algorithm 2 sets: the
        constrained ``path`` and its ``length``, ``manifold_error``, ``support_distance``,
        ``extrapolation``, ``at_limit``, and ``unconstrained`` (B, T, D), ``clear`` (B,) bool,
        ``min_clearance`` (B,), ``endpoint_inside`` (B,) bool, ``obstacle_iterations`` (B,),
        ``obstacle_points`` (B, M, D) or None, ``obstacle_mask``.
    """
    settings = problem.settings
    path0 = result.path
    b, t, dim = path0.shape
    fld = TangentField(model, path0.dtype, path0.device)
    delta = path0[:, 1:] - path0[:, :-1]
    if settings.length == "spacing":
        unit = row_dot(delta, delta).sqrt().mean(-1)
        unit = torch.where(unit > 0, unit, torch.full_like(unit, ell))
    else:
        unit = torch.full((b,), float(settings.length or ell), dtype=path0.dtype,
                          device=path0.device)
    all_idx = torch.arange(b, device=path0.device)
    if problem.mode == "points":
        term = _PointObstacles(problem.points, problem.mask, unit, settings.beta)
        ends = torch.stack([path0[:, 0], path0[:, -1]], 1)
        endpoint_inside = (term.distances(ends, all_idx)[1].amin(-1) < unit[:, None]).any(-1)
    else:
        term = _FKObstacles(problem.shapes, problem.task, settings.margin, settings.beta)
        ends = torch.stack([path0[:, 0], path0[:, -1]], 1)
        endpoint_inside = (term.signed(ends, all_idx) < 0).any(-1)
    with torch.no_grad():
        if t > 2:
            path, clear, _, iters = avoid(fld, path0, term, unit, settings, limits)
        else:
            path, iters = path0.clone(), torch.zeros(b, dtype=torch.long, device=path0.device)
            clear = torch.ones(b, dtype=torch.bool, device=path0.device)
        inner = _checked(path)
        if problem.mode == "points":
            min_clear = term.distances(inner, all_idx)[1].amin((-1, -2))
        else:
            min_clear = term.signed(inner, all_idx).amin(-1)
        clear = clear & ~endpoint_inside
        error = manifold_error(fld, path, limits)
        support = support_distance(model, path, ell)
    if bool(endpoint_inside.any()):
        warnings.warn(f"obstacles: {int(endpoint_inside.sum())} of {b} queries start or end "
                      f"inside an obstacle; their fixed endpoints cannot be cleared (see "
                      f"result.endpoint_inside)", stacklevel=3)
    return dict(path=path, length=path_length(path), manifold_error=error,
                support_distance=support,
                extrapolation=support > result.settings.support_radius,
                at_limit=path_at_limit(limits, path),
                unconstrained=path0, clear=clear, min_clearance=min_clear,
                endpoint_inside=endpoint_inside, obstacle_iterations=iters,
                obstacle_points=problem.points, obstacle_mask=problem.mask)


__all__ = ["Box", "ManifoldIKResult", "ObstacleProblem", "ObstacleSettings", "Sphere", "apply",
           "avoid", "link_points", "manifold_ik", "prepare", "shape_points", "task_jacobian"]
