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

**The clearance** is a distance the caller gives (``clearance=`` of :func:`torchmanifold.geodesic`,
or :attr:`ObstacleSettings.clearance`), independent of the number of waypoints: in points mode a
state-space distance r (default: the training states' mean nearest-neighbour distance,
``model.mean_nearest_distance``, stored with the model); in fk mode the task-space margin. The
repulsion reaches βr (it fades to 0 at its range, so clearing needs the range beyond the
clearance). It is checked on the **continuous path** (:mod:`.clearance`): every segment's exact
distance to every obstacle point; in fk mode the link capsules of every pose sampled along every
segment. A query stops when the whole path is clear (the paper's 𝒪 = ∅) or when no waypoint
moves by more than tol × the mean segment length.

5. **smooth detours** (:mod:`.detours`): the cleared path is then smoothed on the manifold with
   the clearance as a constraint (err_length plus a discrete acceleration and, where the call
   has a task map, the task point's turn; a one-sided penalty and steps accepted only while the
   path stays clear), which removes the kinks the spring system leaves; ``smooth_iter=0``
   skips it.
6. **the side choice** (:mod:`.free_graph`): a query that is still not clear (Algorithm 2 went
   round the side where, in fk mode, a link sweeps through the sphere) is planned again from
   the shortest path over the training states whose robot is clear, taken onto the manifold
   and relaxed by steps 1–5; the better result is kept (clear over not clear, else the larger
   clearance); ``free_graph=False`` skips it.

Two kinds of obstacles (``obstacle_mode``):

- ``"points"`` (the paper's): obstacle points O in state space, (M, D) for all queries or
  (B, M, D) per query. Task-space shapes (:class:`Sphere`, :class:`Box`, :mod:`.shapes`)
  become such points by sampling the solid (its surface and interior) and mapping every sample
  onto the manifold with :func:`manifold_ik` (:mod:`.ik`: Gauss–Newton on ||task(q) − x||² over
  tangent moves from the nearest training state, kept on the manifold) — the "no-go patch" M ∩ O.
  With shapes the path is clear only when, besides, the task point of the continuous path stays
  outside every shape (the samples alone leave gaps between them).
- ``"fk"`` (beyond the paper): the shapes' signed distance to the robot through forward
  kinematics — for a Skill of a shipped robot the capsules along all its links
  (``link_points="all"``, :mod:`.links`), else the task map's points. The obstacle term is the
  Gauss–Newton move, restricted to the tangent space, that brings the violation
  v(q) = Σ_p max(0, β margin − sd_p(q)) to zero (its gradient by autograd), capped at ℓ per step.

Endpoints inside an obstacle (points: within r of an obstacle point; fk: a robot point closer
than the margin to a shape) are **flagged, not rejected** (``endpoint_inside``): in a batch the other queries are still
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
from .clearance import FKTerm, PointTerm, Terms, is_clear, required_of, term_list
from .detours import smooth_detours
from .frames import TangentField, tangent_frames
from .free_graph import free_graph_paths
from .ik import (ManifoldIKResult, _task_points, link_points,  # noqa: F401  (re-exported)
                 manifold_ik, task_jacobian)
from .links import LinkChain, link_chain, task_dims
from .shapes import Box, Sphere, _as_shapes  # noqa: F401  (re-exported)
from .steps import bounded_manifold_step, manifold_error, path_at_limit, support_distance
from .trajectory import path_length

MODES = ("points", "fk")
LINK_POINTS = ("auto", "all", "tip")


# ---------------------------------------------------------------------------- settings / result
@dataclass(frozen=True)
class ObstacleSettings:
    """Settings of the constrained geodesic (Algorithm 2 and the smoothing after it).

    Attributes:
        beta: β > 1: the obstacle term acts within βr of an obstacle point (points mode) or
            within β × margin of a shape (fk mode), and a path is clear at r (margin) — the
            term fades to 0 at its range, so clearing needs the range beyond the clearance.
        step: γ, the step along the projected mean force, in (0, 1].
        max_iter: Algorithm 2 iterations at most.
        smoothing: w >= 0, Algorithm 2's curvature-smoothing step (0: none).
        tol: a query stops when no waypoint moves by more than tol × its mean segment length.
        clearance: points mode: the clearance r (state units) the continuous path keeps from
            every obstacle point; None: the ``clearance`` argument of the call, else the
            model's ``mean_nearest_distance`` (the training states' mean nearest-neighbour
            distance). Independent of the number of waypoints.
        length: deprecated: a number is taken as ``clearance`` (with a DeprecationWarning);
            ``"spacing"`` gives the old behaviour, each query's unconstrained mean segment
            length as r (a clearance that shrinks as T grows).
        rest_length: L of the springs: None, each path's current mean segment length (the springs
            then keep the waypoints evenly spaced without pulling the path back through the
            obstacle); a number: a fixed L (the paper uses ℓ).
        margin: fk mode: the clearance (task units) the robot keeps from every shape (also the
            ``clearance`` argument of the call in fk mode).
        retraction_steps: Gauss–Newton steps on err_M after each update.
        sideways: keep only the obstacle term's part across the path (within the tangent
            space). Its part along the path only bunches the waypoints up on either side of an
            obstacle — one long segment across it — against the springs; the paper keeps it.
        one_side: with ``sideways``, flip the pushes that point against the sum of a query's
            pushes, so that the whole path goes round the obstacle on one side.
        num_samples: task-space shapes in points mode: samples per shape (its surface and
            interior) mapped onto the manifold.
        seed: seed of those samples.
        smooth_iter: iterations of the detour smoothing (:mod:`.detours`) at most; 0: none.
        smooth_acceleration: w, the weight of the discrete acceleration against err_length.
        smooth_penalty: μ, the weight of the clearance penalty.
        smooth_buffer: η, the penalty starts at (1 + η) × the clearance.
        smooth_task_turn: w_x, the weight of the task-space turn (:mod:`.detours`) where the
            call has a task map (``task=``: the skill's task point); 0: joint space only.
        resolution: fk mode: a robot point moves at most resolution / 2 between two poses
            checked along a segment (task units); None: max(margin, 1e-3) / 2.
        free_graph: a query whose detour does not come clear is planned again from the
            shortest path over the free training states (:mod:`.free_graph`), relaxed by
            Algorithm 2 and the smoothing; the better of the two is kept.
        graph_neighbours: k of that graph (and of the start's and goal's links into it).
    """

    beta: float = 2.0
    step: float = 0.5
    max_iter: int = 300
    smoothing: float = 0.3
    tol: float = 1e-6
    clearance: float | None = None
    length: float | str | None = None
    rest_length: float | None = None
    margin: float = 0.01
    retraction_steps: int = 1
    sideways: bool = True
    one_side: bool = True
    num_samples: int = 200
    seed: int = 0
    smooth_iter: int = 100
    smooth_acceleration: float = 0.05
    smooth_penalty: float = 100.0
    smooth_buffer: float = 0.05
    smooth_task_turn: float = 0.05
    resolution: float | None = None
    free_graph: bool = True
    graph_neighbours: int = 6

    def __post_init__(self):
        if not (isinstance(self.beta, (int, float)) and self.beta > 1 and math.isfinite(self.beta)):
            raise ValueError(f"beta: expected a number > 1 (the obstacle range is βr, β ∈ (1, ∞)), "
                             f"got {self.beta!r}")
        if not (isinstance(self.step, (int, float)) and 0 < self.step <= 1):
            raise ValueError(f"step: expected 0 < step <= 1, got {self.step!r}")
        if not isinstance(self.free_graph, bool):
            raise ValueError(f"free_graph: expected a bool, got {self.free_graph!r}")
        k = self.graph_neighbours
        if not (isinstance(k, int) and not isinstance(k, bool) and k >= 1):
            raise ValueError(f"graph_neighbours: expected a positive integer, got "
                             f"{self.graph_neighbours!r}")
        for name in ("max_iter", "retraction_steps", "num_samples", "seed", "smooth_iter"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
        if self.num_samples < 1:
            raise ValueError(f"num_samples: expected a positive integer, got {self.num_samples!r}")
        if not (isinstance(self.smoothing, (int, float)) and 0 <= self.smoothing <= 1):
            raise ValueError(f"smoothing: expected 0 <= smoothing <= 1, got {self.smoothing!r}")
        if not (isinstance(self.tol, (int, float)) and self.tol > 0):
            raise ValueError(f"tol: expected a positive number, got {self.tol!r}")
        for name in ("clearance", "resolution"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and value > 0
                                          and math.isfinite(value)):
                raise ValueError(f"{name}: expected None or a positive number, got {value!r}")
        if self.length is not None and self.length != "spacing" and not (
                isinstance(self.length, (int, float)) and self.length > 0
                and math.isfinite(self.length)):
            raise ValueError(f"length: expected None, 'spacing' or a positive number, "
                             f"got {self.length!r}")
        if self.rest_length is not None and not (isinstance(self.rest_length, (int, float))
                                                 and self.rest_length > 0):
            raise ValueError(f"rest_length: expected None or a positive number, "
                             f"got {self.rest_length!r}")
        for name in ("margin", "smooth_acceleration", "smooth_penalty", "smooth_buffer",
                     "smooth_task_turn"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name}: expected a non-negative number, got {value!r}")
        if self.smooth_iter > 0 and self.smooth_penalty <= 0:
            raise ValueError("smooth_penalty: expected a positive number when smooth_iter > 0")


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


# ---------------------------------------------------------------------------- Algorithm 2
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


def finite_moves(move: torch.Tensor) -> torch.Tensor:
    """(…, D) moves with the non-finite ones set to 0: a guard, so that a waypoint whose step
    is not finite skips it instead of poisoning the path (the err_M step along a face of several
    held joints, which once gave NaN, now drops the tangent columns that became dependent,
    ``steps.py``; tests/planning/test_steps_faces.py)."""
    return torch.where(torch.isfinite(move).all(-1, keepdim=True), move, torch.zeros_like(move))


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


def avoid(field: TangentField, path: torch.Tensor, term, ell: torch.Tensor,
          settings: ObstacleSettings, limits=None, inside: torch.Tensor | None = None):
    """Algorithm 2 from initial paths; endpoints stay fixed; batched over queries.

    Args:
        field: the model's tangent field; path: (B, T, D) initial (unconstrained) paths, T >= 3.
        term: the obstacle term (:mod:`.clearance`); ell: (B,) the cap of fk mode's moves.
        limits: optional :class:`~torchmanifold.manifold.limits.JointLimits` (the path inside
            them): the force and smoothing moves are box steps, and the err_M step holds the
            coordinates on a bound (:func:`.geodesic.face_frames`), so no waypoint leaves them.
        inside: optional (B,) bool, the query's start or goal lies in an obstacle: it stops
            once the path between its second and last-but-one waypoints is clear.

    Returns:
        ((B, T, D) paths, (B,) bool clear (the continuous path, :func:`.clearance.is_clear`;
        in fk mode with the smoothing after it, the waypoints' poses), (B,) bool converged
        (stopped by tol), (B,) iterations).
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
        now_clear = is_clear(term, work, batch.idx, poses=settings.smooth_iter == 0)
        if inside is not None and work.shape[1] > 3 and bool(inside[batch.idx].any()):
            core = is_clear(term, work[:, 1:-1], batch.idx, poses=settings.smooth_iter == 0)
            now_clear = torch.where(inside[batch.idx], core, now_clear)
        clear[batch.idx] = now_clear
        if it == settings.max_iter or bool(now_clear.all()):
            break
        if bool(now_clear.any()):        # clear queries leave the batch (the paper's 𝒪 = ∅)
            (work,) = batch.leave(now_clear, work)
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
            fix = finite_moves(bounded_manifold_step(field, limits, work,
                                                     tangent_frames(field, work[:, 1:-1])))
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
        task: the robot-points map of fk mode (a :class:`~.links.LinkChain` for all links), or
            the task point map of points mode's shapes, or None.
        settings: :class:`ObstacleSettings`.
        clearance: the clearance asked for: r (state units, points) or the margin (task units,
            fk); None for the deprecated ``length="spacing"`` (per query, the path's spacing).
        task_point: the call's task map (S, D) -> (S, m) (or (S, P, m)) — a Skill's task
            point — whose turns the detour smoothing keeps small, or None.
    """

    mode: str
    points: torch.Tensor | None
    mask: torch.Tensor | None
    task_samples: torch.Tensor | None
    shapes: list | None
    task: Callable | None
    settings: ObstacleSettings
    clearance: float | None = None
    task_point: Callable | None = None


def _task_of(task):
    if task is None:
        return None
    if hasattr(task, "task") and callable(task.task):     # a Skill
        return task.task
    if callable(task):
        return task
    raise ValueError(f"task: expected a Skill or a callable (S, D) -> (S, m) or (S, P, m), "
                     f"got {type(task).__name__}")


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            value > 0 and math.isfinite(value)):
        raise ValueError(f"{name}: expected a positive number, got {value!r}")
    return float(value)


def _points_clearance(model, settings: ObstacleSettings, clearance) -> float | None:
    """r of points mode: the argument, the settings', the deprecated ``length``, the model's."""
    if clearance is not None:
        return _positive("clearance", clearance)
    if settings.clearance is not None:
        return float(settings.clearance)
    if settings.length is not None:
        warnings.warn("ObstacleSettings.length is deprecated: give the clearance (clearance= "
                      "or ObstacleSettings.clearance) as a state-space distance", DeprecationWarning,
                      stacklevel=4)
        return None if settings.length == "spacing" else float(settings.length)
    r = model.mean_nearest_distance
    if not (math.isfinite(r) and r > 0):
        raise ValueError("clearance: the model records no nearest-neighbour distance; pass "
                         "clearance=r")
    return r


def _robot_map(task, fn, mode: str, link_points, link_radius, start: torch.Tensor, model):
    """fk mode's robot map: every link of a Skill's robot (``"all"``/``"auto"``), its task
    point (``"tip"``), the named links, or the task map given."""
    if mode != "fk":
        return fn
    is_skill = hasattr(task, "task") and hasattr(task, "robot")
    if isinstance(link_points, str):
        if link_points not in LINK_POINTS:
            raise ValueError(f"link_points: expected one of {LINK_POINTS} or a list of link "
                             f"names, got {link_points!r}")
        if link_points == "tip":
            return fn
        probe = model.anchors[:3].to(start)
        chain = link_chain(task, probe, link_radius) if is_skill else None
        if chain is None and link_points == "all":
            raise ValueError("link_points: 'all' needs task=<a Skill whose task point is its "
                             "robot's tip position>; give a robot-points map as task instead")
        return fn if chain is None else chain
    if not is_skill:
        raise ValueError("link_points: named links need task=<a Skill> (its robot)")
    dims = task_dims(task, model.anchors[:3].to(start))
    if dims is None:
        raise ValueError("link_points: the skill's task point is not its robot's tip position")
    return LinkChain(task.robot, list(link_points), dims, link_radius)


def prepare(model, obstacles, start: torch.Tensor, *, mode: str | None = None, task=None,
            settings: ObstacleSettings | None = None, clearance: float | None = None,
            link_points="auto", link_radius=0.0) -> ObstacleProblem:
    """Check the ``obstacles`` of a geodesic call early, before anything is planned.

    Args:
        model: the TangentSpaceModel; start: (B, D) checked start states (dtype, device, B).
        obstacles: (M, D) or (B, M, D) state-space points; or a :class:`Sphere` / :class:`Box`
            or a list of them (task space, m-dimensional; per-query shapes have (B, m) centres).
        mode: ``"points"`` or ``"fk"``; default ``"points"`` for point tensors and ``"fk"`` for
            shapes.
        task: for shapes: a Skill or a map (S, D) -> (S, m) (the task point) or (S, P, m)
            (several robot points, fk mode; e.g. :func:`link_points`).
        clearance: points mode: r in state units (default ``settings.clearance``, else the
            model's ``mean_nearest_distance``); fk mode: the margin in task units (default
            ``settings.margin``).
        link_points: fk mode with a Skill: ``"auto"`` (default: capsules along all links of the
            skill's robot when its task point is the tip position — the shipped arm3 and KUKA
            skills — else the task point), ``"all"`` (those capsules, or an error), ``"tip"``
            (the task point only) or a list of link names (a chain, base to tip).
        link_radius: the links' capsule radius (task units): a number or one per link.

    Raises:
        ValueError: naming ``obstacles``, ``obstacle_mode``, ``task``, ``clearance``,
            ``link_points``, ``link_radius`` or the setting at fault.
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
        return ObstacleProblem("points", pts, mask, None, None, fn, settings,
                               _points_clearance(model, settings, clearance), fn)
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
        r = _points_clearance(model, settings, clearance)
        points, mask, samples = shape_points(model, fn, shapes, b, settings, start.dtype,
                                             start.device)
        if not bool(mask.any(-1).all()):
            raise ValueError("obstacles: no sample of a query's shapes could be mapped onto the "
                             "learnt manifold (the shapes lie outside the skill's reach)")
        return ObstacleProblem("points", points, mask, samples, shapes, fn, settings, r, fn)
    margin = settings.margin if clearance is None else _positive("clearance", clearance)
    robot = _robot_map(task, fn, mode, link_points, link_radius, start, model)
    return ObstacleProblem("fk", None, None, None, shapes, robot, settings, float(margin), fn)


def _terms(problem: ObstacleProblem, path0: torch.Tensor, ell: float):
    """The obstacle term(s) of a problem, the per-query clearance r (B,) and the cap of fk
    mode's moves (B,)."""
    settings = problem.settings
    b = path0.shape[0]
    like = dict(dtype=path0.dtype, device=path0.device)
    if problem.mode == "points":
        if problem.clearance is None:            # deprecated length="spacing"
            delta = path0[:, 1:] - path0[:, :-1]
            r = row_dot(delta, delta).sqrt().mean(-1)
            r = torch.where(r > 0, r, torch.full_like(r, ell))
        else:
            r = torch.full((b,), problem.clearance, **like)
        term = PointTerm(problem.points, problem.mask, r, settings.beta)
        if problem.shapes is not None:           # the task point outside the shapes, too
            task = FKTerm(problem.shapes, problem.task, 0.0, settings.beta, settings.margin or 1e-2)
            task.set_resolution(path0, settings.resolution or max(settings.margin, 1e-3) / 2)
            term = Terms([term, task])
        return term, r, r
    margin = problem.clearance
    term = FKTerm(problem.shapes, problem.task, margin, settings.beta, max(margin, 1e-3))
    term.set_resolution(path0, settings.resolution or max(margin, 1e-3) / 2)
    return term, torch.full((b,), margin, **like), torch.full((b,), ell, **like)


def apply(problem: ObstacleProblem, model, result, ell: float, limits=None):
    """Bend the unconstrained paths of ``result`` around the obstacles (Algorithm 2), then
    smooth the detours subject to the clearance (:mod:`.detours`).

    Args:
        problem: from :func:`prepare`; model: the TangentSpaceModel; result: the unconstrained
            GeodesicResult; ell: the model's ℓ; limits: the model's joint limits in the
            path's dtype, or None.

    Returns:
        The fields of a :class:`~.geodesic.ConstrainedGeodesicResult` that Algorithm 2 sets: the
        constrained ``path`` and its ``length``, ``manifold_error``, ``support_distance``,
        ``extrapolation``, ``at_limit``, and ``unconstrained`` (B, T, D), ``clear`` (B,) bool,
        ``min_clearance`` (B,), ``clearance`` (B,), ``task_clearance`` (B,) or None,
        ``endpoint_inside`` (B,) bool, ``obstacle_iterations`` (B,), ``smooth_iterations``
        (B,), ``free_graph`` (B,) bool (the path kept came from the free graph),
        ``obstacle_points`` (B, M, D) or None, ``obstacle_mask``.
    """
    settings = problem.settings
    path0 = result.path
    b, t, dim = path0.shape
    fld = TangentField(model, path0.dtype, path0.device)
    all_idx = torch.arange(b, device=path0.device)
    with torch.no_grad():
        term, required, cap = _terms(problem, path0, ell)
        ends = torch.stack([path0[:, 0], path0[:, -1]], 1)
        endpoint_inside = torch.zeros(b, dtype=torch.bool, device=path0.device)
        for tm_ in term_list(term):
            req = required_of(tm_, all_idx, path0)
            endpoint_inside |= (tm_.state_clearance(ends, all_idx) < req[:, None]).any(-1)
        smooth_iters = torch.zeros(b, dtype=torch.long, device=path0.device)
        via_graph = torch.zeros(b, dtype=torch.bool, device=path0.device)
        if t > 2:
            path, clear, _, iters = avoid(fld, path0, term, cap, settings, limits,
                                          endpoint_inside)
            moved = (iters > 0) | ~is_clear(term, path, all_idx)
            if settings.smooth_iter > 0 and t > 3 and bool(moved.any()):
                sel = moved.nonzero().squeeze(-1)
                path[sel], smooth_iters[sel] = _smooth(fld, problem, _subset(term, sel),
                                                       path[sel], path0[sel], limits)
            clear = is_clear(term, path, all_idx)
            retry = ~clear & ~endpoint_inside
            if settings.free_graph and t > 3 and bool(retry.any()):
                sel = retry.nonzero().squeeze(-1)
                better, cand, c_iters, c_smooth = _free_graph_detours(
                    model, fld, problem, term, sel, path, path0, cap, limits)
                take = sel[better]
                path[take], iters[take], smooth_iters[take] = cand, c_iters, c_smooth
                via_graph[take] = True
                clear = is_clear(term, path, all_idx)
        else:
            path, iters = path0.clone(), torch.zeros(b, dtype=torch.long, device=path0.device)
            clear = is_clear(term, path, all_idx)
        terms = term_list(term)
        min_clear = terms[0].path_clearance(path, all_idx)
        task_clear = terms[1].path_clearance(path, all_idx) if len(terms) > 1 else None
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
                unconstrained=path0, clear=clear, min_clearance=min_clear, clearance=required,
                task_clearance=task_clear, endpoint_inside=endpoint_inside,
                obstacle_iterations=iters, smooth_iterations=smooth_iters, free_graph=via_graph,
                obstacle_points=problem.points, obstacle_mask=problem.mask)


def _smooth(fld, problem: ObstacleProblem, term, path, path0, limits):
    """The detour smoothing of :mod:`.detours` with the problem's settings: ((b, T, D), (b,))."""
    st = problem.settings
    return smooth_detours(fld, path, term, path_length(path0),
                          acceleration=st.smooth_acceleration, penalty=st.smooth_penalty,
                          buffer=st.smooth_buffer, max_iter=st.smooth_iter, limits=limits,
                          retraction_steps=st.retraction_steps, task=problem.task_point,
                          task_turn=st.smooth_task_turn)


def _margin(term, path: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(b,) the smallest continuous clearance less its requirement over every term."""
    return torch.stack([t.path_clearance(path, idx) - required_of(t, idx, path)
                        for t in term_list(term)]).amin(0)


def _free_graph_detours(model, fld, problem: ObstacleProblem, term, sel, path, path0, cap,
                        limits, projection_steps: int = 5):
    """Re-plan queries sel from the free graph (:mod:`.free_graph`): the shortest free path,
    err_M steps onto the manifold, Algorithm 2, the smoothing.

    Returns:
        ((s,) bool: the new path is better than path[sel] — clear where it was not, or a larger
        clearance; (s', T, D) those paths, (s',) their Algorithm 2 and (s',) smoothing
        iterations), s' = better.sum().
    """
    st = problem.settings
    t = path.shape[1]
    local = torch.arange(len(sel), device=path.device)
    sub = _subset(term, sel)
    init, found = free_graph_paths(model, sub, path0[sel, 0], path0[sel, -1], local, t,
                                   factor=1.0 + st.smooth_buffer, neighbours=st.graph_neighbours,
                                   limits=limits)
    for _ in range(projection_steps):         # the chords between anchors onto the manifold
        fix = finite_moves(bounded_manifold_step(fld, limits, init,
                                                 tangent_frames(fld, init[:, 1:-1])))
        if limits is not None:
            fix = limits.move(init[:, 1:-1], fix)
        init = torch.cat([init[:, :1], init[:, 1:-1] + fix, init[:, -1:]], 1)
    cand, _, _, iters = avoid(fld, init, sub, cap[sel], st, limits)
    smooth = torch.zeros_like(iters)
    if st.smooth_iter > 0:
        cand, smooth = _smooth(fld, problem, sub, cand, path0[sel], limits)
    new_clear = is_clear(sub, cand, local)
    old_clear = is_clear(sub, path[sel], local)
    better = found & ((new_clear & ~old_clear) | (~old_clear & ~new_clear
                                                  & (_margin(sub, cand, local)
                                                     > _margin(sub, path[sel], local))))
    return better, cand[better], iters[better], smooth[better]


def path_clearance(model, path: torch.Tensor, obstacles, *, mode: str | None = None, task=None,
                   settings: ObstacleSettings | None = None, clearance: float | None = None,
                   link_points="auto", link_radius=0.0, problem: ObstacleProblem | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Check given paths against obstacles on the continuous path (as ``res.clear`` does).

    Args:
        model: the TangentSpaceModel; path: (B, T, D) paths (T >= 1; a single state is a path
            of one pose); obstacles, mode, task, settings, clearance, link_points, link_radius:
            as for :func:`torchmanifold.geodesic`; problem: an already prepared
            :class:`ObstacleProblem` (then the others are not used).

    Returns:
        ((B,) bool clear, (B,) the smallest clearance over the path (points: state units; fk:
        task units), (B,) the clearance asked for).
    """
    if path.dim() != 3:
        raise ValueError(f"path: expected (B, T, D) paths, got shape {tuple(path.shape)}")
    if path.shape[1] == 1:
        path = path.expand(-1, 2, -1)
    if problem is None:
        problem = prepare(model, obstacles, path[:, 0], mode=mode, task=task, settings=settings,
                          clearance=clearance, link_points=link_points, link_radius=link_radius)
    ell = model.mean_edge_length
    idx = torch.arange(path.shape[0], device=path.device)
    with torch.no_grad():
        term, required, _ = _terms(problem, path, ell if math.isfinite(ell) else 1.0)
        clear = is_clear(term, path, idx)
        return clear, term_list(term)[0].path_clearance(path, idx), required


def _subset(term, sel: torch.Tensor):
    """The term restricted to the queries sel (their per-query tensors; shapes index by the
    queries' original numbers, so per-query shapes are taken at sel)."""
    if isinstance(term, Terms):
        return Terms([_subset(t, sel) for t in term.terms])
    if isinstance(term, PointTerm):
        out = PointTerm(term.points[sel], term.mask[sel], term.required[sel], 1.0 + 1e-9)
        out.radius, out.scale = term.radius[sel], term.scale[sel]
        return out
    return _SelectedFK(term, sel)


class _SelectedFK:
    """An FKTerm seen through a subset of its queries (idx of the subset -> the original)."""

    def __init__(self, term: FKTerm, sel: torch.Tensor):
        self._term, self._sel = term, sel
        self.kind, self.margin = term.kind, term.margin

    @property
    def required(self):
        return None

    def __getattr__(self, name):
        fn = getattr(self._term, name)
        if name in ("signed", "state_clearance", "path_clearance", "rows", "force"):
            def call(x, idx, *args):
                return fn(x, self._sel[idx], *args)
            return call
        return fn


__all__ = ["Box", "LinkChain", "ManifoldIKResult", "ObstacleProblem", "ObstacleSettings",
           "Sphere", "apply", "avoid", "link_points", "manifold_ik", "path_clearance", "prepare",
           "shape_points",
           "task_jacobian"]
