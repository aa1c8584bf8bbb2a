"""The ``viewer`` switches of ``train.py`` and ``plan.py`` (:class:`~.viewer_schema.ViewerConfig`):
a 3-D viewer of the run's scene, recorded to a file and/or served until Ctrl-C (the ``viz``
extra, imported only when a switch is on)."""
from __future__ import annotations

import logging
from pathlib import Path

from .schema import PipelineConfigError

log = logging.getLogger(__name__)


def requested(v) -> bool:
    """Whether the ``viewer`` block asks for a recording or a server."""
    return v is not None and bool(v.serve or v.record)


def check_viewer(v, has_robot: bool, what: str) -> None:
    """Before any work: a ``viewer`` switch needs a robot to draw and the ``viz`` extra.

    Raises:
        PipelineConfigError: naming ``viewer.serve`` / ``viewer.record`` when ``what`` (a
            demonstration skill) has no robot.
        MissingExtraError: the extra is not installed (the message names the install line).
    """
    if not requested(v):
        return
    if not has_robot:
        key = "viewer.serve" if v.serve else "viewer.record"
        raise PipelineConfigError(f"{key}: {what} has no robot to draw in the 3-D viewer; "
                                  f"drop the viewer switch")
    from ..viz._deps import need

    need("viser")


def open_viewer(v, robot):
    """A viewer of ``robot`` for the ``viewer`` block ``v`` (None: no switch on); the run
    checked the switch before any work (:func:`check_viewer`)."""
    if not requested(v):
        return None
    from ..viz import Viewer     # the viz extra, only when asked for

    return Viewer(robot, port=v.port, host=v.host)


def baseline_of(v, obstacles: bool) -> str | None:
    """``viewer.baseline`` as :meth:`~torchmanifold.viz.Viewer.show_path` takes it: ``auto``
    the plain geodesic around obstacles, else the straight line (as is ``unconstrained``
    without obstacles, whose plan has no plain geodesic); ``none`` no ghost."""
    if v.baseline == "none":
        return None
    if v.baseline == "auto" or (v.baseline == "unconstrained" and not obstacles):
        return "unconstrained" if obstacles else "straight"
    return v.baseline


def publish(viewer, v, summary: dict, what: str):
    """Write the recording (``viewer.record``, its path into ``summary["files"]``); the viewer
    to serve once the run's outputs are written (``viewer.serve``), else None (closed)."""
    if v.record:
        files = summary.setdefault("files", {})
        files["recording"] = str(viewer.record(Path(v.record).expanduser().resolve()))
        log.info("viewer: recording of %s written to %s", what, files["recording"])
    if not v.serve:
        viewer.close()
        return None
    return viewer


def serve(viewer, what: str) -> None:
    """Serve until Ctrl-C (then return normally: the run succeeded)."""
    if viewer is not None:
        print(f"viewer: serving {what} at {viewer.url} (Ctrl-C to stop)", flush=True)
        viewer.serve_forever()


__all__ = ["baseline_of", "check_viewer", "open_viewer", "publish", "requested", "serve"]
