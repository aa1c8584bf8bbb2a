"""A planned motion (or a rollout) as an animation file, rendered offscreen: the robot's pieces
(:mod:`.geometry`, posed by the library's forward kinematics) projected with matplotlib's 3-D
axes, frame by frame, and written by imageio (GIF; MP4 with the imageio-ffmpeg plugin).

No display, browser or GPU is needed: the figures for the documentation and the README are
made this way.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ._deps import need
from .geometry import RobotGeometry, link_poses, robot_geometry
from .motion import Motion, plan_motion, rollout_motion
from .scene import obstacle_points, obstacle_shapes, tip_positions

SUFFIXES = (".gif", ".mp4")
#: faces drawn per frame at most (a mesh robot's triangles are subsampled beyond it)
MAX_FACES = 6000


def as_motion(motion, dof: int) -> Motion:
    """A :class:`~.motion.Motion` from a Motion, a rollout result, a geodesic result or paths."""
    if isinstance(motion, Motion):
        return motion
    if hasattr(motion, "states") and hasattr(motion, "times"):
        return rollout_motion(motion, dof)
    return plan_motion(motion, dof)


def _limits(points: np.ndarray, pad: float) -> np.ndarray:
    lo, hi = points.min(0) - pad, points.max(0) + pad
    mid, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    return np.stack([mid - half, mid + half], 1)


def _robot_artists(ax, geometry: RobotGeometry, T: np.ndarray, color, alpha: float, lw: float):
    """Draw the robot posed by T ((L, 4, 4), in geometry.links order)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    index = {n: i for i, n in enumerate(geometry.links)}
    if geometry.kind == "capsules":
        for link, a, b in geometry.segments:
            if link not in index:
                continue
            M = T[index[link]]
            p = np.stack([M[:3, :3] @ a + M[:3, 3], M[:3, :3] @ b + M[:3, 3]])
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color, lw=lw, alpha=alpha,
                    solid_capstyle="round")
            ax.scatter(p[:1, 0], p[:1, 1], p[:1, 2], color="k", s=lw * 2, alpha=alpha)
        return
    total = sum(p.faces.shape[0] for p in geometry.parts)
    keep = max(1, int(np.ceil(total / MAX_FACES)))
    for part in geometry.parts:
        M = T[index[part.link]]
        v = part.vertices.astype(np.float64) @ M[:3, :3].T + M[:3, 3]
        tris = v[part.faces[::keep]]
        face = np.asarray(part.color, float) / 255.0 if color is None else color
        ax.add_collection3d(Poly3DCollection(tris, facecolor=face, edgecolor="none",
                                             alpha=alpha))


def _draw_frame(ax, robot, geometry, motion, cache, query, t, shapes, points, lim, title,
                planar: bool = False):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    ax.cla()
    for s in shapes:
        ax.add_collection3d(Poly3DCollection(s.vertices[s.faces], facecolor=(0.85, 0.2, 0.2),
                                             edgecolor="none", alpha=0.6))
        if s.clearance is not None:
            c = s.clearance
            ax.add_collection3d(Poly3DCollection(c.vertices[c.faces], facecolor=(0.95, 0.5, 0.5),
                                                 edgecolor="none", alpha=0.12))
    if points is not None:
        ax.scatter(points[:, 0], points[:, 1], points[:, 2], color=(0.85, 0.2, 0.2), s=6)
    tip = cache["path_tip"][query]
    if motion.push is None:
        ax.plot(*tip.T, color=(0.12, 0.43, 0.9), lw=2.5)
    else:
        a, e = motion.push
        ax.plot(*tip[:a].T, color=(0.12, 0.43, 0.9), lw=2.5)
        ax.plot(*tip[max(e, a):].T, color=(0.16, 0.67, 0.31), lw=2.5)
        ends = tip_positions(robot, motion.push_states[query])
        ax.plot(*ends.T, color=(0.86, 0.16, 0.16), lw=3)
        if t >= a:
            ax.scatter(*ends[1], color=(0.86, 0.16, 0.16), s=30)
    if "baseline" in cache:
        ax.plot(*cache["baseline_tip"][query].T, color=(0.94, 0.55, 0.12), lw=2, ls="--")
        _robot_artists(ax, geometry, cache["baseline"][query, t], (0.94, 0.55, 0.12), 0.5, 5)
    _robot_artists(ax, geometry, cache["path"][query, t], None if geometry.kind == "meshes"
                   else (0.22, 0.45, 0.8), 1.0, 7)
    ax.scatter(*tip[t], color="k", s=12)
    ax.set_xlim(*lim[0]), ax.set_ylim(*lim[1]), ax.set_zlim(*lim[2])
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]")
    if planar:
        ax.set_zticks([])
    else:
        ax.set_zlabel("z [m]")
    when = f"t = {motion.times[t]:.2f} s" if motion.times is not None else \
        f"waypoint {t + 1}/{motion.num_frames}"
    ax.set_title(f"{title}  ({when})", fontsize=9)


