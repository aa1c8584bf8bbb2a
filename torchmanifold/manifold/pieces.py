"""Piecewise tangent fields: one set of kernels off the joint limits, one per limit face.

Where a skill's optimum saturates a joint limit for some targets, its set of optima is two smooth
pieces meeting at a kink: the interior piece, and the face piece that runs along the bound with
the saturated joints held. One smooth RBF field fitted across the kink rounds it off and, with
the few kernels it has, is worse everywhere. A piecewise field gives each piece its
own kernels and Θ, and picks the piece of a state by its limit pattern:

    H(x) = Σ_k Θ_k f_k(x) [piece(k) = piece(x)],

where piece(x) is face p when x's limit pattern (−1 at the lower bound, +1 at the upper one,
0 free, per joint; :func:`~.limits.limit_side`) is face p's, and the interior otherwise. It is
one linear map of masked features, so every solver that evaluates H_θ and its derivative through
the features (the planners' :class:`~torchmanifold.planning.frames.TangentField`) follows it
without change: a path that reaches a bound by a box step continues along the face's own
tangent spaces. The mask is piecewise constant, so the derivative of H within a piece is that
piece's.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .limits import DATA_ATOL, limit_side

INTERIOR = -1


@dataclass(frozen=True)
class PieceLayout:
    """Which kernels belong to which piece.

    Attributes:
        kernel_piece: (K,) int64, −1 for an interior kernel, p >= 0 for a kernel of face p.
        sides: (F, D) int8, the limit pattern of each face (−1 lower, +1 upper, 0 free).
    """

    kernel_piece: torch.Tensor
    sides: torch.Tensor

    @property
    def num_faces(self) -> int:
        return self.sides.shape[0]


def check_layout(kernel_piece, sides, num_kernels: int, dim: int, device=None
                 ) -> PieceLayout | None:
    """Validate a piece layout (both None: a field of one piece).

    Raises:
        ValueError: only one of the two given, wrong shapes, a kernel of an unknown face, a face
            without kernels, a side other than −1/0/1, or two faces with the same pattern.
    """
    if kernel_piece is None and sides is None:
        return None
    if kernel_piece is None or sides is None:
        raise ValueError("kernel_piece, sides: expected both or neither")
    kernel_piece = torch.as_tensor(kernel_piece, device=device).to(torch.int64)
    sides = torch.as_tensor(sides, device=device).to(torch.int8)
    if kernel_piece.shape != (num_kernels,):
        raise ValueError(f"kernel_piece: expected shape (K,) = ({num_kernels},), got "
                         f"{tuple(kernel_piece.shape)}")
    if sides.dim() != 2 or sides.shape[1] != dim or sides.shape[0] < 1:
        raise ValueError(f"sides: expected shape (F, D) with F >= 1 and D = {dim}, got "
                         f"{tuple(sides.shape)}")
    faces = sides.shape[0]
    if bool(((kernel_piece < INTERIOR) | (kernel_piece >= faces)).any()):
        raise ValueError(f"kernel_piece: expected values in [-1, {faces - 1}]")
    counts = torch.bincount(kernel_piece + 1, minlength=faces + 1)
    if bool((counts == 0).any()):
        raise ValueError("kernel_piece: every piece (the interior and each face) needs a kernel")
    if bool((sides.abs() > 1).any()) or bool((sides == 0).all(-1).any()):
        raise ValueError("sides: expected rows of -1/0/+1 with at least one joint at a bound")
    if torch.unique(sides, dim=0).shape[0] != faces:
        raise ValueError("sides: two faces have the same limit pattern")
    return PieceLayout(kernel_piece, sides)


def piece_of(x: torch.Tensor, layout: PieceLayout, lower: torch.Tensor, upper: torch.Tensor
             ) -> torch.Tensor:
    """The piece each state lies on.

    Args:
        x: (B, D) states; lower, upper: (D,) limits in x's dtype and device.

    Returns:
        (B,) int64: p when x's limit pattern is face p's, −1 (the interior) otherwise.
    """
    side = limit_side(x, lower, upper, DATA_ATOL)                           # (B, D)
    match = (side[:, None, :] == layout.sides.to(x.device)[None]).all(-1)   # (B, F)
    piece = torch.where(match.any(-1), match.to(torch.int8).argmax(-1), INTERIOR)
    return piece.to(torch.int64)


def piece_mask(x: torch.Tensor, layout: PieceLayout, lower: torch.Tensor, upper: torch.Tensor
               ) -> torch.Tensor:
    """(B, D) states -> (B, K) mask in x's dtype: 1 where kernel k belongs to x's piece."""
    piece = piece_of(x, layout, lower, upper)
    return (piece[:, None] == layout.kernel_piece.to(x.device)[None, :]).to(x.dtype)


def layout_of_pieces(kernels: list[int], sides: torch.Tensor) -> PieceLayout:
    """The layout of an interior piece of kernels[0] kernels followed by faces of kernels[1:]."""
    piece = torch.cat([torch.full((k,), p - 1, dtype=torch.int64) for p, k in enumerate(kernels)])
    return PieceLayout(piece, sides.to(torch.int8))


@dataclass(frozen=True)
class FaceSplit:
    """Training states sorted into the pieces of a piecewise fit.

    Attributes:
        interior: (N0,) int64 indices of the states of the interior piece: off the limits, or on
            a face with too few states for a fit of its own.
        faces: F (N_p,) int64 index tensors, the states on each face.
        sides: (F, D) int8 limit pattern of each face.
    """

    interior: torch.Tensor
    faces: list
    sides: torch.Tensor


def face_split(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor, min_states: int
               ) -> FaceSplit:
    """Sort training states into the interior and the faces with at least ``min_states``.

    Args:
        q: (N, D) states; lower, upper: (D,) limits.
        min_states: a face needs this many states for a piece of its own; the states of smaller
            faces join the interior.

    Returns:
        :class:`FaceSplit` (no faces when no limit pattern has enough states).
    """
    side = limit_side(q.to(lower.dtype), lower.to(q.device), upper.to(q.device), DATA_ATOL)
    at = (side != 0).any(-1)
    interior = ~at
    faces, sides = [], []
    if bool(at.any()):
        rows = at.nonzero().squeeze(-1)
        patterns, inverse, counts = torch.unique(side[at], dim=0, return_inverse=True,
                                                 return_counts=True)
        for p in range(patterns.shape[0]):
            members = rows[inverse == p]
            if int(counts[p]) >= min_states:
                faces.append(members)
                sides.append(patterns[p])
            else:
                interior[members] = True
    sides_t = (torch.stack(sides) if sides else torch.zeros(0, q.shape[1])).to(torch.int8)
    return FaceSplit(interior.nonzero().squeeze(-1), faces, sides_t)


__all__ = ["INTERIOR", "FaceSplit", "PieceLayout", "check_layout", "face_split",
           "layout_of_pieces", "piece_mask", "piece_of"]
