"""The reference of the manifold-metric study: the true distance to the oracle's solution patch.

The arm3_min_norm oracle's solutions on its task grid, bicubically interpolated ``upsample`` times
finer, stand for the true solution manifold; a state's distance to it is taken to the nearest
dense point, along the patch's normal there inside the patch.
"""
from __future__ import annotations

import torch

GRID_SHAPE = (21, 31)          # the skill's task grid (x-major), see skills/arm3.min_norm_grid


def true_surface(pool_q: torch.Tensor, upsample: int):
    """The oracle's solution patch, densely interpolated.

    Args:
        pool_q: (651, D) the oracle's solutions on the 21 × 31 task grid, x-major.
        upsample: refinement factor of the task grid.

    Returns:
        ((P, D) dense points, (P, D) unit normals of the patch (D = 3), (P,) bool on the border,
        (R, C, D) the dense points as a grid).
    """
    import torch.nn.functional as F

    r, c = GRID_SHAPE
    if pool_q.shape[0] != r * c:
        raise ValueError(f"pool_q: expected the {r * c} grid solutions, got {pool_q.shape[0]}")
    grid = pool_q.reshape(r, c, -1).permute(2, 0, 1)[None]
    size = ((r - 1) * upsample + 1, (c - 1) * upsample + 1)
    dense = F.interpolate(grid, size=size, mode="bicubic", align_corners=True)[0].permute(1, 2, 0)
    du, dv = torch.gradient(dense, dim=(0, 1))
    normal = torch.linalg.cross(du, dv, dim=-1)
    normal = normal / normal.norm(dim=-1, keepdim=True)
    border = torch.zeros(size, dtype=torch.bool)
    border[0] = border[-1] = True
    border[:, 0] = border[:, -1] = True
    return dense.reshape(-1, 3), normal.reshape(-1, 3), border.reshape(-1), dense


def true_distance(q: torch.Tensor, surface, chunk: int = 512):
    """Distance of each state to the dense true patch.

    Args:
        q: (B, D) states; surface: :func:`true_surface`'s output.

    Returns:
        ((B,) distance, (B,) bool: the closest point is inside the patch, (B, D) closest point).
    """
    points, normals, border, _ = surface
    dist, interior, foot = [], [], []
    for i in range(0, len(q), chunk):
        qi = q[i:i + chunk]
        idx = torch.cdist(qi, points).argmin(-1)
        p, n, b = points[idx], normals[idx], border[idx]
        off = qi - p
        normal_part = (off * n).sum(-1)
        dist.append(torch.where(b, off.norm(dim=-1), normal_part.abs()))
        interior.append(~b)
        foot.append(torch.where(b[:, None], p, qi - normal_part[:, None] * n))
    return torch.cat(dist), torch.cat(interior), torch.cat(foot)


def pearson(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / (a.norm() * b.norm()))


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    def ranks(x):
        r = torch.empty_like(x)
        r[x.argsort()] = torch.arange(len(x), dtype=x.dtype)
        return r
    return pearson(ranks(a), ranks(b))


__all__ = ["GRID_SHAPE", "true_surface", "true_distance", "pearson", "spearman"]
