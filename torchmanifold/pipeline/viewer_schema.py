"""The ``viewer`` block of the ``train`` and ``plan`` configs (:class:`ViewerConfig`; the switches
themselves: :mod:`.viewer`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

#: the ghosts ``viewer.baseline`` may name
VIEWER_BASELINES = ("auto", "straight", "initial", "unconstrained", "oracle", "none")


@dataclass
class ViewerConfig:
    """``viewer``: the browser 3-D viewer (the ``viz`` extra), off by default: of the plan
    (``plan.py``), of the fitted skill's training data (``train.py``).

    Attributes:
        serve: serve the scene at a printed URL until Ctrl-C (after the outputs are written).
        port: its TCP port; null: a free one.
        host: the interface served on (``0.0.0.0`` for other machines).
        record: write an offline recording (of every query) to this file (``.html``: a page
            that plays without Python; ``.viser``: viser's recording file), without blocking;
            a relative path is taken from the working directory.
        baseline: the ghost beside each geodesic: ``auto`` (the plain geodesic when there are
            obstacles, else the straight line in joint space), ``straight``, ``initial``
            (Algorithm 1's path), ``unconstrained``, ``oracle`` (the oracle's optimum at each
            waypoint's task point) or ``none``.
    """

    serve: bool = False
    port: Optional[int] = None
    host: str = "127.0.0.1"
    record: Optional[str] = None
    baseline: str = "auto"

    def __post_init__(self):
        if self.port is not None and not 1 <= self.port <= 65535:
            raise ValueError(f"viewer.port: expected a TCP port 1..65535 or null (a free "
                             f"one), got {self.port!r}")
        if self.baseline not in VIEWER_BASELINES:
            raise ValueError(f"viewer.baseline: expected one of {VIEWER_BASELINES}, got "
                             f"{self.baseline!r}")
        if self.record is not None and not str(self.record).lower().endswith((".html", ".viser")):
            raise ValueError(f"viewer.record: expected a file ending in .html or .viser, got "
                             f"{self.record!r}")


__all__ = ["VIEWER_BASELINES", "ViewerConfig"]
