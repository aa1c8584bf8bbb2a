"""The geometry of NAO's walking steps (§VII-A): random step plans and the task targets of
their two phases, the swing and the weight shift, in the stance sole's frame (metres).

A step goes from a random start to a random goal on the ground: its swing phase is
``POINTS_PER_PHASE`` poses whose swing foot follows the straight line start → goal raised by
apex · sin(π s); its weight shift holds the swing foot at the goal while the pelvis moves evenly
from over the stance sole to over the new one (:mod:`.nao` solves the poses).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..robots import load_robot
from ..robots.nao import sole_polygon

__all__ = ["POINTS_PER_PHASE", "APEX", "StepPlan", "other_sole", "phase_points", "swing_targets",
           "shift_targets", "step_plans", "plan_of"]

POINTS_PER_PHASE = 10
APEX = (0.01, 0.04)              # swing apex height range (m)
# step start and goal boxes for the left swing foot in the right sole's frame (m); the right
# foot's are mirrored in y. Steps of up to 12 cm (the paper samples mostly up to 10 cm).
START_X, GOAL_X, STEP_Y = (-0.05, 0.01), (0.01, 0.07), (0.08, 0.115)


def other_sole(sole: str) -> str:
    return "r_sole" if sole == "l_sole" else "l_sole"


@dataclass
class StepPlan:
    """S random steps of one swing leg, in the stance sole frame (metres).

    Attributes:
        start, goal: (S, 3) swing foot start and goal on the ground (z = 0).
        apex: (S,) swing apex height.
        swing: (S, T, 3) swing foot targets of the swing phase (T = 10).
        shift: (S, T, 5) weight-shift targets: swing foot (at the goal) and pelvis xy.
    """

    start: torch.Tensor
    goal: torch.Tensor
    apex: torch.Tensor
    swing: torch.Tensor
    shift: torch.Tensor

    def __len__(self) -> int:
        return self.start.shape[0]

    def subset(self, index) -> "StepPlan":
        return StepPlan(*(getattr(self, f)[index] for f in StepPlan.__dataclass_fields__))


def phase_points(t: int = POINTS_PER_PHASE, dtype=torch.float64) -> torch.Tensor:
    """(T,) the phase s_i = i / (T − 1)."""
    return torch.linspace(0.0, 1.0, t, dtype=dtype)


def swing_targets(start: torch.Tensor, goal: torch.Tensor, apex: torch.Tensor,
                  t: int = POINTS_PER_PHASE) -> torch.Tensor:
    """Swing foot path: the straight line start → goal raised by apex · sin(π s).

    Args:
        start, goal: (S, 3) on the ground; apex: (S,); t: T points.

    Returns:
        (S, T, 3).
    """
    s = phase_points(t, start.dtype)
    line = start[:, None] + s[None, :, None] * (goal - start)[:, None]
    lift = apex[:, None] * torch.sin(math.pi * s)[None]
    return line + torch.stack([torch.zeros_like(lift), torch.zeros_like(lift), lift], -1)


def shift_targets(goal: torch.Tensor, stance_centre: torch.Tensor, swing_centre: torch.Tensor,
                  t: int = POINTS_PER_PHASE) -> torch.Tensor:
    """Weight shift: the swing foot at the goal, the pelvis moving from over the stance sole's
    polygon centre to over the new stance sole's (the goal plus its own polygon centre).

    Args:
        goal: (S, 3); stance_centre, swing_centre: (2,) polygon centres in their soles' frames.

    Returns:
        (S, T, 5): swing foot xyz, pelvis xy.
    """
    s = phase_points(t, goal.dtype)[None, :, None]
    a = stance_centre.to(goal)[None, None]
    b = goal[:, None, :2] + swing_centre.to(goal)[None, None]
    pelvis = a + s * (b - a)
    return torch.cat([goal[:, None].expand(-1, t, -1), pelvis], -1)


def step_plans(n: int, swing: str, generator: torch.Generator | None = None,
               robot=None) -> StepPlan:
    """n random steps of the ``swing`` foot (``"l_sole"`` or ``"r_sole"``).

    Starts x ∈ [−5, 1] cm, goals x ∈ [1, 7] cm, both at a lateral distance |y| ∈ [8, 11.5] cm
    from the stance sole, apex ∈ [1, 4] cm.

    Returns:
        :class:`StepPlan` with S = n.
    """
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    if swing not in ("l_sole", "r_sole"):
        raise ValueError(f"swing: expected 'l_sole' or 'r_sole', got {swing!r}")
    robot = robot or load_robot("nao")
    u = torch.rand(n, 5, generator=generator, dtype=torch.float64)
    side = 1.0 if swing == "l_sole" else -1.0

    def span(v, lo_hi):
        return lo_hi[0] + v * (lo_hi[1] - lo_hi[0])

    zero = torch.zeros(n, dtype=torch.float64)
    start = torch.stack([span(u[:, 0], START_X), side * span(u[:, 1], STEP_Y), zero], -1)
    goal = torch.stack([span(u[:, 2], GOAL_X), side * span(u[:, 3], STEP_Y), zero], -1)
    return plan_of(start, goal, span(u[:, 4], APEX), swing, robot)


def plan_of(start: torch.Tensor, goal: torch.Tensor, apex: torch.Tensor, swing: str,
            robot) -> StepPlan:
    """The :class:`StepPlan` of steps (S, 3) start → (S, 3) goal with (S,) apex heights of the
    ``swing`` foot: both phases' targets."""
    shift = shift_targets(goal, sole_polygon(robot, other_sole(swing)).mean(0),
                          sole_polygon(robot, swing).mean(0))
    return StepPlan(start, goal, apex, swing_targets(start, goal, apex), shift)
