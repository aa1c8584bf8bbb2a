"""The pure maths of the tangent field H_θ (§III-A): Θ and RBF features in, tangent bases out.

:class:`~.model.TangentSpaceModel` (the ``nn.Module`` holding Θ and the features' buffers) and the
solvers' cast cache (:class:`torchmanifold.planning.frames.TangentField`) both evaluate H_θ
through these functions, so there is one formula.
"""
from __future__ import annotations

import torch


def theta_rows(theta: torch.Tensor) -> torch.Tensor:
    """Θ (D, d, K) as the (K, D d) matrix that maps features to H: :func:`tangent_of_features`."""
    dim, d, k = theta.shape
    return theta.permute(2, 0, 1).reshape(k, dim * d)


def tangent_of_features(f: torch.Tensor, rows: torch.Tensor, dim: int, d: int) -> torch.Tensor:
    """H_θ from RBF features, the model's one formula: H[b, a, j] = Σ_k Θ[a, j, k] f[b, k].

    Args:
        f: (S, K) features; rows: (K, D d) :func:`theta_rows` of Θ; dim, d: D and d.

    Returns:
        (S, D, d).
    """
    return (f @ rows).reshape(-1, dim, d)


__all__ = ["theta_rows", "tangent_of_features"]
