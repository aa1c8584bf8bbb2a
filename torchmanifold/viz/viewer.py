"""An interactive 3-D viewer of a robot, its plans, obstacles, training data and rollouts, in the
browser (viser: a web viewer served from Python).

::

    viewer = tm.viz.Viewer(robot)              # serves at viewer.url (a free port by default)
    viewer.show_path(result)                   # the robot animated along each geodesic
    viewer.show_obstacles(obstacles)           # spheres / boxes with their clearance, or points
    viewer.show_data(data)                     # the training states as a cloud of tip positions
    viewer.show_rollout(rollout_result)        # a controller rollout, the push marked
    viewer.record("plan.html")                 # an offline recording (no Python to play it)

The page has a motion and a query list, a frame slider and play/pause; the baseline (the
straight line in joint space by default) moves beside the plan as a translucent ghost robot,
with its own tip trace. Poses come from the library's forward kinematics
(:meth:`torchmanifold.Robot.link_frames`), in the robot's root frame.
"""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ..planning import Obstacles
from ._deps import need
from .geometry import RobotGeometry, link_poses, reference_q, robot_geometry
from .motion import Motion, plan_motion, rollout_motion
from .recording import write_recording
from .served import ServedScene
from .scene import (cost_colors, obstacle_points, obstacle_shapes, polyline, tip_positions)

PLAN_COLOR, BASE_COLOR = (30, 110, 230), (240, 140, 30)
BEFORE, PUSH, AFTER = (30, 110, 230), (220, 40, 40), (40, 170, 80)


