"""The oracle: batched numerical redundancy resolution, min J(q) s.t. f(q) = x, l <= q <= u.

This is the expensive optimisation whose solutions the paper learns from (§V-A1, §VI-A). It is a
sequential quadratic programme solved for every target and every start at once:

- the Hessian of the Lagrangian J + λᵀc by forward differences of exact autograd gradients,
  all evaluated in one batched backward pass, with c(q) = f(q) − x;
- a null-space step: a Gauss–Newton step onto the constraint, plus a Newton step for the cost in
  the constraint's null space, whose reduced Hessian is eigen-clamped positive so that every step
  descends;
- joint limits by an active set: a joint that reaches a bound is held there, and released when its
  multiplier says the cost wants it back inside;
- an ℓ1 merit function J + ρ||c||₁ with a batched backtracking line search (all trial steps in one
  evaluation).

Starts spread over the joint box, then the optima of neighbouring targets (continuation), guard
against local optima; the best feasible, converged start wins,
and when the two best *distinct* local optima are nearly equal in cost the target is flagged as a
tie: its solution set splits into sheets there and the data is not one smooth manifold.
"""
from __future__ import annotations

import math

import torch

from .oracle_derivatives import derivatives
from .oracle_search import adaptive_search
from .oracle_settings import OracleSettings
from .oracle_sqp import OracleSolution, _multistart, best_of, spread_starts


def solve_batch(target: torch.Tensor, cost, task, lower: torch.Tensor, upper: torch.Tensor,
                settings: OracleSettings = OracleSettings(), initial: torch.Tensor | None = None,
                generator: torch.Generator | None = None, search: str = "full",
                audit: float = 0.0) -> OracleSolution:
    """Solve min J(q) s.t. f(q) = x, l <= q <= u for every target, from several starts.

    Two passes: first from the given initial guesses and starts spread over the joint box; then,
    since the optimum moves smoothly with the target, from the first-pass optima of each target's
    nearest neighbours in the batch (continuation), which recovers global optima whose basin the
    spread starts missed. The best feasible, converged start wins.

    Args:
        target: (B, m) task-space targets x.
        cost: J, (P, D) -> (P,), differentiable twice.
        task: f, (P, D) -> (P, m), differentiable twice.
        lower, upper: (D,) finite joint limits.
        settings: solver settings.
        initial: optional (S0, D) starts tried for every target in addition to the spread ones.
        generator: seeds the spread of the starts (and the audited targets).
        search: ``"full"``: every start of every target, as above; ``"adaptive"``: the spread
            starts in blocks, continuation rounds from the neighbours' current optima, and a
            target stops once independent starts agree on its best optimum
            (:mod:`.oracle_search`). The same draws from ``generator`` either way.
        audit: with ``"adaptive"``, the share of the targets (at least 8, all of a smaller
            batch; 0: none) re-solved by the full search, which flags in ``audit_cheaper``
            those where it found a cheaper state (they keep it).

    Returns:
        The best solution per target and its flags.

    Raises:
        ValueError: ``search`` not ``"full"`` or ``"adaptive"``, ``audit`` not in [0, 1].
    """
    if search not in ("full", "adaptive"):
        raise ValueError(f"search: expected 'full' or 'adaptive', got {search!r}")
    if isinstance(audit, bool) or not isinstance(audit, (int, float)) or not 0 <= audit <= 1:
        raise ValueError(f"audit: expected a share in [0, 1], got {audit!r}")
    b = target.shape[0]
    dtype, device = target.dtype, target.device
    lower, upper = lower.to(dtype=dtype, device=device), upper.to(dtype=dtype, device=device)
    if search == "adaptive":
        return adaptive_search(target, cost, task, lower, upper, settings, initial, generator,
                               float(audit))
    starts = spread_starts(b, settings.starts, lower, upper, generator)
    if initial is not None:
        init = initial.to(dtype=dtype, device=device)[None].expand(b, -1, -1)
        starts = torch.cat([init, starts], dim=1)
    q, j, resid, good, iters = _multistart(target, starts, cost, task, lower, upper, settings)
    k = min(settings.neighbour_starts, b - 1)
    if k > 0:
        j_first = torch.where(good, j, torch.full_like(j, math.inf))
        best_first = q[torch.arange(b, device=device), j_first.argmin(1)]
        found = good.any(1)
        dist = torch.cdist(target, target)
        dist = dist + torch.where(found, 0.0, math.inf)[None, :]   # only solved neighbours
        dist.fill_diagonal_(math.inf)
        near = dist.topk(k, largest=False).indices                  # (B, k)
        usable = torch.isfinite(dist.gather(1, near))
        fallback = starts[:, torch.arange(k, device=device) % starts.shape[1]]
        warm = torch.where(usable[..., None], best_first[near], fallback)
        q2, j2, r2, g2, it2 = _multistart(target, warm, cost, task, lower, upper, settings)
        q, j, resid = torch.cat([q, q2], 1), torch.cat([j, j2], 1), torch.cat([resid, r2], 1)
        good, iters = torch.cat([good, g2], 1), torch.cat([iters, it2], 1)
    return best_of(q, j, resid, good, iters, settings)


def solution_tangent(q: torch.Tensor, target: torch.Tensor, cost, task) -> torch.Tensor:
    """Tangent of the solution manifold x ↦ q*(x) at interior optima, by the implicit function
    theorem on the KKT system [W Aᵀ; A 0] [dq; dλ] = [0; dx].

    Args:
        q: (B, D) optimal states (no joint at a limit); target: (B, m) their task points.

    Returns:
        (B, D, m) dq*/dx, whose columns span the true tangent space of the skill manifold.
    """
    with torch.no_grad():
        zero = torch.zeros_like(target)
        _, _, g, a, _ = derivatives(q, cost, task, target, zero)
        lam = -torch.linalg.lstsq(a.transpose(1, 2), g[..., None]).solution.squeeze(-1)
    _, _, _, a, w = derivatives(q, cost, task, target, lam)
    b, dim = q.shape
    m = target.shape[1]
    kkt = torch.zeros(b, dim + m, dim + m, dtype=q.dtype, device=q.device)
    kkt[:, :dim, :dim] = w
    kkt[:, :dim, dim:] = a.transpose(1, 2)
    kkt[:, dim:, :dim] = a
    rhs = torch.zeros(b, dim + m, m, dtype=q.dtype, device=q.device)
    rhs[:, dim:, :] = torch.eye(m, dtype=q.dtype, device=q.device)
    return torch.linalg.solve(kkt, rhs)[:, :dim, :]
