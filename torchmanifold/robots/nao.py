"""NAO's quasi-static balance: stance-foot coordinates, the support polygon, static stability.

A quasi-static pose is stable when the ground projection of the whole-body centre of mass lies
inside the support polygon — the stance sole (single support) or the convex hull of both soles
(double support) — by at least a margin (§VII). The ground is the stance sole's plane: the stance
foot stands flat on the floor, so the stance sole frame is the world frame and gravity is its −z.

The support polygon of a sole is the quadrilateral of its four force-sensitive resistors (the
URDF's ``LFsr*``/``RFsr*`` frames, x ∈ [−0.030, 0.070] m, y ∈ [−0.023, 0.030] m about the
sole for the left foot): the region where NAO itself measures the centre of pressure. The
moulded sole is larger (about 0.16 × 0.09 m, its toe at x ≈ 0.10 m: the foot bumpers are at
x = 0.0876 m), so this polygon is a conservative stand-in, and it comes from the URDF rather
than from outside dimensions. The qibullet URDF has no collision geometry we parse.
"""
from __future__ import annotations

import torch

from .transforms import relative_pose

__all__ = ["SOLES", "sole_polygon", "in_frame", "stance_com", "support_margin",
           "stability_margin", "static_stability"]

#: sole link -> its four force-sensitive-resistor frames, in counter-clockwise order seen from above
SOLES = {
    "l_sole": ("LFsrRR_frame", "LFsrFR_frame", "LFsrFL_frame", "LFsrRL_frame"),
    "r_sole": ("RFsrRR_frame", "RFsrFR_frame", "RFsrFL_frame", "RFsrRL_frame"),
}


def _check_sole(name, arg: str) -> str:
    if name not in SOLES:
        raise ValueError(f"{arg}: expected one of {sorted(SOLES)}, got {name!r}")
    return name


def sole_polygon(robot, sole: str) -> torch.Tensor:
    """The support polygon of one sole in that sole's own frame (fixed to the foot).

    Args:
        robot: the NAO :class:`~torchmanifold.Robot`; sole: ``"l_sole"`` or ``"r_sole"``.

    Returns:
        (V, 2) float64 vertices (V = 4), counter-clockwise.
    """
    _check_sole(sole, "sole")
    q = torch.zeros(1, robot.dof, dtype=torch.float64)
    frames = robot.link_frames(q, [sole, *SOLES[sole]])
    inv = torch.linalg.inv(frames[sole][0])
    return torch.stack([(inv @ frames[n][0])[:2, 3] for n in SOLES[sole]])


def in_frame(robot, q: torch.Tensor, names, stance: str) -> dict[str, torch.Tensor]:
    """Poses of link frames expressed in the stance sole's frame (the world of a standing robot).

    Args:
        q: (B, J) configurations; names: link names; stance: the stance sole.

    Returns:
        dict name -> (B, 4, 4) transforms, differentiable in q.
    """
    names = list(names)
    frames = robot.link_frames(q, [stance, *names])
    return {n: relative_pose(frames[n], frames[stance]) for n in names}


def stance_com(robot, q: torch.Tensor, stance: str) -> torch.Tensor:
    """Whole-body centre of mass in the stance sole's frame.

    ``robot.com`` is in the root (torso) frame; this re-expresses it where gravity is −z.

    Args:
        q: (B, J); stance: ``"l_sole"`` or ``"r_sole"``.

    Returns:
        (B, 3), differentiable in q.
    """
    _check_sole(stance, "stance")
    ts = robot.frame(q, stance)
    c = robot.com(q)
    return (ts[:, :3, :3].transpose(-1, -2) @ (c - ts[:, :3, 3]).unsqueeze(-1)).squeeze(-1)


def support_margin(point: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """Signed distance of a point to the convex hull of vertices (positive inside).

    The hull's edges are the ordered vertex pairs (i, j) with every vertex on or left of i → j;
    the margin is the smallest distance inside those edges (negative outside; outside a corner it
    is the distance to the nearer edge line, a lower bound of the true distance). Batched and
    without a hull library, so that V can be 4 (one sole) or 8 (both).

    Args:
        point: (B, 2); vertices: (B, V, 2) or (V, 2), at least 3 not collinear.

    Returns:
        (B,) signed margins.
    """
    v = vertices.expand(point.shape[0], -1, -1) if vertices.dim() == 2 else vertices
    e = v[:, None, :, :] - v[:, :, None, :]                       # (B, V, V, 2): v_j − v_i
    rel = v[:, None, None, :, :] - v[:, :, None, None, :]         # (B, V, 1, V, 2): v_k − v_i
    cross = e[:, :, :, None, 0] * rel[..., 1] - e[:, :, :, None, 1] * rel[..., 0]   # (B, V, V, V)
    length = e.norm(dim=-1)                                        # (B, V, V)
    tol = 1e-9 * (1.0 + length.amax((-1, -2), keepdim=True))
    edge = (cross >= -tol[..., None]).all(-1) & (length > tol)     # (B, V, V)
    pr = point[:, None, None, :] - v[:, :, None, :]                # (B, V, 1, 2)
    side = (e[..., 0] * pr[..., 1] - e[..., 1] * pr[..., 0]) / length.clamp_min(1e-300)
    inf = torch.full_like(side, float("inf"))
    return torch.where(edge, side, inf).amin((-1, -2))


def stability_margin(robot, q: torch.Tensor, stance: str = "l_sole",
                     double_support: bool = False) -> torch.Tensor:
    """How far inside the support polygon the CoM's ground projection lies (m; < 0 outside).

    Args:
        robot: the NAO Robot; q: (B, J); stance: the stance sole (the ground frame).
        double_support: both soles on the ground: the polygon is the hull of both.

    Returns:
        (B,) signed margins.
    """
    _check_sole(stance, "stance")
    com = stance_com(robot, q, stance)[:, :2]
    poly = sole_polygon(robot, stance).to(q)
    if not double_support:
        return support_margin(com, poly)
    other = "r_sole" if stance == "l_sole" else "l_sole"
    t = in_frame(robot, q, [other], stance)[other]
    local = sole_polygon(robot, other).to(q)
    pts = (t[:, None, :2, :2] @ local[None, :, :, None]).squeeze(-1) + t[:, None, :2, 3]
    verts = torch.cat([poly.expand(q.shape[0], -1, -1), pts], 1)
    return support_margin(com, verts)


def static_stability(robot, q: torch.Tensor, margin: float = 0.005, stance: str = "l_sole",
                     double_support: bool = False) -> torch.Tensor:
    """Quasi-static stability: the CoM's ground projection inside the support polygon by margin.

    Args:
        robot: the NAO Robot; q: (B, J) configurations.
        margin: required distance inside the polygon (m), >= 0.
        stance: the stance sole; double_support: both soles support the robot.

    Returns:
        (B,) bool.
    """
    if not isinstance(margin, (int, float)) or isinstance(margin, bool) or not margin >= 0:
        raise ValueError(f"margin: expected a number >= 0 (metres), got {margin!r}")
    with torch.no_grad():
        return stability_margin(robot, q, stance, double_support) >= margin
