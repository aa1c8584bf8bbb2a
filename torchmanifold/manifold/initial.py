"""A data-driven starting point for fitting: aligned local PCA frames (§III-C's restarts).

The objective of Eq. 1–2 has many poor local minima: from a random Θ, about half of the ALS runs
on arm3_min_norm end with a tangent field that is twisted somewhere (an objective and a held-out
tangent sine several times the best run's), so three random restarts miss the good basin for some
seeds. Local PCA already knows each tangent plane, only not in a consistent basis; once the bases are aligned along
the neighbourhood graph, the RBF fit of them is a Θ close to the good basin, from which ALS needs few
iterations. Fitting uses it for the first restart and random Θ for the others.
"""
from __future__ import annotations

import torch

from .graph import breadth_first_tree, knn
from .rbf import rbf_features


def local_frames(states: torch.Tensor, d: int, k: int | None = None) -> torch.Tensor:
    """Top-d principal directions of each state's k nearest states (itself included).

    Args:
        states: (N, D) training states.
        d: manifold dimension.
        k: neighbourhood size, default max(2d + 2, 6), capped at N.

    Returns:
        (N, D, d) orthonormal frames, each in an arbitrary basis of its plane.
    """
    n = states.shape[0]
    k = min(n, k or max(2 * d + 2, 6))
    idx = knn(states, k)                          # a k-d tree on the CPU, on-device search else
    nbrs = states[idx.to(states.device)]                                       # (N, k, D)
    centred = nbrs - nbrs.mean(1, keepdim=True)
    _, _, vh = torch.linalg.svd(centred, full_matrices=False)
    return vh[:, :d, :].transpose(1, 2).contiguous()


def align_frames(frames: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """Rotate each frame within its plane to agree with its neighbours' (orthogonal Procrustes
    along a breadth-first tree of the graph, one batched solve per tree level, on the frames'
    device: :func:`graph.breadth_first_tree`). Only point 0's component is aligned: the frames
    of points in other components are returned as they are.

    Args:
        frames: (N, D, d) orthonormal frames.
        edges: (E, 2) edges of a graph on the N points.

    Returns:
        (N, D, d) the same planes, in bases that vary smoothly along the tree.
    """
    order, parent, sizes = breadth_first_tree(edges.to(frames.device), frames.shape[0])
    out = frames.clone()
    start = sizes[0]
    for count in sizes[1:]:                           # one tree level at a time
        child = order[start:start + count]
        par = parent[child]
        # R = argmin ||U_c R − U_p||_F over orthogonal R: R = A Bᵀ for U_cᵀ U_p = A Σ Bᵀ
        a, _, bt = torch.linalg.svd(out[child].transpose(1, 2) @ out[par])
        out[child] = out[child] @ (a @ bt)
        start += count
    return out


def frames_theta(states: torch.Tensor, frames: torch.Tensor, centres: torch.Tensor,
                 sigma: torch.Tensor, smooth: torch.Tensor, lam: float) -> torch.Tensor:
    """The Θ whose tangent basis best matches the frames: min Σ_i ||H_Θ(x_i) − U_i||² + λ tr ΘSΘᵀ.

    Args:
        states: (N, D); frames: (N, D, d); centres: (K, D); sigma: (); smooth: (K, K) the
            smoothness matrix of the fitting problem; lam: λ.

    Returns:
        (D, d, K) Θ.
    """
    n, dim, d = frames.shape
    f = rbf_features(states, centres, sigma)                                  # (N, K)
    k = f.shape[1]
    gram = f.T @ f
    # λ relative to the data term's scale, as in the fitting objective; a tiny ridge for kernels
    # that see no state
    normal = gram + lam * (gram.trace() / smooth.trace().clamp_min(1e-300)) * smooth
    normal = normal + 1e-10 * gram.trace() / k * torch.eye(k, dtype=f.dtype, device=f.device)
    sol = torch.linalg.solve(normal, f.T @ frames.reshape(n, dim * d))          # (K, D·d)
    return sol.T.reshape(dim, d, k).contiguous()


def pca_theta(states: torch.Tensor, edges: torch.Tensor, centres: torch.Tensor,
              sigma: torch.Tensor, smooth: torch.Tensor, d: int, lam: float) -> torch.Tensor:
    """Θ from aligned local PCA frames (:func:`local_frames`, :func:`align_frames`,
    :func:`frames_theta`): (D, d, K)."""
    frames = align_frames(local_frames(states, d), edges)
    return frames_theta(states, frames, centres, sigma, smooth, lam)
