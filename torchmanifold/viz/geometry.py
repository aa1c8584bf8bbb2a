"""What the robot looks like: its URDF's visual meshes where they exist and can be found, else
capsules along its links; and where each piece is, from the library's own forward kinematics
(:meth:`torchmanifold.Robot.link_frames`), so the drawn robot is the planner's.

Capsules join each link frame's origin to its parent frame's origin (every joint of the tree,
not only the root -> tip chain: NAO's arms and head too), each a rigid part of the parent link
(for a revolute joint that segment is fixed in the parent's frame; a prismatic joint's is drawn
at the reference configuration).
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ._deps import need
from .visuals import DEFAULT_COLOR, Part, default_mesh_dirs, urdf_parts

log = logging.getLogger(__name__)

MODES = ("auto", "meshes", "capsules")
CAPSULE_COLOR = (95, 150, 220)


@dataclass(frozen=True, eq=False)
class RobotGeometry:
    """The pieces a robot is drawn with.

    Attributes:
        kind: ``"meshes"`` (the URDF's visuals) or ``"capsules"``.
        parts: the :class:`~.visuals.Part` pieces, each in its link's frame.
        segments: capsules only: (link, a, b) segments in the link's frame ((3,) ends).
        radius: the capsules' radius (metres; 0 for meshes).
        reason: why this kind was used (e.g. the first mesh file that was not found).
    """

    kind: str
    parts: tuple[Part, ...]
    segments: tuple[tuple[str, np.ndarray, np.ndarray], ...] = ()
    radius: float = 0.0
    reason: str = ""
    links: tuple[str, ...] = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "links", tuple(dict.fromkeys(p.link for p in self.parts)))


def reference_q(robot) -> torch.Tensor:
    """(1, J) float64: 0 clamped into the joint limits."""
    z = torch.zeros(1, robot.dof, dtype=torch.float64)
    return torch.minimum(torch.maximum(z, robot.lower.double()), robot.upper.double())


def link_poses(robot, q, links: Sequence[str]) -> np.ndarray:
    """Poses of ``links`` in the robot's root frame.

    Args:
        robot: a :class:`torchmanifold.Robot`.
        q: (N, J) configurations (tensor or array).
        links: link names.

    Returns:
        (N, L, 4, 4) float64 array.
    """
    q = torch.as_tensor(np.asarray(q, dtype=np.float64) if not torch.is_tensor(q) else q)
    q = q.detach().to("cpu", torch.float64)
    if q.dim() != 2 or q.shape[1] != robot.dof:
        raise ValueError(f"q: expected (N, {robot.dof}) configurations of robot {robot.name!r}, "
                         f"got shape {tuple(q.shape)}")
    with torch.no_grad():
        frames = robot.link_frames(q, list(links))
    return torch.stack([frames[n] for n in links], 1).numpy()


def _tree_parents(robot) -> dict[str, str]:
    """link -> parent link of the robot's full kinematic tree."""
    chain = robot.chain
    names = [chain.idx_to_frame[i] for i in range(len(chain.idx_to_frame))]
    out = {}
    for i, anc in enumerate(chain.parents_indices):
        anc = [int(a) for a in anc]
        if len(anc) >= 2:
            out[names[i]] = names[anc[-2]]
    return out


def _capsule_mesh(a: np.ndarray, b: np.ndarray, radius: float, trimesh):
    """A capsule from a to b as a trimesh (z-aligned capsule rotated and moved onto a -> b)."""
    d = b - a
    length = float(np.linalg.norm(d))
    mesh = trimesh.creation.capsule(height=length, radius=radius, count=[10, 10])
    z = np.asarray(mesh.vertices)[:, 2]
    mesh.apply_translation([0.0, 0.0, -0.5 * (z.min() + z.max())])
    T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d / length)
    T[:3, 3] = 0.5 * (a + b)
    mesh.apply_transform(T)
    return mesh


