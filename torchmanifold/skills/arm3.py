"""Skills of the planar 3-link arm (§V): minimum-norm and weighted reaching."""
from __future__ import annotations

import torch

from ..robots import load_robot
from .skill import Skill

WEIGHTS = (4.0, 2.0, 1.0)


def planar_tip(robot):
    """The planar task map: (B, 3) joint angles -> (B, 2) tip (x, y)."""
    return lambda q: robot.position(q)[:, :2]


def min_norm_grid() -> torch.Tensor:
    """The 21 × 31 task-space grid of §V-A1 over x ∈ [0.1, 0.6], y ∈ [0.1, 0.7]: (651, 2)."""
    xs = torch.linspace(0.1, 0.6, 21, dtype=torch.float64)
    ys = torch.linspace(0.1, 0.7, 31, dtype=torch.float64)
    return torch.stack(torch.meshgrid(xs, ys, indexing="ij"), dim=-1).reshape(-1, 2)


def arm3_min_norm() -> Skill:
    """§V-A1: min ||q − q_c||² with q_c = 0, s.t. the tip reaches x; targets on the grid (the
    region y >= 0.1 keeps away from y = 0, where the mirror-symmetric optima tie)."""
    robot = load_robot("arm3")
    return Skill(robot, cost=lambda q: q.pow(2).sum(-1), pool=min_norm_grid(),
                 task=planar_tip(robot), name="arm3_min_norm", version="1")


def upper_disc_sampler(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Uniform targets in the upper half disc x ∈ [−1, 1], y ∈ [0.05, 1], radius <= 0.98 (the
    arm's full stretch, radius 1, is a singular boundary): (n, 2)."""
    out = []
    count = 0
    while count < n:
        u = torch.rand(2 * n + 16, 2, generator=generator, dtype=torch.float64)
        pts = torch.stack([2 * u[:, 0] - 1, 0.05 + 0.95 * u[:, 1]], dim=1)
        pts = pts[pts.norm(dim=1) <= 0.98]
        out.append(pts)
        count += len(pts)
    return torch.cat(out)[:n]


def arm3_weighted() -> Skill:
    """§V-B1: min ||w ∘ q||² with w = (4, 2, 1), targets in the upper half disc."""
    robot = load_robot("arm3")
    w = torch.tensor(WEIGHTS, dtype=torch.float64)
    return Skill(robot, cost=lambda q: (q * w.to(q)).pow(2).sum(-1), sampler=upper_disc_sampler,
                 task=planar_tip(robot), name="arm3_weighted", version="1")
