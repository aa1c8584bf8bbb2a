"""The ``"autograd"`` solver: the alternation with an autograd Θ-step (§III-C).

Every evaluation keeps the paper's alternation: the E-step gives the alignment factors ε of every
edge in closed form for the current Θ (held fixed), and the objective at that ε,

    f(Θ) = Σ_e ||H_Θ(x̄_e) ε_e − Δ_e||² + λ Σ_e ||ε_e||² + λ · smoothness(Θ),

is differentiated in Θ by autograd. Since ε minimises the objective for this Θ, that gradient is
the gradient of the reduced (variable-projection) objective min_ε L(Θ, ε) itself, so a
full-batch quasi-Newton method on Θ converges on it. The Θ-step (``optimizer``):

- ``"lbfgs"`` (default): ``torch.optim.LBFGS`` with a strong-Wolfe line search on the full batch,
  :data:`LBFGS_STEPS` iterations per epoch;
- ``"adam"``: Adam on minibatches of edges (each batch's E-step, its share of the objective), for
  data that does not fit in memory.

After each epoch the closed-form gauge step (:func:`objective.rebalance`, an exact minimiser over
a direction the data term cannot see) is applied. Θ is optimised in preconditioned coordinates
Φ (Θ = Φ C row by row, :func:`kron_coordinates`), in which the objective's Hessian at fixed ε
is the identity, taken afresh while epochs still lower the objective (:func:`refresh_due`):
RBF features overlap so much (FᵀF has a condition number near 1e7 on typical data) that a
quasi-Newton method on Θ itself makes little progress (with the features whitened alone,
L-BFGS took twice the evaluations on kuka_tray).

Convergence is stationarity, not a plateau (:func:`stationarity`): after each epoch the relative
decrease that a Gauss–Newton step on the reduced objective predicts, (½ ∇fᵀ S⁻¹ ∇f) / f with S the
Gauss–Newton Hessian (solved by preconditioned CG, :func:`newton.newton_step`). A restart has
settled when that is at most ``tol`` — or, from :data:`DROP_FROM` epochs on, when its objective is
more than 20 % above the best restart's, so it cannot be the one kept (ALS's rule); settled
restarts leave the Θ-step, and the fit has converged when none is left. A run that ends at
``max_iter`` reports ``converged=False`` with the measure's last value
(:attr:`FitHistory.stationarity`).

:func:`fit` is the plain loop; the Lightning module (:class:`..lightning.AutogradFitModule`) runs
the same closure, optimiser and epoch end under ``trainer.fit``, so both give the same Θ.
"""
from __future__ import annotations

import math

import torch
from torch.utils.data import DataLoader, TensorDataset, default_collate

from .. import edgewise
from ..newton import newton_step
from ..objective import (TangentProblem, add_diagonal, e_step, hth_t, kron_gram, rebalance,
                         regulariser, tangents_t)
from ..problem import FitHistory, FitProblem, FitSettings

OPTIMIZERS = ("lbfgs", "adam")
#: L-BFGS iterations (each one line search) per epoch, between two gauge steps
LBFGS_STEPS = 10
#: L-BFGS memory: in the preconditioned coordinates (:func:`kron_coordinates`) 20 pairs take as
#: few evaluations as 100 on kuka_tray, at a fifth of the two-loop recursion's cost
LBFGS_HISTORY = 20
#: restarts more than this far above the best are dropped (like ALS's), from this epoch on (on
#: kuka_tray from epoch 2 the PCA-started restart, 20 % above another after 40 L-BFGS
#: iterations, was dropped and would have been the best: 0.645 against the kept 0.818)
DROP_MARGIN, DROP_FROM = 0.2, 5
#: the stationarity measure is taken once an epoch lowers the objective by at most this × tol
MEASURE_WITHIN = 10.0
#: the coordinates are taken afresh while an epoch lowers some objective by more than this
REFRESH_WHILE = 1e-2


