"""Task-space things the viewer draws beside the robot, as triangle meshes and point sets in the
robot's root frame: obstacles (spheres, boxes and their clearance; state-space obstacle points
at the tip positions they put the robot in), the training data's tip positions, tip traces.

A task point of m coordinates is placed in 3-D through the tip-position coordinates it is made
of (:func:`task_axes`): x, y for arm3 (z = 0), x, y, z for KUKA.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ._deps import need


@dataclass(frozen=True, eq=False)
class Shape3D:
    """A drawn obstacle: a triangle mesh in the root frame.

    Attributes:
        name: ``"sphere0"``, ``"box1"``, ...; kind: ``"sphere"`` or ``"box"``.
        vertices: (V, 3) float32; faces: (F, 3) int32.
        clearance: the same shape grown by the clearance (None without one).
    """

    name: str
    kind: str
    vertices: np.ndarray
    faces: np.ndarray
    clearance: "Shape3D | None" = None


def task_axes(task, robot, m: int) -> list[int]:
    """The tip-position axes (0 x, 1 y, 2 z) the m task coordinates stand for.

    A Skill whose task point is a selection of its robot's tip position gives that selection;
    otherwise the first m axes (m <= 3).

    Raises:
        ValueError: naming ``obstacles``: m > 3 without such a selection.
    """
    if task is not None and hasattr(task, "task") and getattr(task, "robot", None) is not None:
        from torchmanifold.planning.obstacles.links import task_dims

        probe = torch.linspace(-0.3, 0.3, 4, dtype=torch.float64)[:, None] * torch.ones(
            1, robot.dof, dtype=torch.float64) + torch.linspace(0.1, 0.7, robot.dof,
                                                                dtype=torch.float64)
        probe = torch.minimum(torch.maximum(probe, robot.lower.double()), robot.upper.double())
        dims = task_dims(task, probe)
        if dims is not None and len(dims) == m:
            return dims
    if m > 3:
        raise ValueError(f"obstacles: a task point of m={m} coordinates cannot be drawn in 3-D "
                         f"(expected a skill whose task point is the tip position, or m <= 3)")
    return list(range(m))


def embed(points, axes: list[int]) -> np.ndarray:
    """(N, m) task points -> (N, 3) float64 (the other axes 0)."""
    p = points.detach().cpu().double().numpy() if torch.is_tensor(points) else np.asarray(
        points, dtype=np.float64)
    out = np.zeros((p.shape[0], 3))
    out[:, axes] = p
    return out


def _solid(kind: str, center: np.ndarray, size, flat: float, trimesh):
    """A sphere of radius ``size`` or a box of half extents ``size`` (3,), as a trimesh; a 2-D
    task's shape (flat > 0) as a disc / slab of thickness ``flat``."""
    if kind == "sphere":
        mesh = (trimesh.creation.cylinder(radius=float(size), height=flat, sections=48) if flat
                else trimesh.creation.icosphere(subdivisions=3, radius=float(size)))
    else:
        ext = 2.0 * np.asarray(size, dtype=float)
        if flat:
            ext = np.where(ext > 0, ext, flat)
        mesh = trimesh.creation.box(extents=ext)
    mesh.apply_translation(center)
    return mesh


def obstacle_shapes(obstacles, robot, query: int = 0, scale: float = 1.0) -> list[Shape3D]:
    """The task-space shapes of ``obstacles`` (a :class:`~torchmanifold.Obstacles` with
    ``shapes=``) for one query, with their clearance (fk mode: ``clearance`` or
    ``settings.margin``; points mode: ``clearance`` when set).

    Args:
        obstacles: the obstacles; robot: the robot they are placed by; query: which query's
            shapes (per-query shapes have (B, m) centres); scale: the robot's size, for the
            thickness of a 2-D task's discs.
    """
    trimesh = need("trimesh")
    if obstacles.shapes is None:
        return []
    from torchmanifold.planning.obstacles import Sphere

    m = obstacles.shapes[0].dim
    axes = task_axes(obstacles.task, robot, m)
    flat = 0.02 * scale if m == 2 else 0.0
    clear = obstacles.clearance
    if clear is None and obstacles.kind == "fk":
        clear = float(obstacles.settings.margin)
    out = []
    for k, sh in enumerate(obstacles.shapes):
        c, v = sh.tensors(torch.float64, torch.device("cpu"))
        c, v = c[min(query, c.shape[0] - 1)], v[min(query, v.shape[0] - 1)]
        centre = embed(c[None], axes)[0]
        kind = "sphere" if isinstance(sh, Sphere) else "box"
        size = float(v) if kind == "sphere" else embed(v[None], axes)[0]
        body = _solid(kind, centre, size, flat, trimesh)
        shell = None
        if clear:
            grown = size + clear if kind == "sphere" else np.where(
                np.isin(np.arange(3), axes), size + clear, 0.0)
            g = _solid(kind, centre, grown, 0.5 * flat, trimesh)
            shell = Shape3D(f"{kind}{k}_clearance", kind, np.asarray(g.vertices, np.float32),
                            np.asarray(g.faces, np.int32))
        out.append(Shape3D(f"{kind}{k}", kind, np.asarray(body.vertices, np.float32),
                           np.asarray(body.faces, np.int32), shell))
    return out


def tip_positions(robot, q) -> np.ndarray:
    """(..., D) states -> (..., 3) float64 tip positions in the root frame."""
    q = torch.as_tensor(q).detach().to("cpu", torch.float64)
    lead = q.shape[:-1]
    with torch.no_grad():
        p = robot.position(q.reshape(-1, q.shape[-1]))
    return p.reshape(*lead, 3).numpy()


def obstacle_points(obstacles, robot, query: int = 0) -> np.ndarray | None:
    """State-space obstacle points (``Obstacles(points=...)``, (M, D) or (B, M, D)) as the tip
    positions they put the robot in: (M, 3), or None for shapes."""
    pts = obstacles.points
    if pts is None:
        return None
    if pts.dim() == 3:
        pts = pts[min(query, pts.shape[0] - 1)]
    if pts.shape[-1] != robot.dof:
        raise ValueError(f"obstacles: points of D={pts.shape[-1]} joints, but robot "
                         f"{robot.name!r} has {robot.dof}")
    return tip_positions(robot, pts)


def polyline(points: np.ndarray) -> np.ndarray:
    """(T, 3) points -> (T-1, 2, 3) segments joining consecutive ones (viser line segments);
    a single point gives one zero-length segment."""
    p = np.asarray(points, dtype=np.float32)
    if p.shape[0] < 2:
        p = np.concatenate([p, p])
    return np.stack([p[:-1], p[1:]], 1)


def cost_colors(values) -> np.ndarray:
    """(N,) numbers -> (N, 3) uint8 colours from blue (low) to yellow (high)."""
    v = np.asarray(values, dtype=np.float64)
    span = float(v.max() - v.min()) if v.size else 0.0
    s = (v - v.min()) / span if span > 0 else np.zeros_like(v)
    lo, hi = np.array([40, 80, 200.0]), np.array([250, 210, 40.0])
    return (lo + s[:, None] * (hi - lo)).astype(np.uint8)
