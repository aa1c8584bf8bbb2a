"""The solver registry: a name -> ``fit(problem, settings) -> ((R, D, d, K) Θ, FitHistory)``.

``"als"`` (:mod:`.als`, the default) and ``"autograd"`` (:mod:`.autograd`) are registered; a user
adds their own with :func:`register_solver` and selects it by name
(``fit_manifold(..., solver=name)``, ``model.solver=name``). A solver receives the prepared
:class:`~torchmanifold.manifold.problem.FitProblem` (Θ0 of every restart included) and returns Θ of
every restart; the restart kept is ``history.best``.
"""
from __future__ import annotations

from typing import Callable

from . import als, autograd

SOLVERS: dict[str, Callable] = {"als": als.fit, "autograd": autograd.fit}


def register_solver(name: str, fit: Callable, *, replace: bool = False) -> None:
    """Register ``fit(problem, settings) -> (theta (R, D, d, K), FitHistory)`` under ``name``.

    Raises:
        ValueError: an empty name, a fit that is not callable, or a name already taken (unless
            ``replace``).
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name: expected a non-empty string, got {name!r}")
    if not callable(fit):
        raise ValueError(f"fit: expected a callable fit(problem, settings), got {fit!r}")
    if name in SOLVERS and not replace:
        raise ValueError(f"name: solver {name!r} is already registered (replace=True to "
                         f"replace it)")
    SOLVERS[name] = fit


def get_solver(name: str) -> Callable:
    """The registered ``fit`` of ``name``.

    Raises:
        ValueError: an unknown name (the message lists the registered ones).
    """
    try:
        return SOLVERS[name]
    except (KeyError, TypeError):
        raise ValueError(f"solver: expected one of {tuple(SOLVERS)}, got {name!r}") from None


__all__ = ["SOLVERS", "register_solver", "get_solver", "als", "autograd"]
