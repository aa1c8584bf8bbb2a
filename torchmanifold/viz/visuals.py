"""A URDF's visual geometry as triangle meshes in their links' frames: mesh files (found beside
the URDF or in extra folders), boxes, cylinders and spheres.

Mesh files are looked up, in order, under the URDF's folder and each of ``mesh_dirs``; a
``package://name/rest`` filename is tried as ``rest`` and as ``name/rest`` there. qibullet's NAO
URDF names meshes that exist only once qibullet's licence step has unpacked them into
``~/.qibullet/<version>/``: :func:`default_mesh_dirs` adds those folders for a URDF inside the
qibullet package.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ._deps import need

#: colour of a visual without a material colour (RGB, 0..255)
DEFAULT_COLOR = (170, 180, 200)


@dataclass(frozen=True, eq=False)
class Part:
    """One rigid piece of the drawn robot.

    Attributes:
        link: the link frame it moves with.
        vertices: (V, 3) float32 vertices in that link's frame (metres).
        faces: (F, 3) int32 triangles.
        color: RGB, 0..255.
    """

    link: str
    vertices: np.ndarray
    faces: np.ndarray
    color: tuple[int, int, int] = DEFAULT_COLOR


def default_mesh_dirs(urdf: str | os.PathLike) -> list[Path]:
    """Extra folders searched for a URDF's meshes: qibullet's unpacked resources
    (``~/.qibullet/*/``, newest version first) for a URDF inside the qibullet package."""
    if "qibullet" not in Path(urdf).parts:
        return []
    root = Path(os.path.expanduser("~")) / ".qibullet"
    return sorted((p for p in root.glob("*") if p.is_dir()), reverse=True) if root.is_dir() else []


def find_mesh(filename: str, dirs: Sequence[Path]) -> Path | None:
    """The file a URDF mesh ``filename`` names, searched under ``dirs``; None when absent."""
    name = filename
    for prefix in ("file://",):
        if name.startswith(prefix):
            name = name[len(prefix):]
    tries = [name]
    if name.startswith("package://"):
        rest = name[len("package://"):]
        tries = [rest.partition("/")[2], rest]
    for t in tries:
        p = Path(t)
        if p.is_absolute():
            if p.is_file():
                return p
            continue
        for d in dirs:
            if (Path(d) / p).is_file():
                return Path(d) / p
    return None


def _color(visual) -> tuple[int, int, int]:
    mat = getattr(visual, "material", None)
    rgba = getattr(mat, "color", None) if mat is not None else None
    rgba = getattr(rgba, "rgba", None) if rgba is not None else None
    if rgba is None:
        return DEFAULT_COLOR
    return tuple(int(round(255 * float(c))) for c in list(rgba)[:3])


def _primitive(geometry, trimesh):
    if geometry.box is not None:
        return trimesh.creation.box(extents=np.asarray(geometry.box.size, dtype=float))
    if geometry.cylinder is not None:
        return trimesh.creation.cylinder(radius=float(geometry.cylinder.radius),
                                         height=float(geometry.cylinder.length), sections=24)
    if geometry.sphere is not None:
        return trimesh.creation.icosphere(subdivisions=2, radius=float(geometry.sphere.radius))
    return None


def _mesh_file(path: Path, scale, trimesh):
    mesh = trimesh.load(str(path), force="mesh", process=False)
    if scale is not None:
        mesh.apply_scale(np.broadcast_to(np.asarray(scale, dtype=float), (3,)))
    return mesh


def urdf_parts(urdf: str | os.PathLike, links: Sequence[str],
               mesh_dirs: Sequence[str | os.PathLike] = ()) -> tuple[list[Part], list[str], int]:
    """The visual geometry of the links ``links`` of the URDF file ``urdf``.

    Args:
        urdf: a URDF file.
        links: the link names to read (others are skipped).
        mesh_dirs: extra folders searched for mesh files (after the URDF's own folder).

    Returns:
        (parts, missing, visuals): the parts that could be built, the mesh filenames that could
        not be found or read, and the number of visuals of those links.
    """
    yourdfpy, trimesh = need("yourdfpy"), need("trimesh")
    urdf = Path(urdf)
    dirs = [urdf.parent, *[Path(d) for d in mesh_dirs]]
    model = yourdfpy.URDF.load(str(urdf), build_scene_graph=False, load_meshes=False,
                               load_collision_meshes=False)
    wanted = set(links)
    parts, missing, count = [], [], 0
    for link in model.robot.links:
        if link.name not in wanted:
            continue
        for visual in link.visuals:
            count += 1
            g = visual.geometry
            if g.mesh is not None:
                path = find_mesh(g.mesh.filename, dirs)
                mesh = None
                if path is not None:
                    try:
                        mesh = _mesh_file(path, g.mesh.scale, trimesh)
                    except Exception:     # trimesh raises assorted errors on unreadable files
                        mesh = None
                if mesh is None or len(mesh.faces) == 0:
                    missing.append(g.mesh.filename)
                    continue
            else:
                mesh = _primitive(g, trimesh)
                if mesh is None:
                    continue
            origin = np.eye(4) if visual.origin is None else np.asarray(visual.origin, float)
            v = np.asarray(mesh.vertices, dtype=float) @ origin[:3, :3].T + origin[:3, 3]
            parts.append(Part(link.name, v.astype(np.float32),
                              np.asarray(mesh.faces, dtype=np.int32), _color(visual)))
    return parts, missing, count
