"""Motions from a new start blended over the demonstrations (``GenerationSettings.blend``).

A start between demonstrations is not on any one of them. Projecting it from its nearest
training state (the default) snaps the motion onto the nearest demonstration at once, and the
walk then follows that one: on LASA's held-out starts most of the difference to the held-out
demonstration is in the first tenth of the path, where the motion jumps, and the rest is the
spread between demonstrations. Blended, the motion is a kernel regression over the
demonstrations of walks on the learnt manifold:

1. on every demonstration s, the training state a_s nearest the start (at distance r_s);
2. from each a_s the walk along the learnt field to the goal *along demonstration s* (its
   re-projections only from s's training states; one batch of B·S walks), each resampled to
   T waypoints evenly by arc length. Walks free to re-project from any training state would
   hop to whichever demonstration is nearest, so that the S walks were nearly one and the
   blend collapsed onto the nearest demonstration. Kept to its
   demonstration, a walk follows that demonstration's own direction where the learnt tangent
   is far off it (:meth:`~.demonstration.DemonstrationPlanner.walk`'s ``own``);
3. their mean with weights w_s ∝ exp(−(r_s / (blend × σ))²) waypoint by waypoint (the same
   arc-length fraction), σ the demonstrations' spread (:func:`demonstration_spread`, a
   scale of the data rather than of the model's ℓ), so the motion runs among the
   demonstrations around the start;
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


def demonstration_spread(anchors: torch.Tensor, demos: torch.Tensor, count: int) -> float:
    """The demonstrations' spread: the root mean square, over the training states a of every
    demonstration s and over every other demonstration s', of the distance from a to the
    nearest training state of s' (the tube's width the demonstrations span). (N, D) anchors,
    (N,) ids in 0..S−1 -> a float in data units; 0.0 with fewer than two demonstrations."""
    if count < 2:
        return 0.0
    parts = [anchors[demos == s] for s in range(count)]
    total, n = 0.0, 0
    for s, a in enumerate(parts):
        for t, other in enumerate(parts):
            if t != s:
                d = torch.cdist(a, other).amin(1)
                total, n = total + float((d * d).sum()), n + d.numel()
    return (total / n) ** 0.5


def blend_paths(start: torch.Tensor, paths: torch.Tensor, distance: torch.Tensor,
                width: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, D) starts, (B, S, T, D) walks, (B, S) distances, width (data units) -> ((B, T, D)
    the blended motions from the starts, (B, S) the weights)."""
    w = torch.softmax(-(distance / width) ** 2, dim=1)                              # (B, S)
    mean = (w[..., None, None] * paths).sum(1)                                      # (B, T, D)
    fade = torch.linspace(1.0, 0.0, paths.shape[2], dtype=paths.dtype, device=paths.device)
    return mean + fade[None, :, None] * (start - mean[:, 0])[:, None], w


__all__ = ["WEIGHT_FLOOR", "blend_paths", "demonstration_spread", "nearest_per_demonstration"]
