"""The obstacles of a plan as one object: :class:`Obstacles`, the one ``obstacles=`` argument of
:func:`torchmanifold.geodesic` and of :class:`~torchmanifold.ManifoldController`.

It holds what the obstacles are (state-space points, or task-space shapes with the task map that
sees them), how they are checked (``mode``), the clearance the path keeps, the robot's links in
fk mode and the solver's settings. Everything that can be checked without a model is checked at
construction; the state dimension, the batch size and the task dimension are checked when a
plan starts (:func:`.problem.prepare`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import torch

from ..._checks import FLOAT_DTYPES, check_finite
from .settings import ObstacleSettings
from .shapes import SHAPES, Box, Sphere

MODES = ("points", "fk")
LINKS = ("auto", "all", "tip")
SPELLING = "obstacles=tm.Obstacles(points=... | shapes=[...], mode=..., task=..., clearance=...)"


@dataclass(frozen=True, eq=False)
class Obstacles:
    """Obstacles for a geodesic plan (Algorithm 2, §IV-B), checked at construction.

    Give exactly one of ``points`` or ``shapes``::

        tm.Obstacles(points=o)                                  # (M, D) state-space points
        tm.Obstacles(shapes=[Sphere(c, r)], task=skill)         # fk mode: the robot's links
        tm.Obstacles(shapes=[Sphere(c, r)], task=skill, mode="points", clearance=0.1)

    Attributes:
        points: (M, D) state-space obstacle points for all queries or (B, M, D) one set per
            query; float32 or float64, finite (the paper's 𝒪).
        shapes: task-space :class:`~.shapes.Sphere` / :class:`~.shapes.Box` shapes (one or a
            sequence, kept as a tuple; per-query shapes have (B, m) centres).
        mode: ``"points"`` (the paper's: shapes are sampled and mapped onto the manifold by
            manifold IK, then avoided as points) or ``"fk"`` (the signed distance of the robot
            to the shapes through forward kinematics); None: ``"points"`` for points, ``"fk"``
            for shapes. fk mode needs shapes.
        task: the task map: a Skill, or a callable (S, D) -> (S, m) (the task point) or
            (S, P, m) (several robot points, fk mode). Required with shapes; with points it is
            optional, and the detour smoothing then keeps the task point's turns small.
        clearance: the distance the whole continuous path keeps from the obstacles, whatever
            the number of waypoints: points mode in state units (None: the model's
            ``mean_nearest_distance``, the training states' mean nearest-neighbour distance);
            fk mode in task units (None: ``settings.margin``).
        links: fk mode with ``task=`` a Skill: ``"auto"`` (capsules along all links of the
            skill's robot when its task point is the tip position — the shipped arm3 and KUKA
            skills — else the task point), ``"all"`` (those capsules, or an error), ``"tip"``
            (the task point only) or a sequence of link names (a chain, base to tip).
        link_radius: fk mode: the links' capsule radius (task units), a number >= 0 or one per
            link.
        settings: :class:`~.settings.ObstacleSettings` of the solver (β, γ, iterations,
            smoothing, the free-graph retry).

    Raises:
        ValueError: naming the field at fault (``points``, ``shapes``, ``mode``, ``task``,
            ``clearance``, ``links``, ``link_radius``, ``settings``).
    """

    points: torch.Tensor | None = None
    shapes: Sequence[Sphere | Box] | Sphere | Box | None = None
    mode: str | None = None
    task: Any = None
    clearance: float | None = None
    links: str | Sequence[str] = "auto"
    link_radius: float | Sequence[float] = 0.0
    settings: ObstacleSettings = field(default_factory=ObstacleSettings)

    def __post_init__(self):
        if (self.points is None) == (self.shapes is None):
            raise ValueError(f"points, shapes: give exactly one of them "
                             f"(tm.Obstacles(points=(M, D) tensor) or "
                             f"tm.Obstacles(shapes=[Sphere/Box, ...], task=skill))")
        if self.points is not None:
            _check_points(self.points)
        else:
            object.__setattr__(self, "shapes", _check_shapes(self.shapes))
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES} or None, got {self.mode!r}")
        if self.mode == "fk" and self.points is not None:
            raise ValueError("mode: 'fk' needs task-space shapes (shapes=[Sphere/Box, ...]), "
                             "got state-space points")
        _check_task(self.task, self.shapes is not None)
        if self.clearance is not None:
            c = self.clearance
            if isinstance(c, bool) or not isinstance(c, (int, float)) or not (
                    c > 0 and math.isfinite(c)):
                raise ValueError(f"clearance: expected a positive number or None, got {c!r}")
        object.__setattr__(self, "links", _check_links(self.links))
        object.__setattr__(self, "link_radius", _check_radius(self.link_radius))
        if self.kind != "fk" and (self.links != "auto" or self.link_radius != 0.0):
            raise ValueError("links, link_radius: only for fk mode (shapes with mode='fk')")
        if not isinstance(self.settings, ObstacleSettings):
            raise ValueError(f"settings: expected an ObstacleSettings, got "
                             f"{type(self.settings).__name__}")

    @property
    def kind(self) -> str:
        """The mode in use: ``mode``, else ``"points"`` for points and ``"fk"`` for shapes."""
        if self.mode is not None:
            return self.mode
        return "points" if self.points is not None else "fk"

    @property
    def task_map(self) -> Callable | None:
        """The task map as a callable (a Skill's ``task``), or None."""
        return _task_map(self.task)

    def replace(self, **changes) -> "Obstacles":
        """A copy with fields replaced (checked again)."""
        return replace(self, **changes)

    def select(self, idx: torch.Tensor) -> "Obstacles":
        """The obstacles of the queries idx: (B, M, D) points and per-query shapes are indexed,
        shared ones kept. idx: (b,) long."""
        if self.points is not None:
            pts = self.points
            if pts.dim() == 3 and pts.shape[0] > 1:
                pts = pts[idx.to(pts.device)]
            return replace(self, points=pts)
        out = []
        for sh in self.shapes:
            if sh.batch() == 1:
                out.append(sh)
                continue
            c, v = sh.tensors(torch.float64, None)
            i = idx.to(c.device)
            if isinstance(sh, Sphere):
                out.append(Sphere(c[i], v[i] if v.shape[0] > 1 else v[0]))
            else:
                out.append(Box(c[i] if c.shape[0] > 1 else c[0], v[i] if v.shape[0] > 1 else v[0]))
        return replace(self, shapes=tuple(out))

    @classmethod
    def of(cls, value, name: str = "obstacles") -> "Obstacles":
        """``value`` as Obstacles: Obstacles as they are, a tensor as ``Obstacles(points=...)``.

        Raises:
            TypeError: shapes (they need their task map: ``Obstacles(shapes=..., task=...)``)
                or anything else, showing the spelling.
        """
        if isinstance(value, Obstacles):
            return value
        if isinstance(value, torch.Tensor):
            return cls(points=value)
        if isinstance(value, SHAPES) or (isinstance(value, (list, tuple)) and value
                                         and all(isinstance(s, SHAPES) for s in value)):
            raise TypeError(f"{name}: task-space shapes need their task map: pass "
                            f"{name}=tm.Obstacles(shapes=[...], task=skill) (and mode=, "
                            f"clearance=, links=, link_radius=, settings= there)")
        raise TypeError(f"{name}: expected a tm.Obstacles (or a (M, D) tensor of state-space "
                        f"points), got {type(value).__name__}; spell it {SPELLING}")


def _check_points(pts) -> None:
    if not isinstance(pts, torch.Tensor) or pts.dtype not in FLOAT_DTYPES:
        raise ValueError(f"points: expected a float32 or float64 tensor (M, D) or (B, M, D), "
                         f"got {pts.dtype if isinstance(pts, torch.Tensor) else type(pts).__name__}")
    if pts.dim() not in (2, 3) or pts.shape[-2] < 1 or pts.shape[-1] < 1:
        raise ValueError(f"points: expected shape (M, D) or (B, M, D) with M >= 1, got "
                         f"{tuple(pts.shape)}")
    check_finite("points", pts)


def _check_shapes(shapes) -> tuple:
    items = (shapes,) if isinstance(shapes, SHAPES) else shapes
    if not isinstance(items, (list, tuple)) or not items:
        raise ValueError(f"shapes: expected a Sphere/Box or a non-empty sequence of them, got "
                         f"{type(shapes).__name__}")
    for i, s in enumerate(items):
        if not isinstance(s, SHAPES):
            raise ValueError(f"shapes[{i}]: expected a Sphere or Box, got {type(s).__name__}")
    return tuple(items)


def _task_map(task) -> Callable | None:
    if task is None:
        return None
    if hasattr(task, "task") and callable(task.task):     # a Skill
        return task.task
    return task


def _check_task(task, shapes: bool) -> None:
    if task is None:
        if shapes:
            raise ValueError("task: task-space shapes need the task map — pass task=skill (or a "
                             "callable (S, D) -> (S, m))")
        return
    if not (callable(task) or (hasattr(task, "task") and callable(task.task))):
        raise ValueError(f"task: expected a Skill or a callable (S, D) -> (S, m) or (S, P, m), "
                         f"got {type(task).__name__}")


def _check_links(links):
    if isinstance(links, str):
        if links not in LINKS:
            raise ValueError(f"links: expected one of {LINKS} or a sequence of link names, "
                             f"got {links!r}")
        return links
    if not isinstance(links, (list, tuple)) or not all(isinstance(n, str) for n in links):
        raise ValueError(f"links: expected one of {LINKS} or a sequence of link names, "
                         f"got {links!r}")
    return tuple(links)


def _check_radius(radius):
    values = radius if isinstance(radius, (list, tuple)) else (radius,)
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                v >= 0 and math.isfinite(v)):
            raise ValueError(f"link_radius: expected a number >= 0 or one per link, "
                             f"got {radius!r}")
    return tuple(float(v) for v in radius) if isinstance(radius, (list, tuple)) else float(radius)


__all__ = ["LINKS", "MODES", "Obstacles"]
