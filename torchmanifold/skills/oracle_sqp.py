"""The oracle's batched SQP (:func:`~.oracle.solve_batch`): the null-space Newton step, the active
set of joint limits, the multipliers, the KKT test and the ℓ1 line search, for every start at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .oracle_derivatives import _merit, derivatives
from .oracle_settings import OracleSettings


@dataclass
class _SQPState:
    """Per-row state of the SQP: (P, ...) tensors."""

    q: torch.Tensor
    lam: torch.Tensor
    rho: torch.Tensor
    at_lower: torch.Tensor
    at_upper: torch.Tensor
    stalls: torch.Tensor
    best_resid: torch.Tensor


def _sqp_step(st: _SQPState, target, cost, task, lower, upper, alphas, settings: OracleSettings):
    """One SQP iteration for the rows of ``st``.

    Returns:
        (new state, converged (P,) bool, broken (P,) bool).
    """
    q = st.q
    j, c, g, a, w = derivatives(q, cost, task, target, st.lam)
    broken, c, g, a, w = _abandon_broken(c, g, a, w)
    at_lower, at_upper = st.at_lower, st.at_upper
    fixed = at_lower | at_upper                                          # (P, D)
    dq, z = _newton_direction(q, c, g, a, w, fixed)
    lam = _multipliers(g, a, fixed)
    rho = torch.maximum(st.rho, 2.0 * lam.abs().amax(-1) + 1e-3)
    converged, feasible, release_lo, release_up = _kkt(q, c, g, a, lam, z, dq, at_lower,
                                                       at_upper, broken, settings)
    at_lower, at_upper = at_lower & ~release_lo, at_upper & ~release_up
    alpha, alpha_max, room = _line_search(q, dq, j, c, g, rho, target, cost, task, lower, upper,
                                          alphas)
    alpha = torch.where(converged | broken, torch.zeros_like(alpha), alpha)
    q_new = torch.minimum(torch.maximum(q + alpha[:, None] * dq, lower), upper)
    # joints that reached a bound are held there
    hit = (alpha >= alpha_max - 1e-15)[:, None] & (room <= alpha_max[:, None] + 1e-15) & ~fixed
    at_lower = at_lower | (hit & (dq < 0))
    at_upper = at_upper | (hit & (dq > 0))
    q_new = torch.where(at_lower, lower.expand_as(q_new), q_new)
    q_new = torch.where(at_upper, upper.expand_as(q_new), q_new)
    # infeasible and the residual no longer improving: a local minimum of infeasibility (usually
    # pinned at the limits) that this start will not leave; abandon it to save the iterations
    resid = c.norm(dim=-1)
    improved = resid < 0.99 * st.best_resid
    stalls = torch.where(improved | feasible, torch.zeros_like(st.stalls), st.stalls + 1)
    broken = broken | (stalls >= 8)
    best = torch.minimum(st.best_resid, resid)
    return _SQPState(q_new, lam, rho, at_lower, at_upper, stalls, best), converged, broken


def _abandon_broken(c, g, a, w):
    """Rows whose derivatives blew up (a degenerate pose) are abandoned, not propagated:
    (broken (P,) bool, and c, ∇J, A, W with the broken rows replaced by zeros (W: I))."""
    eye = torch.eye(w.shape[-1], dtype=w.dtype, device=w.device)
    broken = ~(torch.isfinite(w).flatten(1).all(1) & torch.isfinite(g).all(1)
               & torch.isfinite(a).flatten(1).all(1) & torch.isfinite(c).all(1))
    w = torch.where(broken[:, None, None], eye.expand_as(w), w)
    g = torch.where(broken[:, None], torch.zeros_like(g), g)
    a = torch.where(broken[:, None, None], torch.zeros_like(a), a)
    c = torch.where(broken[:, None], torch.zeros_like(c), c)
    return broken, c, g, a, w


def _newton_direction(q, c, g, a, w, fixed):
    """The step dq (P, D): Gauss–Newton onto the constraints c = 0 in the range of the active
    rows (constraints and held joints), plus a Newton step on the cost in their null space with
    negative curvature flipped (always a descent step); held joints do not move. Also returns
    the (P, D, D) null-space basis z (zero columns outside it)."""
    # constraint rows plus one row per held joint; their null space is where the cost moves
    a_hat = torch.cat([a, torch.diag_embed(fixed.to(q.dtype))], dim=1)   # (P, m + D, D)
    u, s, vh = torch.linalg.svd(a_hat, full_matrices=False)
    rank_tol = 1e-10 * s[:, :1].clamp_min(1.0)
    inv_s = torch.where(s > rank_tol, 1.0 / s, torch.zeros_like(s))
    rhs = torch.cat([c, torch.zeros_like(q)], dim=1)
    dq_range = -((vh.transpose(1, 2) * inv_s[:, None, :])
                 @ (u.transpose(1, 2) @ rhs[..., None])).squeeze(-1)  # Gauss–Newton onto f = x
    null = (s <= rank_tol).to(q.dtype)                                   # (P, D)
    z = vh.transpose(1, 2) * null[:, None, :]                            # null basis, zero cols
    red_h = z.transpose(1, 2) @ w @ z + torch.diag_embed(1.0 - null)
    ev, evec = torch.linalg.eigh(red_h)
    floor = 1e-8 * ev.abs().amax(-1, keepdim=True).clamp_min(1.0)
    ev = ev.abs().clamp_min(floor)               # flip negative curvature: always a descent step
    red_g = z.transpose(1, 2) @ (g + (w @ dq_range[..., None]).squeeze(-1))[..., None]
    step_null = -(evec @ ((evec.transpose(1, 2) @ red_g) / ev[..., None]))
    dq = dq_range + (z @ step_null).squeeze(-1)
    return torch.where(fixed, torch.zeros_like(dq), dq), z


def _multipliers(g, a, fixed):
    """λ (P, m) by (ridged) least squares on the free joints: ∇J + Aᵀλ ⟂ free directions; the
    ridge bounds λ where the free joints barely move the task point."""
    m = a.shape[1]
    free = (~fixed).to(g.dtype)
    af = a * free[:, None, :]
    ridge = 1e-8 * a.flatten(1).pow(2).sum(-1).clamp_min(1e-24)
    gram = af @ af.transpose(1, 2) + ridge[:, None, None] * torch.eye(m, dtype=g.dtype,
                                                                     device=g.device)
    return -torch.linalg.solve(gram, af @ (g * free)[..., None]).squeeze(-1)


def _kkt(q, c, g, a, lam, z, dq, at_lower, at_upper, broken, settings: OracleSettings):
    """(converged (P,), feasible (P,), release_lo (P, D), release_up (P, D)): converged is
    feasible, stationary in the free null space, and no held joint wants release. A held joint is
    released when its multiplier says the cost wants it inside, or, while infeasible, when the
    unconstrained Gauss–Newton step towards f = x would move it inside (a bound must not block
    the way to feasibility)."""
    gnorm = 1 + g.norm(dim=-1, keepdim=True)
    grad_l = g + (a * lam[:, :, None]).sum(1)
    release_lo = at_lower & (grad_l < -settings.stationarity_tol * gnorm)
    release_up = at_upper & (grad_l > settings.stationarity_tol * gnorm)
    settled = ~(release_lo | release_up).any(-1)
    feasible = c.norm(dim=-1) <= 1e-3 * settings.residual_tol
    dq_all = -(torch.linalg.pinv(a, atol=1e-10) @ c[..., None]).squeeze(-1)
    release_lo = release_lo | (at_lower & ~feasible[:, None] & (dq_all > 0))
    release_up = release_up | (at_upper & ~feasible[:, None] & (dq_all < 0))
    stationary = (z.transpose(1, 2) @ g[..., None]).squeeze(-1).norm(dim=-1) \
        <= settings.stationarity_tol * gnorm.squeeze(-1)
    tiny_step = dq.norm(dim=-1) <= 1e-13 * (1 + q.norm(dim=-1))
    converged = feasible & settled & (stationary | tiny_step) & ~broken
    return converged, feasible, release_lo, release_up


def _line_search(q, dq, j, c, g, rho, target, cost, task, lower, upper, alphas):
    """The largest step that keeps the free joints within their limits, then backtracking on
    the ℓ1 merit J + ρ||c||₁ with every trial step evaluated in one batch: the full step first,
    then the shorter ones only where it failed.

    Returns:
        (alpha (P,), alpha_max (P,): the largest step within the limits, room (P, D): each
        joint's step to its limit).
    """
    p, dim = q.shape
    room = torch.where(dq > 0, (upper - q) / dq.clamp_min(1e-300),
                       torch.where(dq < 0, (lower - q) / dq.clamp_max(-1e-300),
                                   torch.full_like(q, math.inf)))
    alpha_max = room.amin(-1).clamp(0.0, 1.0)                            # (P,)
    phi0 = j + rho * c.abs().sum(-1)
    slope = ((g * dq).sum(-1) - rho * c.abs().sum(-1)).clamp_max(0.0)

    def armijo_step(scales: torch.Tensor, rows: torch.Tensor):
        """First of the trial steps that satisfies Armijo, for the given rows: (alpha, found)."""
        n_trial, n = len(scales), rows.numel()
        trial = torch.minimum(scales[:, None], alpha_max[rows][None, :])     # (S, n)
        cand = q[rows][None] + trial[..., None] * dq[rows][None]
        cand = torch.minimum(torch.maximum(cand, lower), upper).reshape(-1, dim)
        phi = _merit(cand, cost, task, target[rows].repeat(n_trial, 1),
                     rho[rows].repeat(n_trial)).reshape(n_trial, n)
        ok = phi <= phi0[rows][None] + 1e-4 * trial * slope[rows][None]
        first = torch.where(ok.any(0), ok.float().argmax(0),
                            torch.full((n,), n_trial - 1, dtype=torch.long, device=q.device))
        return trial.gather(0, first[None]).squeeze(0), ok.any(0)

    everyone = torch.arange(p, device=q.device)
    alpha, found = armijo_step(alphas[:1], everyone)
    retry = (~found).nonzero().squeeze(-1)
    if retry.numel() and len(alphas) > 1:
        alpha[retry] = armijo_step(alphas[1:], retry)[0]
    return alpha, alpha_max, room


def _sqp(q: torch.Tensor, target: torch.Tensor, cost, task, lower, upper,
         settings: OracleSettings):
    """Run the SQP from every row of q; each iteration works only on the rows still running.

    Args:
        q: (P, D) starts; target: (P, m).

    Returns:
        (q (P, D), J (P,), residual (P,), converged (P,) bool, iterations (P,)).
    """
    p, dim = q.shape
    m = target.shape[1]
    st = _SQPState(torch.minimum(torch.maximum(q, lower), upper),
                   torch.zeros(p, m, dtype=q.dtype, device=q.device),
                   torch.ones(p, dtype=q.dtype, device=q.device), q <= lower, q >= upper,
                   torch.zeros(p, dtype=torch.long, device=q.device),
                   torch.full((p,), math.inf, dtype=q.dtype, device=q.device))
    done = torch.zeros(p, dtype=torch.bool, device=q.device)
    dead = torch.zeros(p, dtype=torch.bool, device=q.device)
    iters = torch.zeros(p, dtype=torch.long, device=q.device)
    alphas = 0.5 ** torch.arange(settings.line_search_steps, dtype=q.dtype, device=q.device)
    for _ in range(settings.max_iter):
        idx = (~done & ~dead).nonzero().squeeze(-1)
        if idx.numel() == 0:
            break
        sub = _SQPState(*(getattr(st, f)[idx] for f in _SQPState.__dataclass_fields__))
        sub, conv, broken = _sqp_step(sub, target[idx], cost, task, lower, upper, alphas, settings)
        for name in _SQPState.__dataclass_fields__:
            getattr(st, name)[idx] = getattr(sub, name)
        done[idx] = conv
        dead[idx] = broken
        iters[idx] += (~conv & ~broken).long()
    with torch.no_grad():
        j = cost(st.q)
        resid = (task(st.q) - target).norm(dim=-1)
    return st.q, j, resid, done, iters


def _multistart(target, starts, cost, task, lower, upper, settings):
    """SQP from each of S starts per target. target: (B, m), starts: (B, S, D).

    Returns:
        q (B, S, D), J (B, S), residual (B, S), good (B, S) bool, iterations (B, S).
    """
    b, s, dim = starts.shape
    tgt = target[:, None, :].expand(b, s, target.shape[1]).reshape(b * s, -1)
    q, j, resid, done, iters = _sqp(starts.reshape(b * s, dim), tgt, cost, task, lower, upper,
                                    settings)
    q, j, resid = q.reshape(b, s, dim), j.reshape(b, s), resid.reshape(b, s)
    good = done.reshape(b, s) & (resid <= settings.residual_tol) & torch.isfinite(j)
    return q, j, resid, good, iters.reshape(b, s)


@dataclass
class OracleSolution:
    """Batched oracle result for B targets.

    Attributes:
        q: (B, D) the best solution (NaN where no start succeeded).
        ok: (B,) bool, feasible (residual <= tol) and converged.
        cost: (B,) J(q).
        residual: (B,) ||f(q) − x||.
        iterations: (B,) SQP iterations of the winning start.
        tie: (B,) bool, the two best distinct local optima are nearly equal in cost.
        cost_gap: (B,) cost of the second best distinct optimum minus the best (inf if none).
        starts_ok: (B,) number of successful starts.
        audited: (B,) bool, re-solved by the audit's full search (``audit`` of
            :func:`~.oracle.solve_batch`).
        audit_cheaper: (B,) bool, audited targets where the full search found a state cheaper by
            more than 1e-6 · (1 + |J|) than the adaptive search (or the only feasible one).
    """

    q: torch.Tensor
    ok: torch.Tensor
    cost: torch.Tensor
    residual: torch.Tensor
    iterations: torch.Tensor
    tie: torch.Tensor
    cost_gap: torch.Tensor
    starts_ok: torch.Tensor
    audited: torch.Tensor
    audit_cheaper: torch.Tensor

    @staticmethod
    def concat(parts: list["OracleSolution"]) -> "OracleSolution":
        """The solutions of several batches as one, in order."""
        return OracleSolution(**{f: torch.cat([getattr(p, f) for p in parts])
                                 for f in OracleSolution.__dataclass_fields__})


def spread_starts(b: int, s: int, lower, upper, generator=None) -> torch.Tensor:
    """S starts per target spread over the joint box by a scrambled Sobol sequence, whose
    consecutive blocks cover the box far more evenly than independent uniform draws: (B, S, D)."""
    seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=generator))
    engine = torch.quasirandom.SobolEngine(lower.shape[0], scramble=True, seed=seed)
    u = engine.draw(b * s, dtype=lower.dtype).to(lower.device).reshape(b, s, -1)
    return lower + u * (upper - lower)


def best_of(q, j, resid, good, iters, settings: OracleSettings) -> OracleSolution:
    """The best feasible, converged start per target of S starts: q (B, S, D), J, residual,
    good, iterations (B, S); flags a tie where the cheapest good start far (``distinct_tol``)
    from the best one is within ``tie_tol`` of its cost."""
    b = q.shape[0]
    j_masked = torch.where(good, j, torch.full_like(j, math.inf))
    best = j_masked.argmin(1)
    rows = torch.arange(b, device=q.device)
    q_best = q[rows, best]
    j_best = j_masked[rows, best]
    # the second best *distinct* optimum: the cheapest good start far from the best one
    far = (q - q_best[:, None, :]).norm(dim=-1) > settings.distinct_tol
    j_other = torch.where(good & far, j, torch.full_like(j, math.inf)).amin(1)
    gap = j_other - j_best
    ok = good.any(1)
    tie = ok & (gap <= settings.tie_tol * (1 + j_best.abs()))
    nan = torch.full_like(q_best, math.nan)
    no = torch.zeros(b, dtype=torch.bool, device=q.device)
    return OracleSolution(
        q=torch.where(ok[:, None], q_best, nan),
        ok=ok,
        cost=torch.where(ok, j_best, torch.full_like(j_best, math.nan)),
        residual=resid[rows, best],
        iterations=iters[rows, best],
        tie=tie,
        cost_gap=torch.where(ok, gap, torch.full_like(gap, math.inf)),
        starts_ok=good.sum(1),
        audited=no, audit_cheaper=no.clone(),
    )