class Viewer(ServedScene):
    """A browser viewer of ``robot`` (see the module docstring).

    Args:
        robot: a :class:`torchmanifold.Robot`.
        port: TCP port to serve on; None: a free one. host: the interface (``"0.0.0.0"`` to
            serve other machines).
        urdf, geometry, mesh_dirs, radius: how the robot is drawn
            (:func:`~torchmanifold.viz.geometry.robot_geometry`: its URDF's visual meshes where
            they exist and are found, else capsules); ``geometry`` may also be a
            :class:`~torchmanifold.viz.geometry.RobotGeometry`.
        fps: frames per second of play and of :meth:`record`.

    Attributes:
        url: the page's address. server: the ``viser.ViserServer``. geometry: the
            :class:`~torchmanifold.viz.geometry.RobotGeometry` drawn. motions: name ->
            :class:`~torchmanifold.viz.motion.Motion` shown.

    Raises:
        MissingExtraError: the ``viz`` extra is not installed (``pip install -e ".[viz]"``).
        ValueError: naming ``robot``, ``port``, ``fps`` or a geometry argument.
    """

    def __init__(self, robot, port: int | None = None, *, host: str = "127.0.0.1",
                 urdf: str | os.PathLike | None = None, geometry="auto",
                 mesh_dirs: Sequence[str | os.PathLike] | None = None,
                 radius: float | None = None, fps: float = 10.0):
        viser = need("viser")
        if not (hasattr(robot, "link_frames") and hasattr(robot, "dof")):
            raise ValueError(f"robot: expected a tm.Robot, got {type(robot).__name__}")
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 240:
            raise ValueError(f"fps: expected a number of frames per second in (0, 240], got {fps!r}")
        self.robot, self.fps = robot, float(fps)
        self.geometry: RobotGeometry = geometry if isinstance(geometry, RobotGeometry) else \
            robot_geometry(robot, urdf, geometry, mesh_dirs, radius)
        self._serve(viser, host, port)
        self.motions: dict[str, Motion] = {}
        self._cache: dict[str, dict[str, np.ndarray]] = {}
        self._obstacles = None
        self._lock = threading.RLock()
        self._extent = self._robot_extent()
        self._robot = self._add_robot("/robot", None)
        self._ghost = self._add_robot("/ghost", 0.3)
        for h in self._ghost.values():
            h.visible = False
        self.server.scene.add_grid("/grid", width=4 * self._extent, height=4 * self._extent,
                                   cell_size=self._extent / 5)
        centre = link_poses(robot, reference_q(robot), robot.link_names)[0][:, :3, 3].mean(0)
        self.server.initial_camera.look_at = centre
        self.server.initial_camera.position = centre + self._extent * np.array([0.4, -1.8, 1.9])
        self._tip = self.server.scene.add_icosphere(
            "/tip", radius=0.02 * self._extent, color=PLAN_COLOR, visible=False)
        self._gui()
        self._start_player("viewer-play")

    # -------------------------------------------------------------------------- set-up
    def _robot_extent(self) -> float:
        T = link_poses(self.robot, reference_q(self.robot), self.robot.link_names)[0]
        o = T[:, :3, 3]
        ext = float(np.linalg.norm(o[:, None] - o[None], axis=-1).max())
        return ext if ext > 0 else 1.0

    def _add_robot(self, root: str, opacity: float | None) -> dict:
        frames = {}
        for link in self.geometry.links:
            frames[link] = self.server.scene.add_frame(f"{root}/{link}", show_axes=False)
        for k, part in enumerate(self.geometry.parts):
            color = part.color if opacity is None else BASE_COLOR
            self.server.scene.add_mesh_simple(f"{root}/{part.link}/part{k}", part.vertices,
                                              part.faces, color=color, opacity=opacity)
        self._pose(frames, link_poses(self.robot, reference_q(self.robot), self.geometry.links)[0])
        return frames

    def _gui(self):
        gui = self.server.gui
        self._motion = gui.add_dropdown("motion", ("none",), initial_value="none")
        self._query = gui.add_dropdown("query", ("none",), initial_value="none")
        self._slider = gui.add_slider("frame", min=0, max=1, step=1, initial_value=0)
        self._playing = gui.add_checkbox("play", False)
        self._speed = gui.add_slider("fps", min=1.0, max=60.0, step=1.0, initial_value=self.fps)
        self._show_base = gui.add_checkbox("baseline (ghost)", True)
        self._info = gui.add_markdown("")
        self._motion.on_update(lambda _: self._select_motion(self._motion.value))
        self._query.on_update(lambda _: self._draw())
        self._slider.on_update(lambda _: self._draw())
        self._show_base.on_update(lambda _: self._draw())

    # -------------------------------------------------------------------------- content
    def show_path(self, result, *, baseline: str | None = "straight", name: str = "geodesic",
                  skill=None) -> "Viewer":
        """Animate the robot along planned paths.

        Args:
            result: a :class:`~torchmanifold.GeodesicResult` (or constrained one), or (B, T, D)
                / (T, D) joint paths.
            baseline: the ghost beside it: ``"straight"`` (joint-space straight line between
                the path's ends), ``"initial"`` (the result's initial path), ``"unconstrained"``
                (a constrained result's plain geodesic), ``"oracle"`` (the oracle's optimum at
                each waypoint's task point; needs ``skill``) or None.
            skill: the plan's :class:`~torchmanifold.Skill` (for ``"oracle"``).
            name: the motion's label (a second call with the same name replaces it).

        Returns:
            self. The slider then runs over the T waypoints.
        """
        return self._add_motion(plan_motion(result, self.robot.dof, baseline, name, skill))

    def show_rollout(self, rollout_result, *, name: str = "rollout", obstacles=None
                     ) -> "Viewer":
        """Animate a controller rollout (:func:`torchmanifold.rollout`'s result) over its S
        recorded states; its tip trace is blue before the push, red during it and green during
        the recovery, and a red marker joins the tip's positions at the push's start and end.
        ``obstacles``: as :meth:`show_obstacles` (e.g. the controller's ``obstacles_at``, so
        that moving obstacles move with the slider)."""
        self._add_motion(rollout_motion(rollout_result, self.robot.dof, name))
        return self if obstacles is None else self.show_obstacles(obstacles)

    def show_obstacles(self, obstacles) -> "Viewer":
        """Draw a :class:`~torchmanifold.Obstacles`: task-space spheres and boxes (red) with
        their clearance (translucent), per-query shapes following the selected query, or
        state-space points at the tip positions they put the robot in. Moving obstacles: a
        callable t -> Obstacles (as :class:`~torchmanifold.ManifoldController` takes them),
        drawn at the time of the shown frame (a rollout's recorded time; a plan's waypoint
        fraction 0 … 1), so that they move with the slider."""
        if not isinstance(obstacles, Obstacles) and not callable(obstacles):
            raise TypeError(f"obstacles: expected a tm.Obstacles or a callable t -> Obstacles, "
                            f"got {type(obstacles).__name__}")
        previous, self._obstacles = self._obstacles, obstacles
        try:
            self._draw_obstacles()
        except Exception:
            self._obstacles = previous           # the viewer keeps what it could draw
            raise
        return self

    def show_data(self, data, *, max_points: int = 20000) -> "Viewer":
        """Draw a :class:`~torchmanifold.SkillData`'s states (or (N, D) states) as the cloud of
        their tip positions, coloured by cost (blue low, yellow high); at most ``max_points``
        (evenly spaced) are drawn."""
        q = getattr(data, "q", data)
        q = np.asarray(q.detach().cpu().double() if hasattr(q, "detach") else q, np.float64)
        if q.ndim != 2 or q.shape[1] != self.robot.dof or q.shape[0] == 0:
            raise ValueError(f"data: expected a SkillData or (N, {self.robot.dof}) states, got "
                             f"shape {q.shape}")
        keep = np.unique(np.linspace(0, q.shape[0] - 1, min(max_points, q.shape[0])).astype(int))
        cost = getattr(data, "cost", None)
        colors = cost_colors(np.asarray(cost)[keep]) if cost is not None else \
            np.tile(np.array([[120, 120, 120]], np.uint8), (keep.size, 1))
        self.server.scene.add_point_cloud("/data/tips", tip_positions(self.robot, q[keep])
                                          .astype(np.float32), colors,
                                          point_size=0.012 * self._extent, point_shape="circle",
                                          precision="float32")
        return self

    def _add_motion(self, motion: Motion) -> "Viewer":
        with self._lock:
            links = self.geometry.links
            cache = {}
            for key, paths in (("path", motion.paths), ("baseline", motion.baseline)):
                if paths is None:
                    continue
                b, t, d = paths.shape
                T = link_poses(self.robot, paths.reshape(b * t, d), links).reshape(b, t, len(links), 4, 4)
                cache[key] = T
                cache[f"{key}_tip"] = tip_positions(self.robot, paths)
            self.motions[motion.name] = motion
            self._cache[motion.name] = cache
            self._add_traces(motion, cache)
            self._motion.options = tuple(self.motions)
            self._motion.value = motion.name
            self._select_motion(motion.name)
        return self

    def _add_traces(self, motion: Motion, cache: dict):
        scene, w = self.server.scene, 0.01 * self._extent
        for i in range(motion.num_queries):
            root = f"/traces/{motion.name}/{i}"
            seg = polyline(cache["path_tip"][i])
            if motion.push is None:
                scene.add_line_segments(f"{root}/path", seg, PLAN_COLOR, thickness=w)
            else:
                a, e = motion.push
                idx = np.arange(seg.shape[0])
                col = np.where((idx < a - 1)[:, None], BEFORE,
                               np.where((idx < max(e, a))[:, None], PUSH, AFTER))
                scene.add_line_segments(f"{root}/path", seg, np.repeat(col[:, None], 2, 1)
                                        .astype(np.uint8), thickness=w)
                ends = tip_positions(self.robot, motion.push_states[i])
                scene.add_line_segments(f"{root}/push", polyline(ends), PUSH, thickness=3 * w)
                scene.add_icosphere(f"{root}/push_end", radius=0.025 * self._extent,
                                    color=PUSH, position=ends[1])
            if "baseline_tip" in cache:
                scene.add_line_segments(f"{root}/baseline", polyline(cache["baseline_tip"][i]),
                                        BASE_COLOR, thickness=w)
            scene.add_icosphere(f"{root}/goal", radius=0.02 * self._extent, color=AFTER,
                                position=cache["path_tip"][i][-1])

    # -------------------------------------------------------------------------- drawing
    def _select_motion(self, name: str):
        if name not in self.motions:
            return
        with self._lock:
            m = self.motions[name]
            self._labels = {label: i for i, label in enumerate(m.labels)}
            self._query.options = tuple(m.labels)
            self._query.value = m.labels[0]
            self._slider.max = max(m.num_frames - 1, 1)
            self._slider.value = min(int(self._slider.value), m.num_frames - 1)
            self._draw()

    def _current(self):
        name = self._motion.value
        if name not in self.motions:
            return None, 0, 0
        m = self.motions[name]
        q = self._labels.get(self._query.value, 0)
        return m, q, min(int(self._slider.value), m.num_frames - 1)

    @staticmethod
    def _pose(frames: dict, T: np.ndarray):
        need("viser")
        from viser import transforms as vtf

        wxyz = vtf.SO3.from_matrix(T[:, :3, :3]).wxyz
        for k, h in enumerate(frames.values()):
            h.position, h.wxyz = T[k, :3, 3], wxyz[k]

    def _draw(self):
        with self._lock, self.server.atomic():
            m, q, t = self._current()
            if m is None:
                return
            cache = self._cache[m.name]
            self._pose(self._robot, cache["path"][q, t])
            ghost = "baseline" in cache and bool(self._show_base.value)
            for h in self._ghost.values():
                h.visible = ghost
            if ghost:
                self._pose(self._ghost, cache["baseline"][q, t])
            self._tip.visible, self._tip.position = True, cache["path_tip"][q, t]
            for name, other in self.motions.items():
                for i in range(other.num_queries):
                    handle = self.server.scene.get_handle_by_name(f"/traces/{name}/{i}")
                    if handle is not None:
                        handle.visible = name == m.name and i == q
            when = f", t = {m.times[t]:.2f} s" if m.times is not None else ""
            self._info.content = (f"**{m.name}**: {m.labels[q]}, frame {t + 1} of "
                                  f"{m.num_frames}{when}" + (f"; ghost: {m.baseline_name}"
                                                             if ghost else ""))
            if self._obstacles is not None and getattr(self, "_obstacle_key", None) != \
                    self._obstacle_time(m, q, t):
                self._draw_obstacles()

    def _obstacle_time(self, m, q: int, t: int) -> tuple:
        """What the drawn obstacles depend on: the query, and for moving ones the frame's time
        (a rollout's recorded time, else the waypoint's fraction of the path)."""
        if isinstance(self._obstacles, Obstacles) or m is None:
            return (q,)
        return (q, float(m.times[t]) if m.times is not None else t / max(1, m.num_frames - 1))

    def _draw_obstacles(self):
        m, q, t = self._current()
        self._obstacle_key = key = self._obstacle_time(m, q, t)
        obs = self._obstacles if isinstance(self._obstacles, Obstacles) else \
            self._obstacles(key[1] if len(key) > 1 else 0.0)
        scene = self.server.scene
        if not isinstance(obs, Obstacles):
            raise TypeError(f"obstacles: the callable returned {type(obs).__name__}, expected a "
                            f"tm.Obstacles")
        scene.remove_by_name("/obstacles")
        for s in obstacle_shapes(obs, self.robot, q, self._extent):
            scene.add_mesh_simple(f"/obstacles/{s.name}", s.vertices, s.faces, color=(210, 50, 50))
            if s.clearance is not None:
                c = s.clearance
                scene.add_mesh_simple(f"/obstacles/{c.name}", c.vertices, c.faces,
                                      color=(240, 120, 120), opacity=0.25)
        pts = obstacle_points(obs, self.robot, q)
        if pts is not None:
            scene.add_point_cloud("/obstacles/points", pts.astype(np.float32), (210, 50, 50),
                                  point_size=0.02 * self._extent, point_shape="circle",
                                  precision="float32")

    def set_frame(self, frame: int, *, motion: str | None = None, query: int | None = None):
        """Show one frame (what the slider does): ``frame`` in 0..T-1 of ``motion`` (default
        the selected one), query index ``query`` (default the selected one)."""
        with self._lock:
            if motion is not None:
                if motion not in self.motions:
                    raise ValueError(f"motion: expected one of {list(self.motions)}, got {motion!r}")
                if motion != self._motion.value:
                    self._motion.value = motion
                    self._select_motion(motion)
            m = self.motions.get(self._motion.value)
            if m is None:
                raise ValueError("motion: nothing shown yet (call show_path or show_rollout)")
            if query is not None:
                if not 0 <= int(query) < m.num_queries:
                    raise ValueError(f"query: expected 0..{m.num_queries - 1}, got {query!r}")
                self._query.value = m.labels[int(query)]
            if not 0 <= int(frame) < m.num_frames:
                raise ValueError(f"frame: expected 0..{m.num_frames - 1}, got {frame!r}")
            self._slider.value = int(frame)
            self._draw()

    def _play_loop(self):
        while not self._stop.is_set():
            speed = float(self._speed.value)
            if self._playing.value:
                with self._lock:
                    m, _, t = self._current()
                    if m is not None:
                        self._slider.value = (t + 1) % m.num_frames
                        self._draw()
            self._stop.wait(1.0 / max(speed, 1.0))

    # -------------------------------------------------------------------------- output
    def record(self, path: str | os.PathLike, *, motion: str | None = None,
               queries: Sequence[int] | None = None, fps: float | None = None) -> Path:
        """Write an offline recording of a motion: each query's frames one after another, at
        ``fps`` (default the viewer's), playable without Python: ``.html`` is a self-contained
        page (open it in a browser), ``.viser`` viser's recording file.

        Args:
            path: the file (``.html`` or ``.viser``); motion: default the selected one;
                queries: default all.

        Returns:
            The path written (atomically).

        Raises:
            ValueError: naming ``path`` (suffix), ``motion``, ``queries`` or ``fps``.
        """
        return write_recording(self, path, motion, queries, fps)

    def play(self, on: bool = True) -> None:
        """Start (or stop) playing the selected motion in the page."""
        self._playing.value = bool(on)

    def serve_forever(self) -> None:
        """Block until Ctrl-C (KeyboardInterrupt), then close the server."""
        try:
            while True:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            self.close()


    def __repr__(self) -> str:
        return (f"Viewer({self.robot.name!r}, {self.url}, {self.geometry.kind}, "
                f"motions={list(self.motions)})")
