"""The data's support: how far states lie from the training states (the anchors), and a
projection's path held within it.

The learnt manifold is only known near its training states; these measures say where a plan or a
projection leaves them (``support_distance``, ``extrapolation`` of the results) and hold a
projection to them (``ProjectionSettings.bound``).
"""
from __future__ import annotations

import torch

from .._ops import nearest
from .._stamps import cacheable, stamp, unchanged
from ..manifold.graph import knn
from ..manifold.model import TangentSpaceModel


def waypoint_support(model: TangentSpaceModel, path: torch.Tensor, ell: float) -> torch.Tensor:
    """(B, T, D) -> (B, T) each waypoint's distance to its nearest anchor, in units of ℓ."""
    b, t, dim = path.shape
    dist, _ = nearest(path.reshape(b * t, dim), model.anchors.to(path))
    return dist.reshape(b, t) / ell


def support_distance(model: TangentSpaceModel, path: torch.Tensor, ell: float) -> torch.Tensor:
    """(B, T, D) -> (B,) the largest distance of a waypoint to its nearest anchor, in units of ℓ."""
    return waypoint_support(model, path, ell).amax(-1)


def anchor_spacing(model: TangentSpaceModel) -> float:
    """The training states' spacing: the median distance from each to its nearest other one.

    A k-d tree query (O(N log N)) on the CPU, a search on the anchors' device elsewhere
    (:func:`~torchmanifold.manifold.graph.knn`), cached on the model for its current anchors,
    so that a bounded projection in a control loop does not search the anchors again every step.
    """
    anchors = model.anchors.detach()
    if anchors.shape[0] < 2:
        raise ValueError("model: the spacing of its training states needs at least two of them")
    cached = getattr(model, "_anchor_spacing_cache", None)
    if cached is not None and cacheable(anchors) and unchanged(anchors, cached[0]):
        return cached[1]
    nearest_other = knn(anchors, 2)[:, 1].to(anchors.device)       # a k-d tree on the CPU
    dist = (anchors.double() - anchors.double()[nearest_other]).norm(dim=-1)
    spacing = float(dist.median())                                   # the lower middle one
    if cacheable(anchors):
        object.__setattr__(model, "_anchor_spacing_cache", (stamp(anchors), spacing))
    return spacing


def hold_to_support(model: TangentSpaceModel, path: torch.Tensor, radius: float
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """Cut paths from on-manifold starts at their last waypoint within ``radius`` × the
    training states' spacing of one of them, repeating it to the end.

    Args:
        path: (B, T, D) paths whose first waypoint is a training state (or near one).

    Returns:
        ((B, T, D) cut paths, (B,) bool: cut).
    """
    b, t, _ = path.shape
    gap = waypoint_support(model, path, anchor_spacing(model))              # (B, T)
    out = gap > radius
    out[:, 0] = False                                                      # the start is kept
    cut = out.any(1)
    last = torch.where(cut, out.to(torch.int8).argmax(1) - 1, torch.full_like(cut, t - 1,
                                                                        dtype=torch.long))
    keep = torch.minimum(torch.arange(t, device=path.device)[None], last[:, None])   # (B, T)
    return path.gather(1, keep[..., None].expand_as(path)), cut


__all__ = ["anchor_spacing", "hold_to_support", "support_distance", "waypoint_support"]