def capsule_geometry(robot, radius: float | None = None, reason: str = "") -> RobotGeometry:
    """Capsules along every link of the robot's tree (see the module docstring).

    Args:
        robot: a :class:`torchmanifold.Robot`.
        radius: capsule radius (metres); None: 3.5 % of the robot's extent at the reference
            configuration (the largest distance between two link origins).
        reason: recorded in :attr:`RobotGeometry.reason`.
    """
    trimesh = need("trimesh")
    parents = _tree_parents(robot)
    names = list(robot.link_names)
    T = link_poses(robot, reference_q(robot), names)[0]
    idx = {n: i for i, n in enumerate(names)}
    origins = T[:, :3, 3]
    extent = float(np.linalg.norm(origins[:, None] - origins[None], axis=-1).max())
    if radius is None:
        radius = 0.035 * extent if extent > 0 else 0.02
    if not (isinstance(radius, (int, float)) and radius > 0 and np.isfinite(radius)):
        raise ValueError(f"radius: expected a positive number of metres or None, got {radius!r}")
    segments, parts = [], []
    for child, parent in parents.items():
        rel = np.linalg.solve(T[idx[parent]], T[idx[child]])
        b = rel[:3, 3]
        if float(np.linalg.norm(b)) <= 1e-6 * max(extent, 1e-9):
            continue
        a = np.zeros(3)
        segments.append((parent, a, b))
        m = _capsule_mesh(a, b, float(radius), trimesh)
        parts.append(Part(parent, np.asarray(m.vertices, np.float32),
                          np.asarray(m.faces, np.int32), CAPSULE_COLOR))
    if not parts:        # a robot whose links all have zero length: one sphere at the root
        m = trimesh.creation.icosphere(subdivisions=2, radius=float(radius))
        parts.append(Part(robot.root, np.asarray(m.vertices, np.float32),
                          np.asarray(m.faces, np.int32), CAPSULE_COLOR))
    return RobotGeometry("capsules", tuple(parts), tuple(segments), float(radius), reason)


def urdf_of(robot) -> Path | None:
    """The URDF file of a named robot (``tm.load_robot``'s), when it can be found and its content
    is the robot's (same SHA-256); None otherwise."""
    import hashlib

    from torchmanifold.robots.registry import available_robots, resolve_urdf, robot_config

    if robot.name not in available_robots():
        return None
    try:
        path = resolve_urdf(robot_config(robot.name)["urdf"])
        text = path.read_text(encoding="utf-8")
    except (ValueError, ModuleNotFoundError, OSError):
        return None
    return path if hashlib.sha256(text.encode("utf-8")).hexdigest() == robot.urdf_sha256 else None


def robot_geometry(robot, urdf: str | os.PathLike | None = None, mode: str = "auto",
                   mesh_dirs: Sequence[str | os.PathLike] | None = None,
                   radius: float | None = None) -> RobotGeometry:
    """How to draw ``robot``.

    Args:
        robot: a :class:`torchmanifold.Robot`.
        urdf: its URDF file (for the visuals and their mesh files); None: the file of a named
            robot (:func:`urdf_of`), else capsules.
        mode: ``"auto"`` (the URDF's visuals when it has some and every mesh file is found,
            else capsules), ``"meshes"`` (the visuals, or ValueError) or ``"capsules"``.
        mesh_dirs: extra folders searched for mesh files; None: :func:`default_mesh_dirs`.
        radius: the capsules' radius (see :func:`capsule_geometry`).

    Raises:
        ValueError: naming ``mode`` (unknown, or ``"meshes"`` without usable visuals) or
            ``urdf`` (not a file).
    """
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
    if urdf is not None and not Path(urdf).is_file():
        raise ValueError(f"urdf: {str(urdf)!r} is not a file; expected the robot's URDF file")
    path = Path(urdf) if urdf is not None else urdf_of(robot)
    if mode == "capsules":
        return capsule_geometry(robot, radius, "mode='capsules'")
    if path is None:
        why = "no URDF file known for this robot (pass urdf=)"
    else:
        dirs = default_mesh_dirs(path) if mesh_dirs is None else list(mesh_dirs)
        parts, missing, count = urdf_parts(path, robot.link_names, dirs)
        if count and not missing and parts:
            return RobotGeometry("meshes", tuple(parts), reason=f"visuals of {path.name}")
        why = (f"{path.name} has no visuals" if not count else
               f"{len(missing)} of {count} mesh files not found (first: {missing[0]!r}; "
               f"searched {', '.join(str(d) for d in [path.parent, *dirs])})")
    if mode == "meshes":
        raise ValueError(f"mode: 'meshes' but {why}")
    log.info("robot %s drawn as capsules: %s", robot.name, why)
    return capsule_geometry(robot, radius, why)


__all__ = ["RobotGeometry", "Part", "robot_geometry", "capsule_geometry", "link_poses",
           "reference_q", "urdf_of", "DEFAULT_COLOR"]
