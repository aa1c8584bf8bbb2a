"""The ``"autograd"`` solver: the alternation in minibatches, for data too large for one solve.

For each minibatch of neighbour pairs (edges) a closed-form E-step gives the alignment factors ε
of its edges for the current Θ (held fixed); the batch's share of the objective,
Σ_batch ||H_Θ(x̄)ε − Δ||² + λΣ||ε||² + λ(|batch|/E)·smoothness, is then differentiated in Θ and
Adam takes one step. At the end of each epoch the closed-form gauge step
(:func:`objective.rebalance`, an exact minimiser over a flat direction of the objective) is
applied and the full objective evaluated.

Adam runs on Θ in whitened feature coordinates Φ (Θ = Φ W, :func:`whitening`): RBF features
overlap so much (FᵀF has a condition number near 1e7 on typical data) that plain Adam on Θ makes
little progress, while whitened it matches ALS.

The one stopping rule (:func:`converged`): over the last ``patience`` epochs no restart's best
objective so far fell by more than ``tol`` (relative) per epoch on average. :func:`fit` is the
plain loop; the Lightning module (:mod:`..lightning`) runs the same batches, the same losses and
the same epoch end under ``trainer.fit`` (and, under DDP, each device takes its share of the
edges), so both give the same Θ.
"""
from __future__ import annotations

import torch
from torch.utils.data import DataLoader, TensorDataset, default_collate

from ..objective import TangentProblem, e_step, rebalance, regulariser, tangents
from ..problem import FitHistory, FitProblem, FitSettings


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


def coordinates(problem: TangentProblem, precondition: bool = True):
    """(W, W⁻¹, F W, W S W) of :func:`whitening`, or the identity and the problem's own F and S
    when ``precondition`` is False."""
    if precondition:
        return whitening(problem.features, problem.smooth)
    k = problem.features.shape[1]
    eye = torch.eye(k, dtype=problem.features.dtype, device=problem.features.device)
    return eye, eye, problem.features, problem.smooth


def batch_loss(phi: torch.Tensor, features: torch.Tensor, deltas: torch.Tensor,
               smooth: torch.Tensor, lam: float, idx: torch.Tensor, num_edges: int) -> torch.Tensor:
    """The batch's share of the objective, differentiable in Φ, with ε from a closed-form E-step
    on the batch held fixed: Σ_batch ||H(x̄)ε − Δ||² + λΣ_batch||ε||² + λ(|batch|/E)·smoothness.

    Args:
        phi: (R, D, d, K) Θ in the coordinates of ``features`` and ``smooth``.
        features: (E, K); deltas: (E, D); smooth: (K, K); lam: λ.
        idx: (B,) edge indices; num_edges: E.

    Returns:
        (R,) loss of each restart.
    """
    f, delta = features[idx], deltas[idx]
    with torch.no_grad():
        eps, _ = e_step(phi.detach(), f, delta, lam)                    # (R, B, d)
    h = tangents(phi, f)                                                # (R, B, D, d)
    resid = (h * eps[:, :, None, :]).sum(-1) - delta                    # (R, B, D)
    weight = idx.shape[0] / num_edges
    return resid.pow(2).sum((1, 2)) + regulariser(phi, eps, smooth, lam, weight)


def full_objective(phi: torch.Tensor, features: torch.Tensor, deltas: torch.Tensor,
                   smooth: torch.Tensor, lam: float, gauge_step: bool = True):
    """The epoch's end: full E-step on all edges, the gauge step, and the objective there.

    Args:
        phi: (R, D, d, K); features: (E, K); deltas: (E, D); smooth: (K, K); lam: λ.

    Returns:
        ((R, D, d, K) gauge-balanced Φ, (R,) objective, (R,) data term Σ||Hε − Δ||²).
    """
    with torch.no_grad():
        phi = phi.detach()
        eps, data = e_step(phi, features, deltas, lam)
        if gauge_step:
            phi, eps = rebalance(phi, eps, smooth)
        total = data + regulariser(phi, eps, smooth, lam)
    return phi, total, data


def converged(objective: torch.Tensor, tol: float, patience: int) -> bool:
    """The stopping rule after n epochs.

    Args:
        objective: (R, n) objective of every restart after each epoch.
        tol: relative decrease per epoch below which a restart has settled.
        patience: epochs over which the decrease is averaged.

    Returns:
        True when every restart's best objective so far fell by at most tol·patience (relative)
        over the last ``patience`` epochs (or is non-finite: it has nothing left to converge).
    """
    n = objective.shape[1]
    if n <= patience:
        return False
    best = torch.cummin(objective.nan_to_num(nan=float("inf")), dim=1).values
    before, now = best[:, -1 - patience], best[:, -1]
    done = ((before - now) <= tol * patience * before.abs()) | ~torch.isfinite(now)
    return bool(done.all())


def argmin(values: torch.Tensor) -> int:
    """Index of the smallest value, NaN counted as +inf."""
    return int(torch.argmin(values.nan_to_num(nan=float("inf"))))


def fit(problem: FitProblem, settings: FitSettings) -> tuple[torch.Tensor, FitHistory]:
    """Fit Θ of every restart by minibatch E-steps and Adam on whitened Θ, from the problem's Θ0.

    Args:
        problem: the prepared fit (:func:`fit.prepare_fit`).
        settings: λ, tol, patience, max_iter (epochs), batch_size, lr, seed (of the shuffle),
            gauge_step, precondition.

    Returns:
        ((R, D, d, K) final Θ, history).
    """
    obj = problem.objective
    w, w_inv, f_white, s_white = coordinates(obj, settings.precondition)
    phi = torch.nn.Parameter((problem.theta0.detach().to(f_white.dtype) @ w_inv).contiguous())
    optimiser = torch.optim.Adam([phi], lr=settings.lr)
    loader = edge_loader(obj.num_edges, settings.batch_size, settings.seed)
    totals, history = [], FitHistory()
    data = None
    for _ in range(settings.max_iter):
        for (idx,) in loader:
            optimiser.zero_grad()
            batch_loss(phi, f_white, obj.deltas, s_white, settings.lam, idx,
                       obj.num_edges).sum().backward()     # restarts are independent
            optimiser.step()
        balanced, total, data = full_objective(phi, f_white, obj.deltas, s_white, settings.lam,
                                               settings.gauge_step)
        with torch.no_grad():
            phi.copy_(balanced)
        totals.append(total)
        if converged(torch.stack(totals, 1), settings.tol, settings.patience):
            history.converged = True
            break
    objective = torch.stack(totals, 1)
    history.objective = objective.cpu().tolist()
    history.iterations = objective.shape[1]
    history.best = argmin(objective[:, -1])
    history.error = float(data[history.best]) / obj.scale
    return (phi.detach() @ w).to(problem.theta0.dtype), history


__all__ = ["EdgeIndices", "edge_loader", "whitening", "coordinates", "batch_loss",
           "full_objective", "converged", "argmin", "fit"]
