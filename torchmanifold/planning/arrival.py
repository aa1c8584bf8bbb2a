"""Walks that did not arrive, and the time law of demonstration motions (§VIII).

**Recovery.** A walk along the learnt field (:mod:`.walk`) that has not reached its target
within its step cap failed for one of three reasons (:data:`REASONS`): it *left the support*
(a point farther than the support radius from every training state: it slid along the tangent
line of a training state at an end of the data), it *oscillated* (it came no closer to its
target, measured along the demonstrations, over the last quarter of its steps: it stalls or
swings between neighbouring training states where the learnt tangent is off the demonstrations'
direction), or it ran out of steps while still progressing (*max iterations*). Its safe state
is the first point, before it left the support, where it was closest to the target along the
demonstrations (the training data's replay graph, :mod:`.replay`): the walk is cut there and,
where recovery is on, continued from that point's nearest training state along the shortest
path through the demonstrations to the target — the stable pull back along the data.

**Time law.** A motion is timed from the demonstrations' speed along the manifold: each segment
takes its length over the demonstrated speed at the training state nearest its midpoint (a
floor keeps the demonstrations' rests at their ends from taking forever).
"""
from __future__ import annotations

import torch

from ..manifold.graph import follow
from .replay import to_go
from .trajectory import Trajectory, resample_path, timed_path

ARRIVED, LEFT_SUPPORT, OSCILLATION, MAX_ITERATIONS = range(4)
REASONS = ("arrived", "left the support", "oscillation", "max iterations")
STALL_SHARE = 0.25      # an oscillating walk made no progress over this share of its last steps


def reason_names(status: torch.Tensor) -> list[str]:
    """(B,) status codes -> their :data:`REASONS`."""
    return [REASONS[int(s)] for s in status.tolist()]


def recover(points: torch.Tensor, anchors: torch.Tensor, links, target: torch.Tensor, *,
            support: float, num_points: int, replay: bool
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Failed walks cut at their safe state and (``replay``) continued along the data.

    Args:
        points: (b, k + 1, D) the walks' points (all of their k steps); anchors: (N, D);
        links: the replay graph (:func:`~.replay.replay_links`); target: (b, D);
        support: the support radius (data units); num_points: T; replay: continue along the
            demonstrations to the target (else end at the safe state).

    Returns:
        ((b, T, D) paths, (b,) status codes (:data:`REASONS`, never ``ARRIVED``), (b,) the
        step the walk was cut at).
    """
    b, length, _ = points.shape
    n = anchors.shape[0]
    d2 = torch.cdist(points, anchors[None].expand(b, -1, -1))                    # (b, L, N)
    dmin, j = d2.min(-1)
    t_node = torch.cdist(target[:, None], anchors[None].expand(b, -1, -1))[:, 0].argmin(-1)
    dist, pred = to_go(links, n, t_node)                          # (b, N) each: one tree per walk
    progress = dist.gather(1, j)                                                  # (b, L)
    slot = torch.arange(length, device=points.device)[None]
    outside = dmin >= support * (1 - 1e-9)          # at the walk's clamp: it tried to leave
    first_out = torch.where(outside, slot, length).amin(1)                         # (b,)
    progress = torch.where(slot < first_out[:, None], progress, torch.inf)
    cut = progress.argmin(1)                               # the first point of least to-go
    tail = length - max(1, int(STALL_SHARE * length))
    status = torch.where(first_out < length, LEFT_SUPPORT,
                         torch.where(cut < tail, OSCILLATION, MAX_ITERATIONS))
    cut_point = points.gather(1, cut[:, None, None].expand(-1, 1, points.shape[-1]))
    walked = torch.where((slot <= cut[:, None])[..., None], points, cut_point)   # (b, L, D)
    if replay:
        nodes = follow(pred, j.gather(1, cut[:, None])[:, 0])                    # (b, S)
        polyline = torch.cat([walked, anchors[nodes], target[:, None]], 1)
    else:
        polyline = walked
    return resample_path(polyline, num_points), status, cut


def demonstration_times(path: torch.Tensor, anchors: torch.Tensor, speed: torch.Tensor,
                        floor: float) -> Trajectory:
    """A motion timed from the demonstrated speed: (B, T, D) -> Trajectory with ``times``.

    Args:
        path: (B, T, D); anchors: (N, D) training states; speed: (N,) demonstrated speed at
            them (data units per second); floor: the least speed used (> 0).
    """
    mid = 0.5 * (path[:, 1:] + path[:, :-1])                                      # (B, T−1, D)
    near = torch.cdist(mid, anchors[None].expand(path.shape[0], -1, -1)).argmin(-1)
    v = speed[near].clamp_min(floor)
    seg = (path[:, 1:] - path[:, :-1]).norm(dim=-1)
    dt = seg / v + 1e-9                        # a repeated waypoint still takes a little time
    times = torch.cat([dt.new_zeros(dt.shape[0], 1), dt.cumsum(1)], 1)
    return timed_path(path, times)


__all__ = ["ARRIVED", "LEFT_SUPPORT", "MAX_ITERATIONS", "OSCILLATION", "REASONS",
           "demonstration_times", "reason_names", "recover"]