class EdgeIndices(TensorDataset):
    """The ``TensorDataset`` of ``arange(E)``, fetching a whole batch with one indexing operation
    (the per-item fetch and collate of a plain ``TensorDataset`` costs more than a training step
    on small problems)."""

    def __init__(self, num_edges: int):
        super().__init__(torch.arange(num_edges))

    def __getitems__(self, indices) -> list[torch.Tensor]:
        return [self.tensors[0][torch.as_tensor(indices, dtype=torch.long)]]


def _edge_batch(data: list) -> tuple[torch.Tensor]:
    """Collate a batch of edge indices into ``((B,) indices,)``: what
    :meth:`EdgeIndices.__getitems__` fetched, or single ``(index,)`` items."""
    if len(data) == 1 and isinstance(data[0], torch.Tensor):
        return (data[0],)
    return tuple(default_collate(data))


def edge_loader(num_edges: int, batch_size: int, seed: int, shuffle: bool = True) -> DataLoader:
    """Minibatches ``((B,) edge indices,)`` of ``arange(E)``, shuffled by a seeded generator
    (iterating the same loader again gives the next epoch's order)."""
    generator = torch.Generator().manual_seed(seed)
    return DataLoader(EdgeIndices(num_edges), batch_size=min(batch_size, num_edges),
                      shuffle=shuffle, generator=generator if shuffle else None,
                      collate_fn=_edge_batch)


def whitening(features: torch.Tensor, smooth: torch.Tensor, ridge: float = 1e-6):
    """The whitened coordinates of the features, computed in float64.

    W = (FᵀF/E + δI)^{-1/2} with δ = ridge · tr(FᵀF/E)/K, so that the whitened features F W have
    (nearly) the identity as second moment, and the smoothness matrix in those coordinates,
    W S W, projected onto the PSD cone (in float32 the rounding of S and of the product can leave
    small negative eigenvalues, which the optimiser would then exploit).

    Args:
        features: (E, K) F.
        smooth: (K, K) S.
        ridge: relative ridge δ.

    Returns:
        ((K, K) W, (K, K) W⁻¹, (E, K) F W, (K, K) W S W), in the features' dtype.
    """
    dtype = features.dtype
    f = features.detach().double()
    g = f.T @ f / f.shape[0]
    k = g.shape[0]
    g = g + ridge * g.trace() / k * torch.eye(k, dtype=g.dtype, device=g.device)
    lam, vec = torch.linalg.eigh(0.5 * (g + g.T))
    lam = lam.clamp_min(torch.finfo(g.dtype).tiny)
    white = (vec * lam.rsqrt()) @ vec.T
    white_inv = (vec * lam.sqrt()) @ vec.T
    s = white @ smooth.detach().double() @ white
    lam_s, vec_s = torch.linalg.eigh(0.5 * (s + s.T))
    s = (vec_s * lam_s.clamp_min(0.0)) @ vec_s.T
    sym = lambda m: (0.5 * (m + m.T)).to(dtype)  # noqa: E731
    return sym(white), sym(white_inv), (f @ white).to(dtype), sym(s)


