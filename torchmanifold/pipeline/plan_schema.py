"""Structured configs of ``plan.py``'s own blocks (``queries``, ``geodesic``, ``obstacles``,
``obstacle``) and :class:`PlanConfig`, the primary config of ``configs/plan.yaml``: the training
config (:class:`.schema.TrainConfig`, used when there is no checkpoint) and the planner's
settings. ``geodesic`` and ``obstacle`` are derived from the library's settings dataclasses
(:func:`~torchmanifold.skills.schema.overrides_of`), so they name exactly their fields."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, List, Optional

from omegaconf import MISSING

from ..planning import GeodesicSettings
from ..planning.obstacles import ObstacleSettings
from ..skills.schema import overrides_of
from .schema import TrainConfig, _choice, _positive_int
from .viewer_schema import ViewerConfig

__all__ = ["QueriesConfig", "ObstacleShapeConfig", "GeodesicOverrides", "ObstacleOverrides",
           "ViewerConfig", "PlanConfig", "MODES"]


MODES = ("random", "targets", "states")


@dataclass
class QueriesConfig:
    """``queries``: the start/goal pairs planned.

    Attributes:
        mode: ``random`` (n pairs of oracle solutions for targets drawn by the skill's sampler),
            ``targets`` (task-space start/goal targets, solved by the oracle) or ``states``
            (joint states, radians).
        n: queries (random).
        seed: seed of the sampled targets and of the oracle's random starts.
        start, goal: targets / states: a list of m (or D) numbers, or a list of such lists.
    """

    mode: str = "random"
    n: int = 10
    seed: int = 0
    start: Any = None
    goal: Any = None

    def __post_init__(self):
        _choice("queries.mode", self.mode, MODES)
        if self.mode == "random":
            _positive_int("queries.n", self.n)
            if self.start is not None or self.goal is not None:
                raise ValueError(
                    "queries.start/queries.goal are set but queries.mode=random samples its "
                    "own; use queries.mode=targets for task-space targets or "
                    "queries.mode=states for joint states")


@dataclass
class ObstacleShapeConfig:
    """One entry of ``obstacles`` (in the skill's task space, m numbers per point).

    Attributes:
        type: ``sphere`` (``center``, ``radius``) or ``box`` (``center``, ``half_extents``).
        center: the centre (m,).
        radius: sphere: its radius.
        half_extents: box: its half extents (m,).
    """

    type: str = MISSING
    center: List[float] = MISSING
    radius: Optional[float] = None
    half_extents: Optional[List[float]] = None

    def __post_init__(self):
        _choice("obstacles[].type", self.type, ("sphere", "box"))
        need, other = (("radius", "half_extents") if self.type == "sphere"
                       else ("half_extents", "radius"))
        if getattr(self, need) is None or getattr(self, other) is not None:
            raise ValueError(f"obstacles[]: a {self.type} takes center and {need}, got "
                             f"radius={self.radius!r}, half_extents={self.half_extents!r}")


#: ``geodesic``: tm.GeodesicSettings fields but num_points (null: the library's default)
GeodesicOverrides = overrides_of(GeodesicSettings, exclude=("num_points",),
                                 name="GeodesicOverrides")
#: ``obstacle``: tm ObstacleSettings fields (null: the library's default)
ObstacleOverrides = overrides_of(ObstacleSettings, name="ObstacleOverrides")


@dataclass
class PlanConfig(TrainConfig):
    """The primary config of ``plan.py`` (``configs/plan.yaml``): the training config (used when
    there is no checkpoint) and the planner's settings.

    Attributes:
        checkpoint: a model.pt written by train.py, or a run dir holding checkpoints/model.pt;
            null: train one first.
        queries: :class:`QueriesConfig`.
        num_points: T waypoints per path, endpoints included (>= 2).
        geodesic: overrides of tm.GeodesicSettings (:data:`GeodesicOverrides`).
        duration: seconds per path of the minimum-jerk time parameterisation; null: none.
        time_samples: S samples of states and velocities (>= 2).
        obstacles: task-space obstacles (Algorithm 2, §IV-B), :class:`ObstacleShapeConfig`.
        obstacle_mode: ``points`` (shapes sampled and mapped onto the manifold) or ``fk``
            (signed distance of the tip through forward kinematics).
        obstacle: overrides of ObstacleSettings (:data:`ObstacleOverrides`).
        figure: write paths.png (and log it to TensorBoard).
        viewer: :class:`ViewerConfig` (serve or record the plan in the 3-D viewer; the
            training config's block).
    """

    task_name: str = "plan"
    checkpoint: Optional[str] = None
    queries: QueriesConfig = field(default_factory=QueriesConfig)
    num_points: int = 20
    geodesic: GeodesicOverrides = field(default_factory=GeodesicOverrides)
    duration: Optional[float] = 2.0
    time_samples: int = 50
    obstacles: List[ObstacleShapeConfig] = field(default_factory=list)
    obstacle_mode: str = "points"
    obstacle: ObstacleOverrides = field(default_factory=ObstacleOverrides)
    figure: bool = True

    def __post_init__(self):
        if self.num_points < 2:
            raise ValueError(f"num_points: expected an integer >= 2, got {self.num_points!r}")
        if self.duration is not None and not (self.duration > 0 and math.isfinite(self.duration)):
            raise ValueError(f"duration: expected a positive number of seconds (or null for no "
                             f"time parameterisation), got {self.duration!r}")
        if self.time_samples < 2:
            raise ValueError(f"time_samples: expected an integer >= 2, got {self.time_samples!r}")
        _choice("obstacle_mode", self.obstacle_mode, ("points", "fk"))
