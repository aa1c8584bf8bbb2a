"""The KUKA LWR tray-carrying skill (§VI-A)."""
from __future__ import annotations

import torch

from ..robots import load_robot, rpy
from .config import skill_from_config
from .skill import Skill

# w of J1 = Σ w q² (§VI-A leaves it open). 0.1 makes keeping the tray flat the dominant term, as
# in the paper's Table I (J2 ≈ 0.012 against J1 ≈ 0.7 on the manifold): the oracle's optima then
# have J1 ≈ 0.44, J2 ≈ 0.017, a mean tilt of 0.13 rad. With w = 1 the optima tilted the tray by
# 0.85 rad on average — no longer a tray-carrying skill.
JOINT_WEIGHTS = (0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1)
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


SHOULDER = (0.0, 0.0, 0.3105)
MIN_REACH = 0.5


def workspace_sampler(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Uniform flange positions in a box in front of the robot (x ∈ [0.25, 0.6],
    y ∈ [−0.35, 0.35], z ∈ [0.5, 0.95] m) at least 0.5 m from the shoulder: (n, 3).

    Closer targets make the optimal arm fold back onto a second branch of solutions (the elbow
    at its −120° limit, twice the cost), so the optima jump there and the data would not be one
    smooth manifold. Unreachable targets are discarded by the oracle."""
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


#: §VI-A: min J1 + J2 s.t. the flange reaches x, J1 = Σ 0.1 q², J2 = pitch² + roll² of the flange;
#: targets in WORKSPACE at least MIN_REACH from the shoulder; the oracle also starts at q = 0
KUKA_TRAY = {
    "name": "kuka_tray", "robot": "kuka", "version": "3",
    "task": {"type": "position"},
    "cost": {"type": "sum", "terms": [
        {"type": "joint_quadratic", "weights": list(JOINT_WEIGHTS), "centre": [0.0] * 7},
        {"type": "tip_orientation", "angles": ["roll", "pitch"]}]},
    "targets": {"type": "box", "low": [w[0] for w in WORKSPACE], "high": [w[1] for w in WORKSPACE],
                "centre": list(SHOULDER), "min_distance": MIN_REACH},
    "oracle": {"starts": 16},
    "initial": "zeros",
}


def kuka_tray() -> Skill:
    """§VI-A: min J1 + J2 s.t. the flange reaches the target position (:data:`KUKA_TRAY`)."""
    return skill_from_config(KUKA_TRAY, load_robot("kuka"))