def kron_coordinates(theta: torch.Tensor, eps: torch.Tensor, problem: TangentProblem,
                     lam: float):
    """Preconditioned coordinates of Θ for the Θ-step: Θ_j = Φ_j C per row j of Θ (its dK
    entries), with C = M^{-1/2} and M the Hessian of the objective in one row of Θ at fixed ε,

        M = Σ_e (ε_e ε_eᵀ) ⊗ (f_e f_eᵀ) + λ I_d ⊗ Smooth   (dK × dK, the same for every row),

    computed in float64 from the E-step's ε (the block diagonal that ALS's Newton step also
    preconditions with, :func:`newton.newton_step`). In these coordinates the objective's
    Hessian at fixed ε is the identity, and the reduced objective's is I minus a PSD term for
    the valley where Hε ≈ Δ: what is left to L-BFGS is that valley. M moves with ε, so the
    coordinates are taken afresh after the epochs that still change it (:func:`refresh_due`; a
    C computed once at Θ0 needs several times the evaluations).

    Args:
        theta: (R, D, d, K) Θ (for the dtype and shape only).
        eps: (R, E, d) the E-step's ε at Θ.
        problem: the fitting data; lam: λ.

    Returns:
        ((R, dK, dK) C, (R, dK, dK) C⁻¹), both symmetric, in Θ's dtype.
    """
    d = theta.shape[2]
    f = problem.features
    eye_d = torch.eye(d, dtype=f.dtype, device=f.device)
    m = kron_gram(eps.to(f.dtype), problem) + lam * torch.kron(eye_d, problem.smooth)
    lam_m, vec = torch.linalg.eigh(0.5 * (m + m.transpose(1, 2)))
    # floor at a relative 1e-12: a kernel that sees no edge leaves a zero eigenvalue
    lam_m = lam_m.clamp_min(lam_m.amax(-1, keepdim=True) * 1e-12 + torch.finfo(m.dtype).tiny)
    c = (vec * lam_m.rsqrt()[:, None, :]) @ vec.transpose(1, 2)
    c_inv = (vec * lam_m.sqrt()[:, None, :]) @ vec.transpose(1, 2)
    sym = lambda a: (0.5 * (a + a.transpose(1, 2))).to(theta.dtype)  # noqa: E731
    return sym(c), sym(c_inv)


