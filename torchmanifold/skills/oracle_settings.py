"""The oracle's settings (:func:`~.oracle.solve_batch`), checked when they are built."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class OracleSettings:
    """Settings of :func:`solve_batch`.

    Attributes:
        starts: random starts per target (besides the given initial guesses).
        max_iter: SQP iterations at most.
        residual_tol: a start is feasible when ||f(q) − x|| <= residual_tol (the paper's 1e-6).
        stationarity_tol: converged when the reduced gradient's norm is below it (relative to
            1 + |∇J|).
        tie_tol: two distinct optima tie when their costs differ by less than
            tie_tol · (1 + |J|).
        distinct_tol: optima closer than this (joint-space norm) are the same optimum.
        line_search_steps: trial step sizes 1, 1/2, ..., 2^-(n-1).
        neighbour_starts: second-pass starts per target from its nearest solved targets' optima.

    Raises:
        ValueError: at construction, a count that is not an integer (``starts`` and
            ``neighbour_starts`` >= 0, ``max_iter`` and ``line_search_steps`` >= 1) or a
            tolerance that is not a positive number, naming the field.
    """

    starts: int = 16
    max_iter: int = 100
    residual_tol: float = 1e-6
    stationarity_tol: float = 1e-8
    tie_tol: float = 1e-4
    distinct_tol: float = 1e-3
    line_search_steps: int = 12
    neighbour_starts: int = 4

    def __post_init__(self):
        for name, low in (("starts", 0), ("neighbour_starts", 0), ("max_iter", 1),
                          ("line_search_steps", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
        for name in ("residual_tol", "stationarity_tol", "tie_tol", "distinct_tol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ValueError(f"{name}: expected a positive number, got {value!r}")


__all__ = ["OracleSettings"]
