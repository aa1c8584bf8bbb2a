"""Radial basis function features of the tangent-space model (§III-C).

f^k(x) = exp(-||x - μ_k||² / (2σ²)), with centres μ from k-means on the data and one bandwidth σ
set to twice the mean distance from each centre to its nearest other centre, which keeps the space
between kernels covered.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from .._ops import row_dot, squared_distances


#: the k-means of CPU data: "sklearn" (scikit-learn's, the default, so that fits made before the
#: torch k-means existed do not change) or "torch" (:func:`torch_kmeans`, what data on any other
#: device gets)
CPU_KMEANS = "sklearn"


def kmeans_centres(x: torch.Tensor, num_kernels: int, seed: int = 0) -> torch.Tensor:
    """K-means centres of the data.

    Args:
        x: (N, D) data, N >= num_kernels.
        num_kernels: K.
        seed: k-means initialisation seed.

    Returns:
        (K, D) centres, same dtype and device as ``x``.
    """
    if x.device.type != "cpu" or CPU_KMEANS == "torch":   # on the data's device, no host copy
        return torch_kmeans(x.detach(), num_kernels, seed=seed)
    from sklearn.cluster import KMeans      # here, not at import: importing sklearn is slow

    km = KMeans(n_clusters=num_kernels, n_init=10, random_state=seed)
    km.fit(x.detach().cpu().double().numpy())
    return torch.as_tensor(km.cluster_centers_, dtype=x.dtype, device=x.device)


def torch_kmeans(x: torch.Tensor, num_kernels: int, seed: int = 0, n_init: int = 10,
                 max_iter: int = 300, tol: float = 1e-4) -> torch.Tensor:
    """K-means on the device of x (what :func:`kmeans_centres` runs off the CPU).

    scikit-learn's algorithm in torch: greedy k-means++ starts (2 + ⌊ln K⌋ candidates per
    centre, drawn in proportion to the squared distance to the nearest chosen centre), then
    Lloyd iterations until no label changes or the centres move by at most tol × the data's
    mean per-coordinate variance (summed squared moves); the n_init runs iterate together as
    one batch and the run of least inertia wins. A cluster that empties keeps its centre. The
    uniform draws come from a CPU ``torch.Generator`` seeded with ``seed`` and move to x's
    device once, so every device gets the same centres (up to rounding). Each iteration reads
    the host once (its convergence check). The draws differ from scikit-learn's, so the centres
    do too; the objective is comparable.

    Args:
        x: (N, D) data, N >= num_kernels; float32 or float64, any device.
        num_kernels: K.
        seed: seed of the generator.
        n_init: independent starts.
        max_iter: Lloyd iterations at most.
        tol: relative tolerance on the centres' moves.

    Returns:
        (K, D) centres, same dtype and device as x.
    """
    n, dim = x.shape
    k = num_kernels
    if not 1 <= k <= n:
        raise ValueError(f"num_kernels: expected 1 <= num_kernels <= N = {n}, got {k}")
    sq_x = row_dot(x, x)                                                   # (N,)
    trials = 2 + int(math.log(k))
    # every draw up front, on the CPU, moved once: the same centres on every device
    g = torch.Generator().manual_seed(seed)
    first = torch.randint(0, n, (n_init,), generator=g).to(x.device)
    draws = torch.rand(n_init, k - 1, trials, generator=g, dtype=torch.float64).to(x)

    def sq_dist(c):                     # (I, C, D) -> (I, N, C), one (N, D) × (D, I C) product
        i, m = c.shape[:2]
        part = (x @ c.reshape(i * m, dim).T).reshape(n, i, m).transpose(0, 1)
        return (row_dot(c, c)[:, None, :] - 2.0 * part + sq_x[None, :, None]).clamp_min(0.0)

    # greedy k-means++ (scikit-learn's _kmeans_plusplus), the n_init starts at once
    centres = [x[first]]                                                   # [(I, D)]
    closest = sq_dist(x[first][:, None])[..., 0]                           # (I, N)
    for j in range(k - 1):
        pot = closest.sum(-1, keepdim=True)                                # (I, 1)
        r = draws[:, j] * pot                                              # (I, trials)
        cand = torch.searchsorted(closest.cumsum(-1), r).clamp_max(n - 1)  # (I, trials)
        dist = torch.minimum(closest[:, None, :],
                             sq_dist(x[cand]).transpose(1, 2))             # (I, trials, N)
        best = dist.sum(-1).argmin(-1)                                     # (I,)
        rows = torch.arange(n_init, device=x.device)
        centres.append(x[cand[rows, best]])
        closest = dist[rows, best]
    c = torch.stack(centres, 1)                                            # (I, K, D)
    # Lloyd iterations
    limit = tol * x.var(0, correction=0).mean()
    labels = None
    for _ in range(max_iter):
        prev, labels = labels, sq_dist(c).argmin(-1)                       # (I, N)
        onehot = torch.nn.functional.one_hot(labels, k).to(x.dtype)        # (I, N, K)
        counts = onehot.sum(1)                                             # (I, K)
        sums = onehot.transpose(1, 2) @ x                                  # (I, K, D)
        new = torch.where(counts[..., None] > 0, sums / counts.clamp_min(1)[..., None], c)
        shift = (new - c).pow(2).sum((1, 2))                               # (I,)
        c = new
        done = shift <= limit            # or, as scikit-learn's strict test, no label changed
        if prev is not None:
            done = done | (labels == prev).all(-1)
        if bool(done.all()):             # the iteration's one host read
            break
    inertia = sq_dist(c).amin(-1).sum(-1)                                  # (I,)
    return c[inertia.argmin()]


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
