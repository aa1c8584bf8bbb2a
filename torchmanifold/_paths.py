"""Polylines: validation, arc length, resampling by arc length — shared by the skills
(demonstrations resampled for learning) and the planners (paths resampled to T waypoints).

A path is a (B, T, D) batch of waypoint sequences.
"""
from __future__ import annotations

import torch

from ._checks import FLOAT_DTYPES, check_finite


def check_path(name: str, path) -> torch.Tensor:
    """Validate a (B, T, D) float path of finite values with T >= 2."""
    if not isinstance(path, torch.Tensor) or path.dtype not in FLOAT_DTYPES:
        raise ValueError(f"{name}: expected a float32 or float64 tensor of shape (B, T, D)")
    if path.dim() != 3 or path.shape[1] < 2:
        raise ValueError(f"{name}: expected shape (B, T, D) with T >= 2, got {tuple(path.shape)}")
    return check_finite(name, path)


def segment_lengths(path: torch.Tensor) -> torch.Tensor:
    """(B, T, D) -> (B, T-1) lengths of consecutive segments."""
    return (path[:, 1:] - path[:, :-1]).norm(dim=-1)


def cumulative_length(path: torch.Tensor) -> torch.Tensor:
    """(B, T, D) -> (B, T) arc length at each waypoint (0 at the first)."""
    seg = segment_lengths(path)
    return torch.cat([seg.new_zeros(seg.shape[0], 1), seg.cumsum(-1)], dim=1)


def path_length(path: torch.Tensor) -> torch.Tensor:
    """Polyline length: the sum of the segments' Euclidean lengths.

    Args:
        path: (B, T, D) float32 or float64 waypoints, T >= 1 (a path of one waypoint has length 0;
            NaN or Inf entries give a NaN or Inf length).

    Returns:
        (B,) lengths >= 0, in the path's dtype and on its device.

    Raises:
        ValueError: ``path`` not a float tensor of shape (B, T, D).
    """
    if not isinstance(path, torch.Tensor) or path.dtype not in FLOAT_DTYPES or path.dim() != 3:
        raise ValueError(f"path: expected a float32 or float64 tensor of shape (B, T, D), got "
                         f"{type(path).__name__} {tuple(getattr(path, 'shape', ()))}")
    return segment_lengths(path).sum(-1)


def locate(path: torch.Tensor, cum: torch.Tensor, s: torch.Tensor):
    """The segment and its end points at arc lengths s along each polyline.

    Args:
        path: (B, S, D) polylines; cum: (B, S) cumulative arc length; s: (B, T) arc lengths.

    Returns:
        ((B, T) fraction along the segment in [0, 1], (B, T, D) its start, (B, T, D) its end).
    """
    num = path.shape[1]
    idx = (torch.searchsorted(cum.contiguous(), s.contiguous(), right=True) - 1).clamp(0, num - 2)
    start = cum.gather(1, idx)
    seg = cum.gather(1, idx + 1) - start
    w = ((s - start) / seg.clamp_min(torch.finfo(path.dtype).tiny)).clamp(0.0, 1.0)
    d = path.shape[-1]
    p0 = path.gather(1, idx[..., None].expand(-1, -1, d))
    p1 = path.gather(1, (idx + 1)[..., None].expand(-1, -1, d))
    return w, p0, p1


def interpolate(path: torch.Tensor, cum: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Points at arc lengths s along each polyline: (B, S, D), (B, S), (B, T) -> (B, T, D)."""
    w, p0, p1 = locate(path, cum, s)
    return p0 + w[..., None] * (p1 - p0)


def resample_path(path: torch.Tensor, num_points: int) -> torch.Tensor:
    """Waypoints evenly spaced by arc length along each polyline; the endpoints are kept exactly.

    Args:
        path: (B, S, D) polylines, S >= 2 (repeated points are fine).
        num_points: T' >= 2 waypoints wanted.

    Returns:
        (B, T', D) in the path's dtype, on its device; each resampled point lies on the input
        polyline. A path of zero length becomes T' copies of its point.

    Raises:
        ValueError: ``path`` not a finite float32/float64 (B, S, D) tensor with S >= 2, or
            ``num_points`` not an integer >= 2.
    """
    path = check_path("path", path)
    if not isinstance(num_points, int) or num_points < 2:
        raise ValueError(f"num_points: expected an integer >= 2, got {num_points!r}")
    cum = cumulative_length(path)                                        # (B, S)
    frac = torch.linspace(0.0, 1.0, num_points, dtype=path.dtype, device=path.device)
    out = interpolate(path, cum, cum[:, -1:] * frac)
    out[:, 0], out[:, -1] = path[:, 0], path[:, -1]
    return out
