"""Settings of :class:`~torchmanifold.ManifoldController` and the check that a model was learnt
for the skill and robot it controls."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..manifold.model import TangentSpaceModel


@dataclass(frozen=True)
class ControllerSettings:
    """Settings of :class:`ManifoldController`.

    Attributes:
        duration: seconds from start to goal of the plan made at :meth:`~ManifoldController.reset`.
        num_points: T waypoints of each planned geodesic.
        feedforward: weight of the reference velocity (1: full feedforward).
        tangent_gain: k_T, feedback gain along the manifold, 1/s.
        normal_gain: k_N, the off-manifold gain at the manifold, 1/s; K_M(q) = k_N (1 + δ/s).
        distance_scale: s in K_M (rad); None: the model's mean neighbour distance ℓ.
        replan_error: tracking error, in units of s, above which a trial counts as perturbed
            (projected and replanned).
        return_distance: manifold distance, in units of s, above which a perturbed trial first
            returns to its projection before following the new plan.
        return_tol: distance to the projection, in units of s, at which the return ends.
        min_duration: fraction of ``duration``: the shortest replanned motion.
        max_speed: optional limit on each trial's ||u|| (rad/s); None: none.
        projection_start: ``"last_tracked"`` (the state before the perturbation, §IV-C1) or
            ``"nearest"`` (the nearest training state).
        obstacle_inflation: >= 1: plans keep this multiple of the obstacle clearance.
        obstacle_check_every: the rest of the plan is checked against the obstacles every this
            many control steps.

    Raises:
        ValueError: naming the field: ``duration``, ``replan_error``, ``return_distance``,
            ``return_tol`` or ``min_duration`` not positive; a gain or ``feedforward``
            negative; ``num_points`` not an integer >= 2; ``distance_scale`` or ``max_speed``
            not positive (or None); ``obstacle_inflation`` < 1; ``obstacle_check_every`` not a
            positive integer; an unknown ``projection_start``.
    """

    duration: float = 1.0
    num_points: int = 20
    feedforward: float = 1.0
    tangent_gain: float = 5.0
    normal_gain: float = 20.0
    distance_scale: float | None = None
    replan_error: float = 0.6
    return_distance: float = 0.1
    return_tol: float = 0.05
    min_duration: float = 0.1
    max_speed: float | None = None
    projection_start: str = "last_tracked"
    obstacle_inflation: float = 1.5
    obstacle_check_every: int = 1

    def __post_init__(self):
        for name in ("duration", "replan_error", "return_distance", "return_tol", "min_duration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        for name in ("feedforward", "tangent_gain", "normal_gain"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a non-negative number, got {v!r}")
        if not isinstance(self.num_points, int) or self.num_points < 2:
            raise ValueError(f"num_points: expected an integer >= 2, got {self.num_points!r}")
        if self.distance_scale is not None and not self.distance_scale > 0:
            raise ValueError(f"distance_scale: expected a positive number or None, "
                             f"got {self.distance_scale!r}")
        if self.max_speed is not None and not self.max_speed > 0:
            raise ValueError(f"max_speed: expected a positive number or None, got {self.max_speed!r}")
        if not (isinstance(self.obstacle_inflation, (int, float))
                and math.isfinite(self.obstacle_inflation) and self.obstacle_inflation >= 1):
            raise ValueError(f"obstacle_inflation: expected a number >= 1, "
                             f"got {self.obstacle_inflation!r}")
        if not isinstance(self.obstacle_check_every, int) or self.obstacle_check_every < 1:
            raise ValueError(f"obstacle_check_every: expected a positive integer, "
                             f"got {self.obstacle_check_every!r}")
        if self.projection_start not in ("last_tracked", "nearest"):
            raise ValueError(f"projection_start: expected 'last_tracked' or 'nearest', "
                             f"got {self.projection_start!r}")


def check_model_for(model: TangentSpaceModel, skill=None, robot=None) -> None:
    """Check that ``model`` was learnt for ``skill`` / ``robot``: the state dimension D always,
    and the skill and robot names when the model's ``meta`` records them (models trained by the
    pipeline do; ``tm.fit_manifold`` models may not).

    Raises:
        ValueError: naming ``model``, when they do not match.
    """
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    meta = model.meta or {}
    if skill is not None:
        robot = skill.robot if robot is None else robot
        m_skill = meta.get("skill")
        if m_skill is not None and m_skill != skill.name:
            raise ValueError(f"model: learnt for skill {m_skill!r}, but the controller was given "
                             f"skill {skill.name!r}")
    if robot is not None:
        m_robot = meta.get("robot")
        if m_robot is not None and m_robot != robot.name:
            raise ValueError(f"model: learnt for robot {m_robot!r}, but the controller was given "
                             f"robot {robot.name!r}")
        if model.dim != robot.dof:
            raise ValueError(f"model: a model of a D={model.dim} state space cannot control "
                             f"robot {robot.name!r} with {robot.dof} joints")


__all__ = ["ControllerSettings", "check_model_for"]
