"""Radial basis function features of the tangent-space model (§III-C).

f^k(x) = exp(-||x - μ_k||² / (2σ²)), with centres μ from k-means on the data and one bandwidth σ
set to twice the mean distance from each centre to its nearest other centre, which keeps the space
between kernels covered.
"""
from __future__ import annotations

import torch
from torch import nn

from .._ops import squared_distances


def kmeans_centres(x: torch.Tensor, num_kernels: int, seed: int = 0) -> torch.Tensor:
    """K-means centres of the data.

    Args:
        x: (N, D) data, N >= num_kernels.
        num_kernels: K.
        seed: k-means initialisation seed.

    Returns:
        (K, D) centres, same dtype and device as ``x``.
    """
    from sklearn.cluster import KMeans      # here, not at import: sklearn takes ~1 s to import

    km = KMeans(n_clusters=num_kernels, n_init=10, random_state=seed)
    km.fit(x.detach().cpu().double().numpy())
    return torch.as_tensor(km.cluster_centers_, dtype=x.dtype, device=x.device)


def bandwidth(centres: torch.Tensor) -> torch.Tensor:
    """σ = 2 × the mean distance from each centre to its nearest other centre.

    Args:
        centres: (K, D), K >= 2.

    Returns:
        () scalar tensor.
    """
    dist = torch.cdist(centres, centres)
    dist.fill_diagonal_(float("inf"))
    return 2.0 * dist.min(dim=1).values.mean()


def rbf_features(x: torch.Tensor, centres: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Gaussian RBF features.

    Args:
        x: (B, D) states.
        centres: (K, D) centres μ.
        sigma: () bandwidth σ, or (K,) one per kernel.

    Returns:
        (B, K) features f(x).
    """
    # ||x||² + ||μ||² − 2 x·μ: one matmul instead of a (B, K, D) difference tensor, and
    # differentiable everywhere (cdist's gradient is undefined at distance 0)
    return torch.exp(-squared_distances(x, centres) / (2.0 * sigma * sigma))


class RBFFeatures(nn.Module):
    """The RBF layer f(x) = [f¹(x) … f^K(x)] of the tangent-space model (§III-C).

    The centres and the bandwidth are buffers, not parameters (the paper fixes them by k-means
    before fitting Θ), so ``.to(device, dtype)`` moves them and the optimiser leaves them alone.
    The maths is :func:`rbf_features`, which the solvers' feature tables call too.

    Args:
        centres: (K, D) centres μ.
        sigma: () or scalar bandwidth σ > 0, or (K,) one per kernel (a piecewise model's
            pieces keep their own).
    """

    def __init__(self, centres: torch.Tensor, sigma):
        super().__init__()
        if not isinstance(centres, torch.Tensor) or centres.dim() != 2:
            raise ValueError("centres: expected a (K, D) tensor")
        sigma = torch.as_tensor(sigma, dtype=centres.dtype, device=centres.device)
        if sigma.shape not in ((), (centres.shape[0],)) or not bool((sigma > 0).all()):
            raise ValueError(f"sigma: expected a positive scalar or (K,) = ({centres.shape[0]},) "
                             f"positive values, got {sigma}")
        self.register_buffer("centres", centres.detach().clone())
        self.register_buffer("sigma", sigma.detach().clone())

    @property
    def num_kernels(self) -> int:
        """K."""
        return self.centres.shape[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Features of x. x: (B, D) -> (B, K), in x's dtype and on its device."""
        return rbf_features(x, self.centres.to(x), self.sigma.to(x))

    def extra_repr(self) -> str:
        sigma = (f"{float(self.sigma):.4g}" if self.sigma.dim() == 0
                 else f"{float(self.sigma.min()):.4g}..{float(self.sigma.max()):.4g}")
        return f"K={self.num_kernels}, D={self.centres.shape[1]}, sigma={sigma}"


def init_features(states: torch.Tensor, num_kernels: int, seed: int = 0):
    """k-means centres and their bandwidth for the states. Returns ((K, D) centres, () σ)."""
    centres = kmeans_centres(states, num_kernels, seed=seed)
    return centres, bandwidth(centres)


__all__ = ["RBFFeatures", "kmeans_centres", "bandwidth", "rbf_features", "init_features"]
