"""The joint-limit active set of the path solvers: which coordinates of a waypoint are held on
a bound (:func:`face_frames`), the tangent spaces along the faces of the joint-limit box, and
how err_M measures the segments that touch the limits (:class:`FaceSegments`,
:func:`segment_mask`). The bounded err_M step itself is :func:`.steps.bounded_manifold_step`.
These run rows first (:data:`~torchmanifold._layout.ROWS`).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .._bases import householder_frame, orthonormalise
from .._ops import matvec, rmatvec
from ..manifold.limits import JointLimits
from .batch import any_rows
from .frames import TangentField


@dataclass
class FaceSegments:
    """How err_M measures the segments of paths that touch the joint limits.

    Attributes:
        rows: (B, T−1, D) 0 where both ends of the segment lie on the same bound of that joint
            (the segment runs along the face: its tangent space is H_θ with those rows zeroed),
            else 1.
        weight: (B, T−1) 0 for a segment with one end on a bound the other end is not on (it
            crosses the kink where the set of optima meets the face: neither the interior nor
            the face's tangent space holds it), else 1.
    """

    rows: torch.Tensor
    weight: torch.Tensor


#: whether segments that cross a kink carry no err_M residual (see :class:`FaceSegments`)
FREE_KINKS = True


def segment_mask(limits: JointLimits | None, path: torch.Tensor,
                 free_kinks: bool | None = None) -> "FaceSegments | None":
    """:class:`FaceSegments` of (B, T, D) paths; None when no segment touches a bound (or
    there are no limits)."""
    if limits is None:
        return None
    side = limits.side(path)
    touch = (side[:, 1:] != 0) | (side[:, :-1] != 0)
    if not any_rows(touch):
        return None
    along = (side[:, 1:] == side[:, :-1]) & (side[:, 1:] != 0)
    kink = ((side[:, 1:] != side[:, :-1]) & touch).any(-1)
    free_kinks = FREE_KINKS if free_kinks is None else free_kinks
    weight = (~kink).to(path.dtype) if free_kinks else torch.ones_like(kink, dtype=path.dtype)
    return FaceSegments((~along).to(path.dtype), weight)


def face_frames(field: TangentField, limits: JointLimits, x: torch.Tensor,
                pull: torch.Tensor | None = None, along: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames of the tangent spaces along the faces of the joint-limit box the states press on.

    A coordinate at a bound is *held* (an active set) unless the move the solver wants there —
    ``pull`` projected onto the full tangent space — points back into the box *and* no path
    neighbour lies on the same bound (``along``). A zero pull holds it, so a converged state
    stays put. The neighbour rule keeps a run of waypoints along a face on it: the learnt field
    carries on smoothly past the bound, so leaving the face in its direction would leave the
    set of optima, which runs along the face there; only a waypoint that merely touches the
    bound between interior neighbours is released. Without ``pull`` every coordinate at a
    bound is held. The frames are those of H_θ with the held rows zeroed
    (:func:`tangent_frames` with the mask).

    Args:
        x: (B, n, D) states; pull: optional (B, n, D) the solver's descent directions;
            along: optional (B, n, D) bool, a path neighbour lies on the same bound.

    Returns:
        ((B, n, D, D) frames, (B, n, D) mask: 1 free, 0 held).
    """
    b, n, dim = x.shape
    h = field.tangent(x.reshape(-1, dim)).reshape(b, n, dim, field.d)
    side = limits.side(x)
    if pull is None:
        held = side != 0
    else:
        u = orthonormalise(h)
        p = matvec(u, rmatvec(u, pull))
        held = ((side > 0) & (p >= 0)) | ((side < 0) & (p <= 0))
        if along is not None:
            held = held | ((side != 0) & along)
    mask = (~held).to(x.dtype)
    return householder_frame(h * mask[..., None]), mask


def neighbours_along(limits: JointLimits, path: torch.Tensor) -> torch.Tensor:
    """(B, T, D) -> (B, T−2, D) bool: a neighbour of the interior waypoint lies on the same
    bound of that joint as the waypoint."""
    side = limits.side(path)
    mid = side[:, 1:-1]
    return (mid != 0) & ((side[:, :-2] == mid) | (side[:, 2:] == mid))


def _bounded_rows(limits: JointLimits, *paths: torch.Tensor) -> torch.Tensor:
    """(B,) bool: some waypoint of the query lies on a bound in any of the (B, T, D) paths."""
    out = None
    for p in paths:
        at = limits.at(p).flatten(1).any(-1)
        out = at if out is None else out | at
    return out


def _pick(rows: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per query, a where rows else b (any trailing shape)."""
    return torch.where(rows.view(-1, *([1] * (a.dim() - 1))), a, b)


def path_at_limit(limits: JointLimits | None, path: torch.Tensor) -> torch.Tensor:
    """(B, T, D) -> (B,) bool: some waypoint lies on a joint limit (all False without limits)."""
    if limits is None:
        return torch.zeros(path.shape[0], dtype=torch.bool, device=path.device)
    return limits.at(path).flatten(1).any(-1)


__all__ = ["FREE_KINKS", "FaceSegments", "face_frames", "neighbours_along", "path_at_limit",
           "segment_mask"]
