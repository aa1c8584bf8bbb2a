"""Motions from a new start blended over the demonstrations (``GenerationSettings.blend``).

A start between demonstrations is not on any one of them. Projecting it from its nearest
training state (the default) snaps the motion onto the nearest demonstration at once, and the
walk then follows that one: on LASA's held-out starts most of the difference to the held-out
demonstration is in the first tenth of the path, where the motion jumps, and the rest is the
spread between demonstrations. Blended, the motion is a kernel regression over the
demonstrations of walks on the learnt manifold:

1. on every demonstration s, the training state a_s nearest the start (at distance r_s);
2. from each a_s the walk along the learnt field to the goal (one batch of B·S walks), each
   resampled to T waypoints evenly by arc length;
3. their mean with weights w_s ∝ exp(−(r_s / (blend × ℓ))²) waypoint by waypoint (the same
   arc-length fraction), so the motion runs among the demonstrations around the start;
4. the start's remaining offset from that mean's first waypoint faded out linearly along the
   waypoints (the motion starts at the start and ends at the mean's end, the goal).
"""
from __future__ import annotations

import torch

WEIGHT_FLOOR = 1e-3     # walks with less weight do not set the blended motion's status


def nearest_per_demonstration(start: torch.Tensor, anchors: torch.Tensor, demos: torch.Tensor,
                              count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """((B, S) distance to, (B, S) index of) the nearest training state of each of the S
    demonstrations (``demos`` (N,) ids in 0..S−1)."""
    d = torch.cdist(start, anchors)                                                 # (B, N)
    own = demos[None, None, :] == torch.arange(count, device=start.device)[None, :, None]
    return torch.where(own, d[:, None, :], torch.inf).min(-1)


def blend_paths(start: torch.Tensor, paths: torch.Tensor, distance: torch.Tensor,
                width: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, D) starts, (B, S, T, D) walks, (B, S) distances, width (data units) -> ((B, T, D)
    the blended motions from the starts, (B, S) the weights)."""
    w = torch.softmax(-(distance / width) ** 2, dim=1)                              # (B, S)
    mean = (w[..., None, None] * paths).sum(1)                                      # (B, T, D)
    fade = torch.linspace(1.0, 0.0, paths.shape[2], dtype=paths.dtype, device=paths.device)
    return mean + fade[None, :, None] * (start - mean[:, 0])[:, None], w


__all__ = ["WEIGHT_FLOOR", "blend_paths", "nearest_per_demonstration"]
