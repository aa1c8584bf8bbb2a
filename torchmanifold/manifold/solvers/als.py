"""The ``"als"`` solver: the paper's alternating closed-form least squares (§III-C), accelerated.

All R restarts are solved together as one batch. Each iteration takes a damped Newton step on Θ
with ε eliminated and a closed-form gauge step (:func:`als_iteration`); where that does not lower
the objective, the paper's Θ-step / E-step alternation runs instead. The one stopping rule
(:func:`als_update`): a restart stops when its objective fell by at most ``tol`` (relative) in an
iteration, or, from the 10th iteration on, when it is more than 20 % above the best restart's;
the fit ends when no restart is left. :func:`fit` runs it as a plain loop; the Lightning module
(:mod:`..lightning`) runs the very same :func:`start` / :func:`als_update` once per epoch.

Across processes (DDP) each process holds a share of the edges (:mod:`..shard`): its problem's
``shard`` all-reduces every sum over edges, so Θ, the objectives, and with them every decision
of the loop (which step to keep, the damping, which restarts stop) are the same on every
process; ε (R, E_r, d) is the share's own. Unsharded, nothing changes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..newton import newton_step
from ..objective import TangentProblem, e_step, rebalance, regulariser, theta_step
from ..problem import FitHistory, FitProblem, FitSettings


@dataclass
class ALSState:
    """The state of the alternation for R restarts.

    Attributes:
        theta: (R, D, d, K) Θ.
        eps: (R, E, d) the E-step's ε for this Θ.
        total: (R,) objective.
        data: (R,) data term Σ||Hε − Δ||².
        damping: (R,) Levenberg–Marquardt μ of the Newton step.
    """

    theta: torch.Tensor
    eps: torch.Tensor
    total: torch.Tensor
    data: torch.Tensor
    damping: torch.Tensor


def als_start(theta0: torch.Tensor, problem: TangentProblem, lam: float) -> ALSState:
    """The alternation's state at Θ0 (runs the first E-step)."""
    theta, eps, total, data = _balanced(theta0, problem, lam)
    return ALSState(theta, eps, total, data, torch.full_like(total, 1e-3))


def _balanced(theta: torch.Tensor, problem: TangentProblem, lam: float):
    """E-step, gauge step and objective at Θ: (Θ, ε, total (R,), data (R,))."""
    reduce = None if problem.shard is None else problem.shard.reduce
    eps, data = e_step(theta, problem.features, problem.deltas, lam, reduce=reduce)
    theta, eps = rebalance(theta, eps, problem.smooth, reduce=reduce)
    return theta, eps, data + regulariser(theta, eps, problem.smooth, lam, reduce=reduce), data


def _keep(take: torch.Tensor, a, b):
    """Per restart, a where take else b (any trailing shape)."""
    return torch.where(take.view(-1, *([1] * (a.dim() - 1))), a, b)


def als_iteration(state: ALSState, problem: TangentProblem, lam: float) -> ALSState:
    """One iteration: a damped Newton step on Θ with ε eliminated (:func:`newton.newton_step`)
    followed by the E-step and the closed-form gauge step (:func:`rebalance`); where it does not
    lower the objective, the paper's alternation instead — the Θ-step for the current ε, then the
    E-step and the gauge step, each an exact minimisation over some of the variables. The
    damping falls after a good Newton step and rises after a bad one; the objective never
    increases.
    """
    cand = newton_step(state.theta, state.eps, problem, lam, state.damping)
    finite = torch.isfinite(cand).flatten(1).all(1)        # a failed solve: keep the point
    cand = _keep(finite, cand, state.theta)
    theta, eps, total, data = _balanced(cand, problem, lam)
    take = finite & (total < state.total)
    if not bool(take.all()):
        a_theta, a_eps, a_total, a_data = _balanced(theta_step(problem, state.eps, lam), problem, lam)
        theta, eps = _keep(take, theta, a_theta), _keep(take, eps, a_eps)
        total, data = _keep(take, total, a_total), _keep(take, data, a_data)
    damping = torch.where(take, state.damping / 3, state.damping * 4).clamp(1e-8, 1e4)
    return ALSState(theta, eps, total, data, damping)


