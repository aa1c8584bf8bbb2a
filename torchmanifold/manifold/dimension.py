"""Choosing the manifold dimension d by cross-validation (§III-D).

Models of d = 1 … D−1 are fitted on part of the neighbour pairs and scored on the held-out pairs
by the fraction of their differences that the learnt tangent space does not explain,
e(d) = Σ ||(I − P(x̄)) Δ||² / Σ ||Δ||². e falls steeply while d is below the intrinsic dimension
and flattens after it; the elbow — the first d after which one more dimension explains less
than 1 % of the held-out differences — is the choice.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .graph import NeighbourGraph
from .model import TangentSpaceModel
from .objective import build_problem, random_theta
from .rbf import init_features


@dataclass(frozen=True)
class DimensionChoice:
    """Result of :func:`select_dimension`.

    Attributes:
        d: the chosen dimension.
        dims: the dimensions tried (1 … D−1).
        errors: held-out error e(d) for each, averaged over folds.
        train_errors: the fitting error for each.
    """

    d: int
    dims: list[int]
    errors: list[float]
    train_errors: list[float]

    def as_dict(self) -> dict:
        return {"d": self.d, "dims": list(self.dims), "heldout_error": list(self.errors),
                "train_error": list(self.train_errors)}

    def table(self) -> str:
        """A plain-text table of the selection."""
        rows = ["d  held-out error  train error"]
        for d, e, t in zip(self.dims, self.errors, self.train_errors):
            mark = "  <- chosen" if d == self.d else ""
            rows.append(f"{d:<2} {e:14.3e} {t:12.3e}{mark}")
        return "\n".join(rows)


def heldout_error(model: TangentSpaceModel, states: torch.Tensor, edges: torch.Tensor) -> float:
    """Fraction of the held-out differences off the learnt tangent spaces.

    Args:
        model: a fitted model.
        states: (N, D); edges: (E, 2) held-out pairs.
    """
    xi, xj = states[edges[:, 0]], states[edges[:, 1]]
    delta = xj - xi
    with torch.no_grad():
        basis = model.orthonormal_basis(0.5 * (xi + xj))
        along = basis @ (basis.transpose(1, 2) @ delta[..., None])
    return float((delta - along.squeeze(-1)).pow(2).sum() / delta.pow(2).sum())


def elbow(errors: list[float], tol: float = 0.01) -> int:
    """Index (into ``errors``, for d = 1 … D−1) of the elbow: the first d after which one more
    dimension explains less than ``tol`` of the held-out differences, e(d) − e(d+1) < tol, with
    e(D) = 0 (a D-dimensional tangent space explains everything)."""
    e = [float(v) for v in errors] + [0.0]
    for i in range(len(errors)):
        if e[i] - e[i + 1] < tol:
            return i
    return len(errors) - 1


def select_dimension(states: torch.Tensor, graph: NeighbourGraph, *, num_kernels: int,
                     lam: float = 1e-3, seed: int = 0, restarts: int = 3, max_iter: int = 200,
                     tol: float = 1e-3, folds: int = 3, dims=None,
                     elbow_tol: float = 0.01, features=None) -> DimensionChoice:
    """Cross-validate d over held-out neighbour differences and choose the elbow.

    Args:
        states: (N, D) training states.
        graph: their neighbourhood graph.
        num_kernels: K for every model.
        folds: number of folds over the edges.
        dims: dimensions to try (default 1 … D−1).
        elbow_tol: the share of held-out difference energy one more dimension must explain.
        features: optional ((K, D) centres, σ) already computed for these states.

    Returns:
        The choice and its table.
    """
    from .fit import FitSettings, fit_als

    dim = states.shape[1]
    dims = list(dims) if dims is not None else list(range(1, dim))
    if dim < 2:
        raise ValueError("states: cannot choose a manifold dimension for D < 2")
    if folds < 2:
        raise ValueError(f"folds: expected at least 2, got {folds}")
    edges = graph.edges
    perm = torch.randperm(len(edges), generator=torch.Generator().manual_seed(seed))
    parts = perm.chunk(folds)
    if features is None or features[0] is None:
        features = init_features(states, num_kernels, seed)
    centres, sigma = features
    errors, train_errors = [], []
    for d in dims:
        held, fit_err = [], []
        for f, test in enumerate(parts):
            train = torch.cat([p for i, p in enumerate(parts) if i != f])
            problem = build_problem(states, edges[train], centres, sigma)
            settings = FitSettings(d=d, num_kernels=num_kernels, lam=lam, restarts=restarts,
                                   max_iter=max_iter, tol=tol, seed=seed)
            gen = torch.Generator().manual_seed(seed + f)
            theta0 = random_theta(restarts, dim, d, num_kernels, dtype=states.dtype,
                                  device=states.device, generator=gen)
            theta, history = fit_als(problem, theta0, settings)
            model = TangentSpaceModel(centres, sigma, d, states, theta=theta[history.best])
            held.append(heldout_error(model, states, edges[test]))
            fit_err.append(history.error)
        errors.append(sum(held) / len(held))
        train_errors.append(sum(fit_err) / len(fit_err))
    choice = dims[elbow(errors, elbow_tol)]
    return DimensionChoice(d=choice, dims=dims, errors=errors, train_errors=train_errors)
