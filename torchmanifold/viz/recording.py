"""Offline recordings of a viewer's motion (:meth:`~.viewer.Viewer.record`): each query's
frames one after another, written as viser's scene serializer plays them back."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

#: the recording formats: a self-contained page, viser's recording file
RECORD_SUFFIXES = (".html", ".viser")


def check_path(path: str | os.PathLike) -> Path:
    """A recording's file: ``.html`` or ``.viser`` (ValueError naming ``path`` otherwise)."""
    path = Path(path)
    if path.suffix.lower() not in RECORD_SUFFIXES:
        raise ValueError(f"path: expected a file ending in {' or '.join(RECORD_SUFFIXES)}, "
                         f"got {str(path)!r}")
    return path


def write_serialized(path: Path, serializer) -> Path:
    """Write a viser scene serializer's recording to ``path`` (a page for ``.html``, viser's
    file for ``.viser``), atomically (a temporary file renamed); returns the path."""
    data = serializer.as_html().encode() if path.suffix.lower() == ".html" else \
        serializer.serialize()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    return path


def write_recording(viewer, path: str | os.PathLike, motion: str | None,
                    queries: Sequence[int] | None, fps: float | None) -> Path:
    """:meth:`~.viewer.Viewer.record` of ``viewer`` (see there): the path written, atomically."""
    path = check_path(path)
    fps = viewer.fps if fps is None else fps
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 240:
        raise ValueError(f"fps: expected a number in (0, 240], got {fps!r}")
    with viewer._lock:
        playing, viewer._playing.value = viewer._playing.value, False
        viewer.set_frame(0, motion=motion)
        m, q0, _ = viewer._current()
        queries = range(m.num_queries) if queries is None else [int(i) for i in queries]
        if not queries or not all(0 <= i < m.num_queries for i in queries):
            raise ValueError(f"queries: expected indices in 0..{m.num_queries - 1}, got "
                             f"{list(queries)!r}")
        serializer = viewer.server.get_scene_serializer()
        for i in queries:
            for t in range(m.num_frames):
                viewer.set_frame(t, query=i)
                serializer.insert_sleep(1.0 / fps)
        viewer.set_frame(0, query=q0)
        viewer._playing.value = playing
    return write_serialized(path, serializer)


__all__ = ["RECORD_SUFFIXES", "check_path", "write_recording", "write_serialized"]
