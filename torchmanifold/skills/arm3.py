"""Skills of the planar 3-link arm (§V): minimum-norm and weighted reaching.

Both are skill configs (:mod:`.config`; configs/skill/arm3_*.yaml hold the same dicts, a test
checks it); the sampler and grid functions below are the Python forms of their targets.
"""
from __future__ import annotations

import torch

from ..robots import load_robot
from .config import skill_from_config
from .skill import Skill

WEIGHTS = (4.0, 2.0, 1.0)

#: §V-A1: min ||q||² s.t. the tip reaches x, targets on the 21 × 31 grid (the region y >= 0.1
#: keeps away from y = 0, where the mirror-symmetric optima tie)
ARM3_MIN_NORM = {
    "name": "arm3_min_norm", "robot": "arm3", "version": "1",
    "task": {"type": "position", "axes": ["x", "y"]},
    "cost": {"type": "joint_quadratic", "weights": [1.0, 1.0, 1.0], "centre": [0.0, 0.0, 0.0]},
    "targets": {"type": "grid", "low": [0.1, 0.1], "high": [0.6, 0.7], "num": [21, 31]},
}

#: §V-B1: min ||w ∘ q||² with w = (4, 2, 1) (weights w² = 16, 4, 1), uniform targets in the upper
#: half disc x ∈ [−1, 1], y ∈ [0.05, 1], radius <= 0.98 (the full stretch, 1, is singular)
ARM3_WEIGHTED = {
    "name": "arm3_weighted", "robot": "arm3", "version": "1",
    "task": {"type": "position", "axes": ["x", "y"]},
    "cost": {"type": "joint_quadratic", "weights": [w * w for w in WEIGHTS],
             "centre": [0.0, 0.0, 0.0]},
    "targets": {"type": "box", "low": [-1.0, 0.05], "high": [1.0, 1.0], "max_distance": 0.98,
                "extra": 16},
}


def planar_tip(robot):
    """The planar task map: (B, 3) joint angles -> (B, 2) tip (x, y)."""
    return lambda q: robot.position(q)[:, :2]


def min_norm_grid() -> torch.Tensor:
    """The 21 × 31 task-space grid of §V-A1 over x ∈ [0.1, 0.6], y ∈ [0.1, 0.7]: (651, 2)."""
    xs = torch.linspace(0.1, 0.6, 21, dtype=torch.float64)
    ys = torch.linspace(0.1, 0.7, 31, dtype=torch.float64)
    return torch.stack(torch.meshgrid(xs, ys, indexing="ij"), dim=-1).reshape(-1, 2)


def arm3_min_norm() -> Skill:
    """§V-A1: min ||q − q_c||² with q_c = 0, s.t. the tip reaches x; targets on the grid
    (:data:`ARM3_MIN_NORM`)."""
    return skill_from_config(ARM3_MIN_NORM, load_robot("arm3"))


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
    """§V-B1: min ||w ∘ q||² with w = (4, 2, 1), targets in the upper half disc
    (:data:`ARM3_WEIGHTED`)."""
    return skill_from_config(ARM3_WEIGHTED, load_robot("arm3"))
