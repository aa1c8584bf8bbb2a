"""The settings and the result of :class:`~.demonstration.DemonstrationPlanner` (§VIII-D)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .arrival import reason_names
from .trajectory import Trajectory

METHODS = ("walk", "graph")


@dataclass(frozen=True)
class GenerationSettings:
    """Settings of :class:`DemonstrationPlanner`.

    Attributes:
        num_points: T waypoints of the on-manifold part (>= 3).
        method: ``"walk"`` (along the learnt tangent field; d = 1 only) or ``"graph"``
            (demonstration replay through the neighbourhood graph); see :mod:`.demonstration`.
        neighbours: k of the knn links between demonstrations in the planner's graph (grown
            until connected); temporal links along each demonstration are always there.
        radius: a radius graph grown from this radius instead of knn (None: knn) — e.g. the
            graph the model was fitted on.
        cross_weight: factor on the length of links between different demonstrations in the
            shortest-path search (> 1 prefers following a demonstration to hopping across).
        max_iter: ``"graph"`` only: iterations of the geodesic optimisation from the graph path
            (0, the default: the graph path itself; see :mod:`.demonstration`).
        trust: largest move of a waypoint per iteration, as a fraction of the path's mean
            segment length (``optimise_path``'s ``trust``).
        tol: converged when no waypoint moves by more than tol × the mean segment length.
        length_steps: take the err_length steps (False: only the err_M steps, which move the
            path onto the learnt tangent spaces without shortening it).
        projection_iter: iterations of the projection of a new start (goal) at most. Most
            converge in 2–5; the few that do not (they creep along a leaf of an inexact field,
            e.g. 3 of 18 Snake starts) are on the manifold after every iteration, so the motion
            starts from where they got — 10 keeps generation fast (a 30-iteration cap moves
            those ends by < 1 % of the extent).
        projection_tol: its tolerance, relative to the data's mean neighbour distance ℓ (an
            absolute tolerance would be scale-dependent: LASA is in mm, pick_place in m).
        step: ``"walk"``: step length as a fraction of ℓ, in (0, 1].
        join_radius: ``"walk"``: a walk also stops where its distance to the target starts
            growing within this many ℓ of it (>= 1); it always stops within ℓ.
        step_cap: ``"walk"``: at most this many times the longest demonstration's length in
            steps (>= 1); a walk still going then has failed (see ``recover``).
        support: ``"walk"``: the support radius in ℓ (> 0): a walk farther than this from every
            training state has left the data's support; a new start's projection moves at most
            this far along its nearest training state's tangent.
        recover: ``"walk"``: continue a failed walk from its safe state along the
            demonstrations to the target (False: end there, not converged).
        blend: ``"walk"`` :meth:`~.demonstration.DemonstrationPlanner.from_start` only: 0 (the
            default) projects a new start from its nearest training state; > 0 blends the walks
            along every demonstration from its training state nearest the start, with Gaussian
            weights of this width in units of the demonstrations' spread
            (``DemonstrationPlanner.spread``; 1.0: a start one spread from a demonstration
            weighs it e⁻¹ of one on it; :mod:`.blend`).
        min_speed: the time law's least speed, as a fraction of the demonstrations' median
            speed (> 0; the demonstrations rest at their ends).
    """

    num_points: int = 50
    method: str = "walk"
    neighbours: int = 1
    radius: float | None = None
    cross_weight: float = 1.0
    max_iter: int = 0
    trust: float = 0.2
    tol: float = 1e-4
    length_steps: bool = True
    projection_iter: int = 10
    projection_tol: float = 1e-4
    step: float = 1.0
    join_radius: float = 2.0
    step_cap: float = 3.0
    support: float = 3.0
    recover: bool = True
    blend: float = 0.0
    min_speed: float = 0.05

    def __post_init__(self):
        if not isinstance(self.num_points, int) or self.num_points < 3:
            raise ValueError(f"num_points: expected an integer >= 3, got {self.num_points!r}")
        if self.method not in METHODS:
            raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {self.method!r}")
        if not isinstance(self.neighbours, int) or self.neighbours < 1:
            raise ValueError(f"neighbours: expected a positive integer, got {self.neighbours!r}")
        if not isinstance(self.max_iter, int) or self.max_iter < 0:
            raise ValueError(f"max_iter: expected a non-negative integer, got {self.max_iter!r}")
        if not self.trust > 0:
            raise ValueError(f"trust: expected a positive number, got {self.trust!r}")
        if not self.cross_weight >= 1:
            raise ValueError(f"cross_weight: expected a factor >= 1, got {self.cross_weight!r}")
        if not self.tol > 0:
            raise ValueError(f"tol: expected a positive number, got {self.tol!r}")
        if not isinstance(self.projection_iter, int) or self.projection_iter < 1:
            raise ValueError(f"projection_iter: expected a positive integer, "
                             f"got {self.projection_iter!r}")
        if not self.projection_tol > 0:
            raise ValueError(f"projection_tol: expected a positive number, "
                             f"got {self.projection_tol!r}")
        if not 0 < self.step <= 1:
            raise ValueError(f"step: expected 0 < step <= 1, got {self.step!r}")
        if not self.join_radius >= 1:
            raise ValueError(f"join_radius: expected a number >= 1, got {self.join_radius!r}")
        if not self.step_cap >= 1:
            raise ValueError(f"step_cap: expected a number >= 1, got {self.step_cap!r}")
        if not self.support > 0:
            raise ValueError(f"support: expected a positive number, got {self.support!r}")
        if not isinstance(self.recover, bool):
            raise ValueError(f"recover: expected a bool, got {self.recover!r}")
        if not self.blend >= 0:
            raise ValueError(f"blend: expected a width >= 0 (0: no blend), got {self.blend!r}")
        if not self.min_speed > 0:
            raise ValueError(f"min_speed: expected a positive number, got {self.min_speed!r}")


@dataclass
class Generation:
    """Generated motions, per query.

    Attributes:
        trajectory: (B, T + 1, D) the whole motion (untimed waypoints; the name is kept): for a
            new start [start, on-manifold path from its projection to the goal]; for a new goal
            [on-manifold path from the start to the goal's projection, goal]. A walk that failed
            ends at its safe state unless it was recovered.
        geodesic: (B, T, D) the on-manifold part.
        projected: (B, D) the projected start (or goal).
        projection_distance: (B,) how far the projection moved it (the manifold distance).
        converged: (B,) bool: the motion reached its target (by the walk, or by the recovery
            of a failed walk; for ``"graph"`` the geodesic optimisation converged), and the
            projection converged.
        iterations: (B,) steps of the walk (optimisation iterations for ``"graph"``).
        manifold_error: (B,) the share of the geodesic's segments off the tangent spaces.
        length: (B,) length of the whole motion.
        timed: the whole motion as a :class:`~.trajectory.Trajectory` timed from the
            demonstrations' speed (``times`` (B, T + 1)), or None when the planner was given no
            ``speed``.
        status: (B,) int64 codes of :attr:`reason` (0: the walk arrived).
    """

    trajectory: torch.Tensor
    geodesic: torch.Tensor
    projected: torch.Tensor
    projection_distance: torch.Tensor
    converged: torch.Tensor
    iterations: torch.Tensor
    manifold_error: torch.Tensor
    length: torch.Tensor
    timed: Trajectory | None = None
    status: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.trajectory.shape[0]

    @property
    def reason(self) -> list[str]:
        """Per query why the walk stopped: "arrived", or why it failed ("left the support",
        "oscillation", "max iterations"; then ``converged`` says whether it was recovered)."""
        if self.status is None:
            return ["arrived"] * len(self)
        return reason_names(self.status)


__all__ = ["Generation", "GenerationSettings", "METHODS"]