def save_animation(robot, motion, path: str | os.PathLike, *, query: int = 0, obstacles=None,
                   geometry: RobotGeometry | str = "auto", fps: float = 10.0, every: int = 1,
                   size: tuple[int, int] = (480, 480), view: tuple[float, float] | None = None,
                   title: str | None = None) -> Path:
    """Render one query of a motion to a GIF or MP4 file.

    Args:
        robot: a :class:`torchmanifold.Robot`.
        motion: a GeodesicResult, (B, T, D) / (T, D) paths (the straight line in joint space
            drawn as the ghost baseline), a RolloutResult (the push marked), or a
            :class:`~.motion.Motion`.
        path: ``.gif`` or ``.mp4`` (MP4 needs the imageio-ffmpeg package).
        query: which query / trial. obstacles: optional :class:`~torchmanifold.Obstacles`.
        geometry: a :class:`~.geometry.RobotGeometry` or a mode of
            :func:`~.geometry.robot_geometry`. fps: frames per second; every: draw every
            ``every``-th frame (the last frame always). size: pixels (width, height).
            view: the camera's (elevation, azimuth) in degrees; None: from above for a robot
            that moves in the z = 0 plane (arm3), else from the side.

    Returns:
        The path written (atomically).

    Raises:
        ValueError: naming ``path``, ``query``, ``fps``, ``every`` or ``size``.
        ModuleNotFoundError: MP4 without imageio-ffmpeg (the message says how to install it).
    """
    iio = need("imageio.v3", "animations (torchmanifold.viz.save_animation)")
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise ValueError(f"path: expected a file ending in {' or '.join(SUFFIXES)}, got "
                         f"{str(path)!r}")
    if path.suffix.lower() == ".mp4":
        import importlib.util
        if importlib.util.find_spec("imageio_ffmpeg") is None:
            raise ModuleNotFoundError("path: writing MP4 needs the imageio-ffmpeg package "
                                      "(pip install imageio-ffmpeg); or write a .gif",
                                      name="imageio_ffmpeg")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 100:
        raise ValueError(f"fps: expected a number in (0, 100], got {fps!r}")
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every: expected an integer >= 1, got {every!r}")
    if len(size) != 2 or not all(isinstance(s, int) and 32 <= s <= 4096 for s in size):
        raise ValueError(f"size: expected (width, height) pixels in 32..4096, got {size!r}")
    motion = as_motion(motion, robot.dof)
    if not 0 <= int(query) < motion.num_queries:
        raise ValueError(f"query: expected 0..{motion.num_queries - 1}, got {query!r}")
    geo = geometry if isinstance(geometry, RobotGeometry) else robot_geometry(robot, mode=geometry)
    frames = _render(robot, geo, motion, int(query), obstacles, every, size, view,
                     title or f"{robot.name}: {motion.name}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    if path.suffix.lower() == ".gif":
        iio.imwrite(tmp, frames, duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(tmp, frames, fps=fps)
    os.replace(tmp, path)
    return path


def _render(robot, geo, motion: Motion, query, obstacles, every, size, view, title) -> np.ndarray:
    """(F, H, W, 3) uint8 frames."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    links = geo.links
    cache = {}
    for key, paths in (("path", motion.paths), ("baseline", motion.baseline)):
        if paths is not None:
            b, t, d = paths.shape
            cache[key] = link_poses(robot, paths.reshape(b * t, d), links).reshape(
                b, t, len(links), 4, 4)
            cache[f"{key}_tip"] = tip_positions(robot, paths)
    shapes = obstacle_shapes(obstacles, robot, query) if obstacles is not None else []
    points = obstacle_points(obstacles, robot, query) if obstacles is not None else None
    every_pose = [cache["path"][query][:, i, :3, 3] for i in range(len(links))]
    pts = [np.concatenate(every_pose), cache["path_tip"][query]]
    pts += [s.vertices for s in shapes] + ([points] if points is not None else [])
    lim = _limits(np.concatenate(pts).astype(np.float64), 0.1 * max(geo.radius, 0.05) + 0.05)
    fig = Figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    planar = float(np.abs(np.concatenate(pts[:2])[:, 2]).max()) < 1e-9
    if view is None:
        view = (70.0, -90.0) if planar else (25.0, -60.0)
    ax.view_init(elev=view[0], azim=view[1])
    fig.subplots_adjust(0, 0, 1, 0.95)
    steps = list(range(0, motion.num_frames, every))
    if steps[-1] != motion.num_frames - 1:
        steps.append(motion.num_frames - 1)
    frames = []
    for t in steps:
        _draw_frame(ax, robot, geo, motion, cache, query, t, shapes, points, lim, title, planar)
        canvas.draw()
        frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    return np.stack(frames)
