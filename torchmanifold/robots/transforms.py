"""Rigid transforms of the robot model: relative poses, roll-pitch-yaw, constant joint motions."""
from __future__ import annotations

import math

import numpy as np
import torch

from torchmanifold._checks import as_float_tensor, check_finite

__all__ = ["relative_pose", "rpy"]


def relative_pose(T: torch.Tensor, Tr: torch.Tensor) -> torch.Tensor:
    """Poses T (..., B, 4, 4) expressed in the frame whose pose (in the same frame as T) is
    Tr (B, 4, 4): Tr⁻¹ T, with the rigid inverse written out (differentiable)."""
    Rt = Tr[:, :3, :3].transpose(-1, -2)
    R = Rt @ T[..., :3, :3]
    p = (Rt @ (T[..., :3, 3] - Tr[:, :3, 3]).unsqueeze(-1)).squeeze(-1)
    top = torch.cat([R, p.unsqueeze(-1)], dim=-1)
    bottom = torch.zeros_like(T[..., 3:, :])
    bottom[..., 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def rpy(R) -> torch.Tensor:
    """Roll, pitch, yaw of rotation matrices (ZYX convention: R = Rz(yaw) Ry(pitch) Rx(roll)).

    roll = atan2(R[2,1], R[2,2]), pitch = -asin(R[2,0]), yaw = atan2(R[1,0], R[0,0]). The asin
    argument is clamped to [-1, 1] only to absorb round-off.

    Args:
        R: (B, 3, 3) rotation matrices, float32 or float64.

    Returns:
        (B, 3) roll, pitch, yaw in radians; pitch in [-pi/2, pi/2].
    """
    R = as_float_tensor("R", R)
    if R.dim() != 3 or tuple(R.shape[1:]) != (3, 3):
        raise ValueError(f"R: expected shape (B, 3, 3), got {tuple(R.shape)}")
    check_finite("R", R)
    roll = torch.atan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -torch.asin(R[:, 2, 0].clamp(-1.0, 1.0))
    yaw = torch.atan2(R[:, 1, 0], R[:, 0, 0])
    return torch.stack([roll, pitch, yaw], dim=-1)


def joint_motion(jtype: str, axis, value: float) -> np.ndarray:
    """4x4 motion of a joint held at a constant value (rotation about / translation along axis)."""
    T = np.eye(4)
    if jtype in ("revolute", "continuous") and value != 0.0:
        x, y, z = axis
        c, s = math.cos(value), math.sin(value)
        C = 1.0 - c
        T[:3, :3] = [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]
    elif jtype == "prismatic":
        T[:3, 3] = np.asarray(axis) * value
    return T
