"""Settings of the obstacle solver: Algorithm 2's spring system, the detour smoothing after it
and the free-graph retry (:mod:`.solver`). The clearance itself is part of the obstacles
(:class:`~.spec.Obstacles`), not of these settings."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ObstacleSettings:
    """Settings of the constrained geodesic (Algorithm 2 and the smoothing after it).

    Attributes:
        beta: β > 1: the obstacle term acts within βr of an obstacle point (points mode) or
            within β × margin of a shape (fk mode), and a path is clear at r (margin) — the
            term fades to 0 at its range, so clearing needs the range beyond the clearance.
        step: γ, the step along the projected mean force, in (0, 1].
        max_iter: Algorithm 2 iterations at most.
        smoothing: w in [0, 1], Algorithm 2's curvature-smoothing step (0: none).
        tol: a query stops when no waypoint moves by more than tol × its mean segment length.
        rest_length: L of the springs: None, each path's current mean segment length (the springs
            then keep the waypoints evenly spaced without pulling the path back through the
            obstacle); a number: a fixed L (the paper uses ℓ).
        margin: fk mode: the clearance (task units) the robot keeps from every shape when
            :attr:`Obstacles.clearance <.spec.Obstacles.clearance>` is None.
        retraction_steps: Gauss–Newton steps on err_M after each update.
        sideways: keep only the obstacle term's part across the path (within the tangent
            space). Its part along the path only bunches the waypoints up on either side of an
            obstacle — one long segment across it — against the springs; the paper keeps it.
        one_side: with ``sideways``, flip the pushes that point against the sum of a query's
            pushes, so that the whole path goes round the obstacle on one side.
        num_samples: task-space shapes in points mode: samples per shape (its surface and
            interior) mapped onto the manifold.
        seed: seed of those samples.
        smooth_iter: iterations of the detour smoothing (:mod:`.detours`) at most; 0: none.
        smooth_acceleration: w, the weight of the discrete acceleration against err_length.
        smooth_penalty: μ, the weight of the clearance penalty.
        smooth_buffer: η, the penalty starts at (1 + η) × the clearance.
        smooth_task_turn: w_x, the weight of the task-space turn (:mod:`.detours`) where the
            call has a task map (``task=``: the skill's task point); 0: joint space only.
        resolution: fk mode: a robot point moves at most resolution / 2 between two poses
            checked along a segment (task units); None: max(margin, 1e-3) / 2.
        free_graph: a query whose detour does not come clear is planned again from the
            shortest path over the free training states (:mod:`.free_graph`), relaxed by
            Algorithm 2 and the smoothing; the better of the two is kept.
        graph_neighbours: k of that graph (and of the start's and goal's links into it).

    Raises:
        ValueError: naming the field: ``beta`` <= 1, ``step`` outside (0, 1], ``smoothing``
            outside [0, 1], ``tol`` <= 0; ``max_iter``, ``retraction_steps``, ``seed`` or
            ``smooth_iter`` not a non-negative integer, ``num_samples`` or ``graph_neighbours``
            not a positive integer; ``resolution`` or ``rest_length`` not positive (or None);
            ``margin`` or a ``smooth_*`` weight negative (``smooth_penalty`` must be positive
            when ``smooth_iter`` > 0); ``free_graph`` not a bool.
    """

    beta: float = 2.0
    step: float = 0.5
    max_iter: int = 300
    smoothing: float = 0.3
    tol: float = 1e-6
    rest_length: float | None = None
    margin: float = 0.01
    retraction_steps: int = 1
    sideways: bool = True
    one_side: bool = True
    num_samples: int = 200
    seed: int = 0
    smooth_iter: int = 100
    smooth_acceleration: float = 0.05
    smooth_penalty: float = 100.0
    smooth_buffer: float = 0.05
    smooth_task_turn: float = 0.05
    resolution: float | None = None
    free_graph: bool = True
    graph_neighbours: int = 6

    def __post_init__(self):
        if not (isinstance(self.beta, (int, float)) and self.beta > 1 and math.isfinite(self.beta)):
            raise ValueError(f"beta: expected a number > 1 (the obstacle range is βr, β ∈ (1, ∞)), "
                             f"got {self.beta!r}")
        if not (isinstance(self.step, (int, float)) and 0 < self.step <= 1):
            raise ValueError(f"step: expected 0 < step <= 1, got {self.step!r}")
        if not isinstance(self.free_graph, bool):
            raise ValueError(f"free_graph: expected a bool, got {self.free_graph!r}")
        k = self.graph_neighbours
        if not (isinstance(k, int) and not isinstance(k, bool) and k >= 1):
            raise ValueError(f"graph_neighbours: expected a positive integer, got "
                             f"{self.graph_neighbours!r}")
        for name in ("max_iter", "retraction_steps", "num_samples", "seed", "smooth_iter"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
        if self.num_samples < 1:
            raise ValueError(f"num_samples: expected a positive integer, got {self.num_samples!r}")
        if not (isinstance(self.smoothing, (int, float)) and 0 <= self.smoothing <= 1):
            raise ValueError(f"smoothing: expected 0 <= smoothing <= 1, got {self.smoothing!r}")
        if not (isinstance(self.tol, (int, float)) and self.tol > 0):
            raise ValueError(f"tol: expected a positive number, got {self.tol!r}")
        if self.resolution is not None and not (isinstance(self.resolution, (int, float))
                                                and self.resolution > 0
                                                and math.isfinite(self.resolution)):
            raise ValueError(f"resolution: expected None or a positive number, "
                             f"got {self.resolution!r}")
        if self.rest_length is not None and not (isinstance(self.rest_length, (int, float))
                                                 and self.rest_length > 0):
            raise ValueError(f"rest_length: expected None or a positive number, "
                             f"got {self.rest_length!r}")
        for name in ("margin", "smooth_acceleration", "smooth_penalty", "smooth_buffer",
                     "smooth_task_turn"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name}: expected a non-negative number, got {value!r}")
        if self.smooth_iter > 0 and self.smooth_penalty <= 0:
            raise ValueError("smooth_penalty: expected a positive number when smooth_iter > 0")


__all__ = ["ObstacleSettings"]