def restart_settled(prev: torch.Tensor, total: torch.Tensor, tol: float,
                    margin: float = 0.2) -> torch.Tensor:
    """(R,) bool: restarts that need no more iterations — their objective fell by at most tol
    (relative) in the last iteration, or it is more than ``margin`` above the best restart's, so
    it can no longer be the one kept."""
    converged = (prev - total) <= tol * prev.abs()
    return converged | (total > (1.0 + margin) * total.min())


def als_update(state: ALSState, active: torch.Tensor, problem: TangentProblem, lam: float,
               tol: float, iteration: int) -> tuple[ALSState, torch.Tensor]:
    """:func:`als_iteration` on the restarts still active, and which of them remain so.

    Args:
        state: all R restarts; active: (R,) bool; iteration: 1-based count of this iteration
            (restarts far above the best are only dropped from the 10th on).

    Returns:
        (the new state of all restarts, (R,) bool still active).
    """
    prev = state.total
    idx = active.nonzero().squeeze(-1)
    sub = als_iteration(ALSState(*(getattr(state, f)[idx] for f in ALSState.__dataclass_fields__)),
                        problem, lam)
    fields = {}
    for f in ALSState.__dataclass_fields__:
        full = getattr(state, f).clone()
        full[idx] = getattr(sub, f)
        fields[f] = full
    state = ALSState(**fields)
    margin = 0.2 if iteration >= 10 else math.inf
    return state, active & ~restart_settled(prev, state.total, tol, margin)


def start(problem: FitProblem, settings: FitSettings) -> tuple[ALSState, torch.Tensor]:
    """The state at the problem's Θ0 and the (R,) mask of active restarts (all)."""
    state = als_start(problem.theta0, problem.objective, settings.lam)
    return state, torch.ones(state.total.shape[0], dtype=torch.bool, device=state.total.device)


def iterate(problem: TangentProblem, theta0: torch.Tensor, settings: FitSettings,
            callback=None) -> tuple[torch.Tensor, FitHistory]:
    """The ALS loop on an objective from Θ0 (what :func:`fit` runs; also used by the
    cross-validation of d on parts of the graph).

    Args:
        problem: the objective's data; theta0: (R, D, d, K).
        settings: λ, tol, max_iter.
        callback: optional ``callback(iteration, objective (R,))`` (logging).

    Returns:
        ((R, D, d, K) final Θ, history).
    """
    history = FitHistory(objective=[[] for _ in range(theta0.shape[0])])
    state = als_start(theta0, problem, settings.lam)
    active = torch.ones(theta0.shape[0], dtype=torch.bool, device=theta0.device)
    for it in range(1, settings.max_iter + 1):
        state, active = als_update(state, active, problem, settings.lam, settings.tol, it)
        for r, v in enumerate(state.total.tolist()):
            history.objective[r].append(v)
        if callback is not None:
            callback(it, state.total)
        history.iterations = it
        if not bool(active.any()):
            history.converged = True
            break
    history.best = int(torch.argmin(state.total))
    history.error = float(state.data[history.best]) / problem.scale
    return state.theta, history


def fit(problem: FitProblem, settings: FitSettings) -> tuple[torch.Tensor, FitHistory]:
    """Fit Θ of every restart by ALS from the problem's Θ0.

    Args:
        problem: the prepared fit (:func:`fit.prepare_fit`).
        settings: λ, tol, max_iter.

    Returns:
        ((R, D, d, K) final Θ, history).
    """
    return iterate(problem.objective, problem.theta0, settings)


__all__ = ["ALSState", "als_start", "als_iteration", "als_update", "restart_settled", "start",
           "iterate", "fit"]
