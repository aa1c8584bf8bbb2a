"""The controller's obstacles, also moving ones (beyond the paper).

:class:`ObstacleWatch` holds the :class:`~torchmanifold.Obstacles` of a
:class:`~torchmanifold.ManifoldController` — or a callable ``obstacles(t)`` returning them at
time t — and gives what the controller needs of them: the obstacles its plans avoid (the
clearance inflated by ``obstacle_inflation``, a margin for the tracking error, for the trials
being planned), the robot's clearance at a state, and the trials whose rest of the plan has come
closer than the clearance × (1 + obstacle_inflation) / 2 on the continuous path
(:func:`torchmanifold.planning.obstacles.path_clearance`), which the controller replans.
"""
from __future__ import annotations

import torch

from ..planning.obstacles import Obstacles, path_clearance


def _spec(value, t: float) -> Obstacles:
    """The obstacles at time t of a spec or of a callable t -> spec, as :class:`Obstacles`."""
    if callable(value) and not isinstance(value, (Obstacles, torch.Tensor)):
        return Obstacles.of(value(float(t)), "obstacles(t)")
    return Obstacles.of(value)


class ObstacleWatch:
    """The obstacles of a controller (see the module docstring).

    Args:
        model: the controller's TangentSpaceModel; obstacles: :class:`Obstacles` (or a (M, D)
            tensor of state-space points), or a callable t -> Obstacles; inflation: the
            controller's ``obstacle_inflation`` (>= 1).

    Raises:
        TypeError: obstacles that are neither Obstacles, points nor a callable.
    """

    def __init__(self, model, obstacles, inflation: float):
        if not callable(obstacles) or isinstance(obstacles, torch.Tensor):
            obstacles = Obstacles.of(obstacles)
        self.model, self.inflation = model, float(inflation)
        self.obstacles = obstacles
        self.time = 0.0

    def at(self, t: float) -> Obstacles:
        """The obstacles at time t (the callable's value, or the current ones)."""
        return _spec(self.obstacles, t)

    def update(self, obstacles) -> None:
        """Replace the obstacles (Obstacles, points, or a callable t -> Obstacles)."""
        if obstacles is None:
            raise ValueError("obstacles: expected obstacles (give a far-away one to clear them)")
        if not callable(obstacles) or isinstance(obstacles, torch.Tensor):
            obstacles = Obstacles.of(obstacles)
        self.obstacles = obstacles

    def required(self, spec: Obstacles | None = None) -> float:
        """The clearance asked for (before the inflation): the spec's, else the default of its
        mode (fk: ``settings.margin``; points: the model's ``mean_nearest_distance``)."""
        spec = spec if spec is not None else self.at(self.time)
        if spec.clearance is not None:
            return float(spec.clearance)
        if spec.kind == "fk":
            return float(spec.settings.margin)
        return float(self.model.mean_nearest_distance)

    def for_plan(self, idx: torch.Tensor | None, t: float | None) -> Obstacles:
        """The obstacles a plan of the trials idx (None: all) at time t avoids: the clearance
        × inflation."""
        spec = self.at(self.time if t is None else t)
        spec = spec.replace(clearance=self.required(spec) * self.inflation)
        return spec if idx is None else spec.select(idx)

    def clearance_at(self, q: torch.Tensor, t: float) -> torch.Tensor:
        """(B, D) states at time t -> (B,) their clearance from the obstacles of time t
        (points: state units; fk: the robot's task-space distance; all links for a skill)."""
        return path_clearance(self.model, q[:, None], self.at(t))[1]

    def blocked(self, remaining: torch.Tensor, t: float) -> torch.Tensor:
        """(B, T, D) rests of the plans at time t -> (B,) bool: closer than the clearance ×
        (1 + inflation) / 2 to the obstacles of time t on the continuous path."""
        spec = self.at(t)
        trigger = self.required(spec) * (1.0 + self.inflation) / 2.0
        _, low, _ = path_clearance(self.model, remaining, spec.replace(clearance=trigger))
        return low < trigger


__all__ = ["ObstacleWatch"]
