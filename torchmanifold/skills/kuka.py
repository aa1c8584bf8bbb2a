"""The KUKA LWR tray-carrying skill (§VI-A)."""
from __future__ import annotations

import torch

from ..robots import load_robot, rpy
from .oracle import OracleSettings
from .skill import Skill

JOINT_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
WORKSPACE = ((0.25, 0.6), (-0.35, 0.35), (0.5, 0.95))


def tray_costs(robot, weights=JOINT_WEIGHTS):
    """J1(q) = Σ w_i q_i² and J2(q) = pitch² + roll² of the flange, both (B, D) -> (B,).

    The tray is flat when the flange's z axis is vertical, as at q = 0, so roll = pitch = 0."""
    w = torch.tensor(weights, dtype=torch.float64)

    def j1(q):
        return (w.to(q) * q.pow(2)).sum(-1)

    def j2(q):
        angles = rpy(robot.fk(q)[:, :3, :3])
        return angles[:, 0].pow(2) + angles[:, 1].pow(2)

    return j1, j2


def workspace_sampler(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Uniform flange positions in a box in front of the robot (x ∈ [0.25, 0.6],
    y ∈ [−0.35, 0.35], z ∈ [0.5, 0.95] m): (n, 3). Unreachable ones are discarded by the oracle."""
    lo = torch.tensor([w[0] for w in WORKSPACE], dtype=torch.float64)
    hi = torch.tensor([w[1] for w in WORKSPACE], dtype=torch.float64)
    return lo + torch.rand(n, 3, generator=generator, dtype=torch.float64) * (hi - lo)


def kuka_tray() -> Skill:
    """§VI-A: min J1 + J2 s.t. the flange reaches the target position."""
    robot = load_robot("kuka")
    j1, j2 = tray_costs(robot)
    return Skill(robot, cost=lambda q: j1(q) + j2(q), sampler=workspace_sampler,
                 name="kuka_tray", version="1", oracle=OracleSettings(starts=16),
                 initial=torch.zeros(1, robot.dof, dtype=torch.float64))
