"""The obstacles of one plan, checked against the model and the queries: :func:`prepare` turns
an :class:`~.spec.Obstacles` into an :class:`ObstacleProblem` (state-space points per query,
or the shapes with the robot map of fk mode, and the clearance in numbers), and :func:`terms`
into the obstacle terms of :mod:`.clearance` that Algorithm 2 and the checks use."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

from ..ik import _task_points, manifold_ik
from .clearance import FKTerm, PointTerm, Terms
from .links import LinkChain, link_chain, task_dims
from .settings import ObstacleSettings
from .spec import Obstacles


@dataclass
class ObstacleProblem:
    """Checked obstacles of one :func:`torchmanifold.geodesic` call (see :func:`prepare`).

    Attributes:
        mode: ``"points"`` or ``"fk"``.
        points: (B, M, D) state-space obstacle points (points mode), else None.
        mask: (B, M) bool, the points in use (task samples the manifold IK could not map are
            dropped).
        task_samples: (B, M, m) the task-space samples the points were mapped from, or None.
        shapes: the task-space shapes (a list), or None.
        task: the robot-points map of fk mode (a :class:`~.links.LinkChain` for all links), or
            the task point map of points mode's shapes, or None.
        settings: :class:`~.settings.ObstacleSettings`.
        clearance: the clearance asked for: r (state units, points) or the margin (task units,
            fk).
        task_point: the spec's task map (S, D) -> (S, m) (or (S, P, m)) — a Skill's task
            point — whose turns the detour smoothing keeps small, or None.
    """

    mode: str
    points: torch.Tensor | None
    mask: torch.Tensor | None
    task_samples: torch.Tensor | None
    shapes: list | None
    task: Callable | None
    settings: ObstacleSettings
    clearance: float
    task_point: Callable | None = None


def shape_points(model, task: Callable, shapes: list, batch: int, settings: ObstacleSettings,
                 dtype, device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Task-space shapes as state-space obstacle points on the manifold (points mode): every
    shape's solid sampled (``settings.num_samples`` per shape, seeded by ``settings.seed``) and
    each sample mapped onto the manifold with :func:`~torchmanifold.planning.ik.manifold_ik`.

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
    tol = 1e-4 * max(1.0, float(x.abs().max()))
    sol = manifold_ik(model, task, x.reshape(-1, m), tol=tol)
    mapped = sol.residual <= 1e3 * tol          # a sample near the manifold's reach counts
    return sol.q.reshape(b, m_pts, -1), mapped.reshape(b, m_pts), x


def _points_clearance(model, obstacles: Obstacles) -> float:
    """r of points mode: the spec's, else the model's mean nearest-neighbour distance."""
    if obstacles.clearance is not None:
        return float(obstacles.clearance)
    r = model.mean_nearest_distance
    if not (math.isfinite(r) and r > 0):
        raise ValueError("clearance: the model records no nearest-neighbour distance; pass "
                         "tm.Obstacles(..., clearance=r)")
    return r


def _robot_map(obstacles: Obstacles, fn: Callable, start: torch.Tensor, model):
    """fk mode's robot map: every link of a Skill's robot (``"all"``/``"auto"``), its task
    point (``"tip"``), the named links, or the task map given."""
    task, links, radius = obstacles.task, obstacles.links, obstacles.link_radius
    is_skill = hasattr(task, "task") and hasattr(task, "robot")
    probe = model.anchors[:3].to(start)
    if isinstance(links, str):
        if links == "tip":
            return fn
        chain = link_chain(task, probe, radius) if is_skill else None
        if chain is None and links == "all":
            raise ValueError("links: 'all' needs task=<a Skill whose task point is its "
                             "robot's tip position>; give a robot-points map as task instead")
        return fn if chain is None else chain
    if not is_skill:
        raise ValueError("links: named links need task=<a Skill> (its robot)")
    dims = task_dims(task, probe)
    if dims is None:
        raise ValueError("links: the skill's task point is not its robot's tip position")
    return LinkChain(task.robot, list(links), dims, radius)


def _state_points(obstacles: Obstacles, start: torch.Tensor) -> torch.Tensor:
    """(B, M, D) the spec's points in the queries' dtype and device."""
    b, dim = start.shape
    pts = obstacles.points
    pts = pts[None] if pts.dim() == 2 else pts
    if pts.shape[-1] != dim or pts.shape[0] not in (1, b):
        raise ValueError(f"points: expected shape (M, {dim}) or ({b}, M, {dim}) — points in "
                         f"the D={dim} state space, the same for all queries or one set per "
                         f"query — got {tuple(obstacles.points.shape)}")
    return pts.to(dtype=start.dtype, device=start.device).expand(b, -1, -1)


def prepare(model, obstacles: Obstacles, start: torch.Tensor) -> ObstacleProblem:
    """Check ``obstacles`` against the model and the queries, before anything is planned.

    Args:
        model: the TangentSpaceModel; obstacles: :class:`~.spec.Obstacles`; start: (B, D)
            checked start states (their dtype, device and B).

    Raises:
        ValueError: naming ``points``, ``shapes[i]``, ``task``, ``clearance``, ``links`` or
            ``link_radius``: a wrong state or task dimension, per-query obstacles for another
            batch size, shapes outside the skill's reach (points mode).
    """
    b = start.shape[0]
    settings = obstacles.settings
    fn = obstacles.task_map
    if obstacles.points is not None:
        pts = _state_points(obstacles, start)
        mask = torch.ones(pts.shape[:2], dtype=torch.bool, device=start.device)
        return ObstacleProblem("points", pts, mask, None, None, fn, settings,
                               _points_clearance(model, obstacles), fn)
    shapes = list(obstacles.shapes)
    with torch.no_grad():
        probe = _task_points(fn, start[:1])
    m = probe.shape[-1]
    for i, s in enumerate(shapes):
        if s.dim != m:
            raise ValueError(f"shapes[{i}]: a {s.dim}-D {type(s).__name__} for an m={m} task "
                             f"space (the task map returns {m} coordinates)")
        if s.batch() not in (1, b):
            raise ValueError(f"shapes[{i}]: {s.batch()} per-query shapes for {b} queries")
    if obstacles.kind == "points":
        if probe.shape[1] != 1:
            raise ValueError("task: points mode maps task samples onto the manifold with the "
                             "task point; give a task map (S, D) -> (S, m)")
        r = _points_clearance(model, obstacles)
        points, mask, samples = shape_points(model, fn, shapes, b, settings, start.dtype,
                                             start.device)
        if not bool(mask.any(-1).all()):
            raise ValueError("shapes: no sample of a query's shapes could be mapped onto the "
                             "learnt manifold (the shapes lie outside the skill's reach)")
        return ObstacleProblem("points", points, mask, samples, shapes, fn, settings, r, fn)
    margin = settings.margin if obstacles.clearance is None else float(obstacles.clearance)
    robot = _robot_map(obstacles, fn, start, model)
    return ObstacleProblem("fk", None, None, None, shapes, robot, settings, float(margin), fn)


def terms(problem: ObstacleProblem, path: torch.Tensor, ell: float):
    """The obstacle term(s) of a problem for (B, T, D) paths, the per-query clearance r (B,)
    and the cap of the obstacle moves (B,): r in points mode, ℓ in fk mode."""
    settings = problem.settings
    b = path.shape[0]
    like = dict(dtype=path.dtype, device=path.device)
    if problem.mode == "points":
        r = torch.full((b,), problem.clearance, **like)
        term = PointTerm(problem.points, problem.mask, r, settings.beta)
        if problem.shapes is not None:           # the task point outside the shapes, too
            task = FKTerm(problem.shapes, problem.task, 0.0, settings.beta, settings.margin or 1e-2)
            task.set_resolution(path, settings.resolution or max(settings.margin, 1e-3) / 2)
            term = Terms([term, task])
        return term, r, r
    margin = problem.clearance
    term = FKTerm(problem.shapes, problem.task, margin, settings.beta, max(margin, 1e-3))
    term.set_resolution(path, settings.resolution or max(margin, 1e-3) / 2)
    return term, torch.full((b,), margin, **like), torch.full((b,), ell, **like)


__all__ = ["ObstacleProblem", "prepare", "shape_points", "terms"]
