"""Measures of a learnt tangent field against known tangent spaces, and the local-PCA baseline."""
from __future__ import annotations

import torch

from .._bases import orthonormalise


def subspace_sine(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Sine of the largest principal angle between span(a) and span(b).

    Args:
        a: (B, D, d) and b: (B, D, d) linearly independent spanning vectors (need not be
            orthonormal; :func:`~torchmanifold._bases.orthonormalise` makes them so).

    Returns:
        (B,) values in [0, 1]; 0 when the subspaces coincide.
    """
    qa, qb = orthonormalise(a), orthonormalise(b)
    resid = qb - qa @ (qa.transpose(1, 2) @ qb)          # part of b outside span(a)
    return torch.linalg.matrix_norm(resid, ord=2).clamp(0.0, 1.0)


def local_pca_basis(train: torch.Tensor, query: torch.Tensor, d: int, k: int = 6) -> torch.Tensor:
    """The baseline: the top-d principal directions of the k training states nearest each query.

    Args:
        train: (N, D) training states; query: (B, D); d: dimension; k: neighbours.

    Returns:
        (B, D, d) orthonormal bases.
    """
    idx = torch.cdist(query, train).topk(k, largest=False).indices     # (B, k)
    nbrs = train[idx]                                                   # (B, k, D)
    centred = nbrs - nbrs.mean(1, keepdim=True)
    _, _, vh = torch.linalg.svd(centred, full_matrices=False)
    return vh[:, :d, :].transpose(1, 2)
