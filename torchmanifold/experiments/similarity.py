"""How like the demonstrations a generated motion is, and the success test of Table IV (§VIII-D).

**DTW distance.** Both curves are resampled to 100 points evenly spaced by arc length (so the
speed along them does not matter, only their shape), then aligned by dynamic time warping with
the symmetric step weights of Sakoe & Chiba (a diagonal step counts its cost twice, a horizontal
or vertical step once) and the total divided by the two lengths' sum: the result is a mean
distance between aligned points, in the data's units.

**Success** — the same test for every method. A motion succeeds when

1. it ends within ``end_tol`` × extent of the goal (default 1 %), at the end of its rollout
   (time-limited for the baselines), and
2. its DTW distance to the nearest demonstration is at most ``dtw_tol`` × extent (default 5 %).

``extent`` is the largest side of the demonstrations' bounding box (LASA ≈ 48–52 units,
pick_place ≈ 1.9). By this distance each demonstration is, from its nearest other
demonstration, 1.9 % of the extent apart in the median over the 31 data sets (the largest:
6.2 %, one CShape demonstration; 5.3–5.7 % in GShape, WShape, Multi_Models_1): 5 % accepts a
motion as like the demonstrations as they are like each other, and rejects one that cuts across
the tube, leaves it or stalls (gmr's spurious attractors).
"""
from __future__ import annotations

import numpy as np
import torch

from .._paths import resample_path

RESAMPLE = 100
END_TOL = 0.01
DTW_TOL = 0.05


def _resample(curves: np.ndarray, num: int) -> np.ndarray:
    """(P, T, D) -> (P, num, D) evenly spaced by arc length."""
    return resample_path(torch.as_tensor(curves, dtype=torch.float64), num).numpy()


def dtw(a, b, resample: int | None = RESAMPLE) -> np.ndarray:
    """Symmetric DTW distances between curves, pair by pair, vectorised over the pairs and the
    anti-diagonals of the alignment grid.

    Args:
        a: (P, T, D) curves; b: (P, N, D) curves (or (N, D), one curve for every a).
        resample: points per curve after arc-length resampling (None: as given).

    Returns:
        (P,) mean aligned-point distances.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 3:
        raise ValueError(f"a: expected shape (P, T, D), got {a.shape}")
    if b.ndim == 2:
        b = np.broadcast_to(b, (a.shape[0], *b.shape))
    if b.ndim != 3 or b.shape[0] != a.shape[0] or b.shape[2] != a.shape[2]:
        raise ValueError(f"b: expected shape ({a.shape[0]}, N, {a.shape[2]}) or (N, "
                         f"{a.shape[2]}), got {b.shape}")
    # a diverged rollout (NaN/Inf) is infinitely far from everything
    bad = ~(np.isfinite(a).all((1, 2)) & np.isfinite(b).all((1, 2)))
    a = np.where(bad[:, None, None], 0.0, a)
    b = np.where(bad[:, None, None], 0.0, b)
    if resample is not None:
        a, b = _resample(a, resample), _resample(b, resample)
    p, t, n = a.shape[0], a.shape[1], b.shape[1]
    cost = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1)          # (P, T, N)
    acc = np.full((p, t + 1, n + 1), np.inf)
    acc[:, 0, 0] = 0.0
    for k in range(2, t + n + 1):                                       # anti-diagonal i + j = k
        i = np.arange(max(1, k - n), min(t, k - 1) + 1)
        j = k - i
        c = cost[:, i - 1, j - 1]
        acc[:, i, j] = np.minimum(np.minimum(acc[:, i - 1, j] + c, acc[:, i, j - 1] + c),
                                  acc[:, i - 1, j - 1] + 2.0 * c)
    out = acc[:, t, n] / (t + n)
    return np.where(bad, np.inf, out)


def nearest_demo_dtw(curves, demonstrations) -> np.ndarray:
    """DTW distance of each curve to its nearest demonstration.

    Args:
        curves: (B, T, D); demonstrations: (S, N, D).

    Returns:
        (B,).
    """
    curves = np.asarray(curves, dtype=np.float64)
    demos = np.asarray(demonstrations, dtype=np.float64)
    bsz, s = curves.shape[0], demos.shape[0]
    a = np.repeat(curves, s, axis=0)                                    # (B S, T, D)
    b = np.tile(demos, (bsz, 1, 1))
    return dtw(a, b).reshape(bsz, s).min(1)


def success(trajectories, goal, demonstrations, extent: float, end_tol: float = END_TOL,
            dtw_tol: float = DTW_TOL) -> dict:
    """The success test of the module docstring.

    Args:
        trajectories: (B, T, D) motions (their last point is where they ended); goal: (B, D) or
            (D,); demonstrations: (S, N, D); extent: the data's length scale.

    Returns:
        dict of numpy arrays: ``success`` (B,) bool, ``end_error`` (B,) and ``dtw`` (B,), both
        relative to extent.
    """
    traj = np.asarray(trajectories, dtype=np.float64)
    goal = np.broadcast_to(np.asarray(goal, dtype=np.float64), (traj.shape[0], traj.shape[2]))
    end = np.linalg.norm(traj[:, -1] - goal, axis=-1) / extent
    shape = nearest_demo_dtw(traj, demonstrations) / extent
    end = np.where(np.isfinite(end), end, np.inf)
    return {"success": (end <= end_tol) & (shape <= dtw_tol), "end_error": end, "dtw": shape}


__all__ = ["DTW_TOL", "END_TOL", "dtw", "nearest_demo_dtw", "success"]
