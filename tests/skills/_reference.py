"""Hand-written Python forms of the shipped skills' targets and costs, as they were before the
skills became YAML only: independent references that the configs must reproduce
(tests/skills/test_config.py), and ready-made samplers for tests that build their own skills."""
from __future__ import annotations

import torch

from torchmanifold.robots import rpy


def planar_tip(robot):
    """The planar task map: (B, 3) joint angles -> (B, 2) tip (x, y)."""
    return lambda q: robot.position(q)[:, :2]


def min_norm_grid() -> torch.Tensor:
    """The 21 × 31 task-space grid of §V-A1 over x ∈ [0.1, 0.6], y ∈ [0.1, 0.7]: (651, 2)."""
    xs = torch.linspace(0.1, 0.6, 21, dtype=torch.float64)
    ys = torch.linspace(0.1, 0.7, 31, dtype=torch.float64)
    return torch.stack(torch.meshgrid(xs, ys, indexing="ij"), dim=-1).reshape(-1, 2)


def upper_disc_sampler(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Uniform targets in the upper half disc x ∈ [−1, 1], y ∈ [0.05, 1], radius <= 0.98: (n, 2)."""
    out = []
    count = 0
    while count < n:
        u = torch.rand(2 * n + 16, 2, generator=generator, dtype=torch.float64)
        pts = torch.stack([2 * u[:, 0] - 1, 0.05 + 0.95 * u[:, 1]], dim=1)
        pts = pts[pts.norm(dim=1) <= 0.98]
        out.append(pts)
        count += len(pts)
    return torch.cat(out)[:n]


JOINT_WEIGHTS = (0.1,) * 7
WORKSPACE = ((0.25, 0.6), (-0.35, 0.35), (0.5, 0.95))
SHOULDER = (0.0, 0.0, 0.3105)
MIN_REACH = 0.5


def tray_costs(robot, weights=JOINT_WEIGHTS):
    """kuka_tray's J1(q) = Σ w_i q_i² and J2(q) = pitch² + roll² of the flange, (B, D) -> (B,)."""
    w = torch.tensor(weights, dtype=torch.float64)

    def j1(q):
        return (w.to(q) * q.pow(2)).sum(-1)

    def j2(q):
        angles = rpy(robot.fk(q)[:, :3, :3])
        return angles[:, 0].pow(2) + angles[:, 1].pow(2)

    return j1, j2


def workspace_sampler(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Uniform flange positions in kuka_tray's box at least MIN_REACH from the shoulder: (n, 3)."""
    lo = torch.tensor([w[0] for w in WORKSPACE], dtype=torch.float64)
    hi = torch.tensor([w[1] for w in WORKSPACE], dtype=torch.float64)
    shoulder = torch.tensor(SHOULDER, dtype=torch.float64)
    out, count = [], 0
    while count < n:
        x = lo + torch.rand(2 * n + 8, 3, generator=generator, dtype=torch.float64) * (hi - lo)
        x = x[(x - shoulder).norm(dim=1) >= MIN_REACH]
        out.append(x)
        count += len(x)
    return torch.cat(out)[:n]

