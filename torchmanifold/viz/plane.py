"""A viewer of 2-D skills (LASA's handwriting, any demonstration skill of planar states), in the
plane z = 0 of the same browser scene as :class:`~.viewer.Viewer`: the demonstrations, the
learnt field, the planner's reproductions and a marker moving along each with the frame slider.

Shapes: N training states, B reproductions of L points, 2 coordinates.
"""
from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
import torch

from ._deps import need
from .recording import check_path, write_serialized
from .scene import polyline
from .served import ServedScene

DEMO_COLOR, FIELD_COLOR, MOTION_COLOR = (130, 130, 130), (60, 110, 200), (230, 120, 30)


def _plane(name: str, x) -> np.ndarray:
    """(..., 2) planar points -> (..., 3) float32 at z = 0."""
    a = np.asarray(x.detach().cpu().double() if torch.is_tensor(x) else x, np.float64)
    if a.shape[-1] != 2 or not np.isfinite(a).all():
        raise ValueError(f"{name}: expected finite planar points (..., 2), got shape {a.shape}")
    return np.concatenate([a, np.zeros(a.shape[:-1] + (1,))], -1).astype(np.float32)


class PlaneViewer(ServedScene):
    """Demonstrations, the learnt field and reproductions of a 2-D skill, served in a browser.

    Args:
        port: TCP port (None: a free one); host: the interface served on; fps: play speed.

    Attributes:
        server: the viser server; reproductions: (B, L, 3) the shown motions, or None.

    Raises:
        MissingExtraError: the ``viz`` extra is not installed.
    """

    def __init__(self, port: int | None = None, *, host: str = "127.0.0.1", fps: float = 20.0):
        viser = need("viser", "the plane viewer (torchmanifold.viz.PlaneViewer)")
        self._serve(viser, host, port)
        self.fps, self.reproductions, self._extent = float(fps), None, 1.0
        self._lock = threading.RLock()
        self._slider = self.server.gui.add_slider("frame", min=0, max=1, step=1, initial_value=0)
        self._playing = self.server.gui.add_checkbox("play", False)
        self._slider.on_update(lambda _: self._draw())
        self._markers = None
        self._start_player("plane-play")

    def show_demonstrations(self, data) -> "PlaneViewer":
        """The training data's demonstrations (a :class:`~torchmanifold.SkillData` of planar
        states with ``traj`` ids): one grey polyline each, and the view fitted to them."""
        pts = _plane("data", getattr(data, "q", data))
        traj = np.asarray(getattr(data, "traj", torch.zeros(len(pts))), dtype=np.int64)
        lo, hi = pts.min(0), pts.max(0)
        self._extent = float(np.linalg.norm(hi - lo)) or 1.0
        for k in np.unique(traj):
            self.server.scene.add_line_segments(f"/demonstrations/{k}", polyline(pts[traj == k]),
                                                DEMO_COLOR, thickness=0.004 * self._extent)
        centre = (lo + hi) / 2
        self.server.initial_camera.look_at = centre
        self.server.initial_camera.position = centre + np.array([0.0, 0.0, 1.5 * self._extent])
        return self

    def show_field(self, model, data, cells: int = 15) -> "PlaneViewer":
        """The learnt tangent field (a d = 1 model of 2-D states): unit directions on a
        ``cells`` × ``cells`` grid over the data's bounding box, as short blue segments."""
        q = torch.as_tensor(getattr(data, "q", data)).double()
        lo, hi = q.min(0).values, q.max(0).values
        axes = [torch.linspace(float(lo[i]), float(hi[i]), cells, dtype=torch.float64)
                for i in range(2)]
        grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
        with torch.no_grad():
            u = model.orthonormal_basis(grid.to(model.centres))[..., 0].double().cpu()
        half = 0.4 * float((hi - lo).max()) / cells * u
        seg = np.stack([_plane("field", grid - half), _plane("field", grid + half)], 1)
        self.server.scene.add_line_segments("/field", seg, FIELD_COLOR,
                                            thickness=0.003 * self._extent)
        return self

    def show_reproductions(self, generation) -> "PlaneViewer":
        """The planner's motions (a :class:`~torchmanifold.planning.demonstration.Generation`,
        or (B, L, 2) paths): an orange polyline each and a marker per motion that the frame
        slider moves along it."""
        paths = _plane("generation", getattr(generation, "trajectory", generation))
        paths = paths[None] if paths.ndim == 2 else paths
        with self._lock:
            self.reproductions = paths
            for b, p in enumerate(paths):
                self.server.scene.add_line_segments(f"/reproductions/{b}", polyline(p),
                                                    MOTION_COLOR, thickness=0.006 * self._extent)
            self._markers = self.server.scene.add_point_cloud(
                "/markers", paths[:, 0], MOTION_COLOR, point_size=0.02 * self._extent,
                point_shape="circle", precision="float32")
            self._slider.max = paths.shape[1] - 1
            self._slider.value = 0
        return self

    def set_frame(self, frame: int) -> None:
        """Move every marker to point ``frame`` (0 … L−1) of its motion (the slider's job)."""
        if self.reproductions is None:
            raise ValueError("frame: nothing shown yet (call show_reproductions)")
        if not 0 <= int(frame) < self.reproductions.shape[1]:
            raise ValueError(f"frame: expected 0..{self.reproductions.shape[1] - 1}, got {frame!r}")
        self._slider.value = int(frame)
        self._draw()

    def _draw(self) -> None:
        with self._lock:
            if self.reproductions is not None and self._markers is not None:
                self._markers.points = self.reproductions[:, int(self._slider.value)]

    def _play_loop(self) -> None:
        while not self._stop.wait(1.0 / self.fps):
            if self._playing.value and self.reproductions is not None:
                self._slider.value = (int(self._slider.value) + 1) % self.reproductions.shape[1]

    def record(self, path: str | os.PathLike) -> Path:
        """Write the reproductions' animation as an offline recording (``.html``: a page that
        plays without Python; ``.viser``), atomically; returns the path."""
        path = check_path(path)
        if self.reproductions is None:
            raise ValueError("path: nothing to record (call show_reproductions first)")
        with self._lock:
            serializer = self.server.get_scene_serializer()
            for t in range(self.reproductions.shape[1]):
                self.set_frame(t)
                serializer.insert_sleep(1.0 / self.fps)
        return write_serialized(path, serializer)



__all__ = ["PlaneViewer"]