def to_theta(phi: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """Θ = Φ C row by row: Φ (R, D, d, K), C (R, dK, dK) -> (R, D, d, K) (or, unbatched,
    (D, d, K) with (dK, dK))."""
    flat = phi.reshape(*phi.shape[:-2], -1)
    return (flat @ c).view(phi.shape)


def coordinates(theta: torch.Tensor, problem: TangentProblem, settings: FitSettings,
                eps: torch.Tensor | None = None):
    """The Θ-step's coordinates (C, C⁻¹) at Θ (R, D, d, K), each (R, dK, dK): for L-BFGS those
    of :func:`kron_coordinates` (ε: the E-step's at Θ, computed when not given); for Adam,
    whose moment estimates need coordinates that stay, the whitened features I_d ⊗ W of
    :func:`whitening` (independent of ε, which the gauge step rescales); the identity when
    ``settings.precondition`` is False."""
    r, _, d, k = theta.shape
    if not settings.precondition:
        eye = torch.eye(d * k, dtype=theta.dtype, device=theta.device)
        return eye.expand(r, -1, -1).clone(), eye.expand(r, -1, -1).clone()
    if settings.optimizer == "adam":
        w, w_inv = whitening(problem.features, problem.smooth)[:2]
        eye_d = torch.eye(d, dtype=w.dtype, device=w.device)
        return (torch.kron(eye_d, w).expand(r, -1, -1).to(theta.dtype).clone(),
                torch.kron(eye_d, w_inv).expand(r, -1, -1).to(theta.dtype).clone())
    if eps is None:
        eps = e_step(theta, problem.features, problem.deltas, settings.lam)[0]
    return kron_coordinates(theta, eps, problem, settings.lam)


def full_objective(phi: torch.Tensor, features: torch.Tensor, deltas: torch.Tensor,
                   smooth: torch.Tensor, lam: float, gauge_step: bool = True):
    """The epoch's end: full E-step on all edges, the gauge step, and the objective there.

    Args:
        phi: (R, D, d, K); features: (E, K); deltas: (E, D); smooth: (K, K); lam: λ.

    Returns:
        ((R, D, d, K) gauge-balanced Φ, (R,) objective, (R,) data term Σ||Hε − Δ||², (R, E, d)
        ε).
    """
    with torch.no_grad():
        phi = phi.detach()
        eps, data = e_step(phi, features, deltas, lam)
        if gauge_step:
            phi, eps = rebalance(phi, eps, smooth)
        total = data + regulariser(phi, eps, smooth, lam)
    return phi, total, data, eps


def projected_loss(phi: torch.Tensor, features: torch.Tensor, deltas: torch.Tensor,
                   smooth: torch.Tensor, lam: float, smooth_weight: float = 1.0) -> torch.Tensor:
    """The objective at the closed-form E-step's ε, differentiable in Φ (the reduced objective's
    gradient, ε being optimal for Φ).

    Args:
        phi: (R, D, d, K) Θ in the coordinates of ``features`` and ``smooth``.
        features: (E', K) and deltas: (E', D) of the edges taken (all, a batch, a rank's share).
        smooth: (K, K); lam: λ.
        smooth_weight: the share of the smoothness term these edges carry (E'/E).

    Returns:
        (R,) Σ_e ||H ε_e − Δ_e||² + λΣ||ε_e||² + λ·smooth_weight·smoothness.
    """
    deltas_t = deltas.T
    h_t = tangents_t(phi, features)                                         # (R, D, d, E')
    with torch.no_grad():      # the E-step (objective.e_step) on this very H: one GEMM less
        h0 = h_t.detach()
        htd = (h0 * deltas_t[None, :, None, :]).sum(1)                     # (R, d, E')
        eps_t = edgewise.spd_solve(add_diagonal(hth_t(h0), lam), htd)    # (R, d, E')
    resid = (h_t * eps_t[:, None]).sum(2) - deltas_t                        # (R, D, E')
    return resid.pow(2).sum((1, 2)) + regulariser(phi, eps_t.transpose(1, 2), smooth, lam,
                                                  smooth_weight)


def batch_loss(phi: torch.Tensor, features: torch.Tensor, deltas: torch.Tensor,
               smooth: torch.Tensor, lam: float, idx: torch.Tensor, num_edges: int) -> torch.Tensor:
    """:func:`projected_loss` of the minibatch ``idx`` (B,) of the E edges (features (E, K),
    deltas (E, D)), its smoothness share |batch|/E: (R,) differentiable in Φ (R, D, d, K)."""
    return projected_loss(phi, features[idx], deltas[idx], smooth, lam, idx.shape[0] / num_edges)


def stationarity(theta: torch.Tensor, problem: TangentProblem, lam: float,
                 cg_iter: int = 20) -> torch.Tensor:
    """The relative decrease a Gauss–Newton step on the reduced objective predicts at Θ.

    With ε from the E-step at Θ, the gradient g of f(Θ) = min_ε L(Θ, ε) is ∂L/∂Θ (autograd), and
    the Gauss–Newton step δ solves S δ = −g (S the Schur complement of the Gauss–Newton Hessian,
    :func:`newton.newton_step`, CG to a 1e-3 relative residual); the quadratic model then
    predicts the decrease −½ gᵀδ. Zero exactly at a stationary point; near a minimum about the
    objective's relative excess over it.

    Args:
        theta: (R, D, d, K) Θ (in the problem's own coordinates).
        problem: the fitting data; lam: λ.
        cg_iter: CG iterations at most.

    Returns:
        (R,) predicted decrease / objective (NaN where the objective is not finite).
    """
    theta = theta.detach()
    with torch.no_grad():
        eps, _ = e_step(theta, problem.features, problem.deltas, lam)
        step = newton_step(theta, eps, problem, lam, torch.full((theta.shape[0],), 1e-10,
                           dtype=theta.dtype, device=theta.device), cg_iter=cg_iter,
                           cg_tol=1e-3) - theta
    with torch.enable_grad():                    # callers may hold no_grad
        var = theta.clone().requires_grad_(True)
        total = projected_loss(var, problem.features, problem.deltas, problem.smooth, lam)
        (grad,) = torch.autograd.grad(total.sum(), var)
    decrease = -0.5 * (grad * step).flatten(1).sum(1)
    out = decrease.clamp_min(0.0) / total.detach()
    return torch.where(torch.isfinite(total.detach()), out, torch.full_like(out, math.nan))


def settled(total: torch.Tensor, measure: torch.Tensor, tol: float, epoch: int) -> torch.Tensor:
    """(R,) bool: restarts needing no more Θ-steps after ``epoch`` (1-based) epochs — stationary
    (measure ≤ tol), not finite, or (from :data:`DROP_FROM` on) over 20 % above the best."""
    finite = torch.isfinite(total)
    best = total.nan_to_num(nan=math.inf).min()
    done = (measure <= tol) | ~finite            # NaN (not measured yet) is not <= tol
    if epoch >= DROP_FROM:
        done = done | (total > (1.0 + DROP_MARGIN) * best)
    return done


def argmin(values: torch.Tensor) -> int:
    """Index of the smallest value, NaN counted as +inf."""
    return int(torch.argmin(values.nan_to_num(nan=float("inf"))))


def make_optimizer(params, settings: FitSettings) -> torch.optim.Optimizer:
    """The Θ-step's optimiser over ``params``: L-BFGS (strong Wolfe, :data:`LBFGS_STEPS` per
    step, no early exit of its own: stopping is :func:`settled`'s) or Adam."""
    if settings.optimizer == "adam":
        return torch.optim.Adam(params, lr=settings.lr)
    if settings.optimizer != "lbfgs":
        raise ValueError(f"optimizer: expected one of {OPTIMIZERS}, got {settings.optimizer!r}")
    return torch.optim.LBFGS(params, lr=1.0, max_iter=LBFGS_STEPS, history_size=LBFGS_HISTORY,
                             tolerance_grad=0.0, tolerance_change=0.0,
                             line_search_fn="strong_wolfe")


def epoch_end(theta: torch.Tensor, problem: TangentProblem, settings: FitSettings,
              active: torch.Tensor, previous: torch.Tensor, measure: torch.Tensor, last: bool):
    """The gauge step and the stationarity measure after an epoch.

    The measure (a Gauss–Newton solve) is taken for the active restarts whose objective fell by
    at most :data:`MEASURE_WITHIN` · tol (relative) over the epoch, and for all active ones after
    the last epoch: a restart still falling faster is not near stationary, and its measure can
    wait (it never declares convergence early, only later).

    Args:
        theta: (R, D, d, K) Θ; problem: the fitting data; settings: λ, tol, gauge_step;
        active: (R,) bool, the restarts the epoch stepped; previous: (R,) their objective before
        it (NaN: none); measure: (R,) the last stationarity of every restart (NaN: none yet);
        last: whether this is the last epoch.

    Returns:
        ((R, D, d, K) balanced Θ, (R,) objective, (R,) data term, (R,) stationarity,
        (R, E, d) ε at the balanced Θ).
    """
    balanced, total, data, eps = full_objective(theta, problem.features, problem.deltas,
                                           problem.smooth, settings.lam, settings.gauge_step)
    fell = (previous - total) / total.abs()
    due = active & (torch.tensor(last) | ~(fell > MEASURE_WITHIN * settings.tol))
    measure = measure.clone()
    idx = due.nonzero().squeeze(-1)
    if idx.numel():
        measure[idx] = stationarity(balanced[idx], problem, settings.lam)
    return balanced, total, data, measure, eps


def active_loss(phi: torch.Tensor, active: torch.Tensor, features: torch.Tensor,
                deltas: torch.Tensor, smooth: torch.Tensor, lam: float,
                smooth_weight: float = 1.0) -> torch.Tensor:
    """Σ over the active restarts ((R,) bool) of :func:`projected_loss`: a scalar, differentiable
    in Φ (R, D, d, K), whose gradient is zero for the others (restarts are independent)."""
    idx = active.nonzero().squeeze(-1)
    return projected_loss(phi[idx], features, deltas, smooth, lam, smooth_weight).sum()


def fit(problem: FitProblem, settings: FitSettings) -> tuple[torch.Tensor, FitHistory]:
    """Fit Θ of every restart from the problem's Θ0: closed-form E-steps, an autograd Θ-step.

    Args:
        problem: the prepared fit (:func:`fit.prepare_fit`).
        settings: λ, tol, max_iter (epochs), optimizer, batch_size and lr (Adam), seed (of the
            shuffle), gauge_step, precondition.

    Returns:
        ((R, D, d, K) final Θ, history).
    """
    obj = problem.objective
    theta0 = problem.theta0.detach().to(obj.features.dtype)
    c, c_inv = coordinates(theta0, obj, settings)
    # the optimiser steps Φ, Θ = Φ C (what the Lightning module's parametrisation computes)
    phi = torch.nn.Parameter(to_theta(theta0, c_inv).contiguous())
    optimiser = make_optimizer([phi], settings)
    active = torch.ones(phi.shape[0], dtype=torch.bool, device=phi.device)
    loader = (edge_loader(obj.num_edges, settings.batch_size, settings.seed)
              if settings.optimizer == "adam" else None)

    def closure():
        optimiser.zero_grad()
        loss = active_loss(to_theta(phi, c), active, obj.features, obj.deltas, obj.smooth,
                           settings.lam)
        loss.backward()
        return loss

    measure = torch.full((phi.shape[0],), math.nan, dtype=phi.dtype, device=phi.device)
    previous = measure.clone()
    history = FitHistory()
    totals = []
    for epoch in range(1, settings.max_iter + 1):
        if loader is None:
            optimiser.step(closure)
        else:
            for (idx,) in loader:
                optimiser.zero_grad()
                active_loss(to_theta(phi, c), active, obj.features[idx], obj.deltas[idx],
                            obj.smooth, settings.lam, idx.shape[0] / obj.num_edges).backward()
                optimiser.step()
        balanced, total, data, measure, eps = epoch_end(to_theta(phi.detach(), c), obj, settings,
                                                        active, previous, measure,
                                                        epoch == settings.max_iter)
        if refresh_due(settings, previous, total, active):    # and a fresh L-BFGS memory
            c, c_inv = kron_coordinates(balanced, eps, obj, settings.lam)
            optimiser.state.clear()
        with torch.no_grad():
            phi.copy_(to_theta(balanced, c_inv))
        totals.append(total)
        previous = total
        still = active & ~settled(total, measure, settings.tol, epoch)
        if not bool(still.any()):
            history.converged = True
            break
        if not torch.equal(still, active):       # another function now: a fresh L-BFGS memory
            optimiser.state.clear()
        active = still
    objective = torch.stack(totals, 1)
    history.objective = objective.cpu().tolist()
    history.iterations = objective.shape[1]
    history.best = argmin(objective[:, -1])
    history.error = float(data[history.best]) / obj.scale
    history.stationarity = float(measure[history.best])
    return to_theta(phi.detach(), c).to(problem.theta0.dtype), history


def refresh_due(settings: FitSettings, previous: torch.Tensor, total: torch.Tensor,
                active: torch.Tensor) -> bool:
    """Whether the Θ-step's coordinates are taken afresh (:func:`kron_coordinates`) after an
    epoch, with a fresh L-BFGS memory: with the full-batch L-BFGS Θ-step, while some active
    restart's objective still fell by more than :data:`REFRESH_WHILE` (relative) over the epoch
    (or none was measured before). Later, ε and with it C barely change, and the memory of the
    valley is worth more than the new C (on arm3_weighted 93 evaluations against 140 for a
    refresh after every epoch). Adam keeps the coordinates of Θ0, and with them its moments.

    Args:
        settings: the fit's settings (optimizer, precondition).
        previous, total: (R,) objective before and after the epoch (NaN: none before).
        active: (R,) bool, the restarts the epoch stepped.
    """
    if not settings.precondition or settings.optimizer != "lbfgs":
        return False
    fell = (previous - total) / total.abs()
    return bool((~(fell <= REFRESH_WHILE) & active).any())


__all__ = ["OPTIMIZERS", "LBFGS_STEPS", "LBFGS_HISTORY", "EdgeIndices", "edge_loader",
           "whitening", "kron_coordinates", "to_theta", "coordinates", "refresh_due",
           "projected_loss", "batch_loss", "full_objective", "stationarity", "settled", "argmin",
           "make_optimizer", "epoch_end", "active_loss", "fit"]
