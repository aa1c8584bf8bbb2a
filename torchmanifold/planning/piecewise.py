"""Piecewise manifolds: one model off the limits and one per face, for a skill whose optimum
saturates a joint limit (issue 14).

Where the optimum of a skill sits on a joint limit for some targets, its set of optima is two
smooth pieces meeting at a kink: the interior piece, and the face piece that runs along the
bound. One smooth RBF tangent field fitted across the kink rounds it off and, with the few
kernels it has, is worse *everywhere* (on ``kuka_min_norm_wide`` its median projection error
away from the kink is 4× that of a model fitted on the interior states alone). Here each piece
gets its own :class:`TangentSpaceModel`: the training states off the limits, and the states on
each face (one pattern of joints at a bound, with enough states for a fit).

Projection onto the union: the interior model's projection when it converged strictly inside the
limits (a closest point of the interior piece); where it reached a bound (the interior piece
ends at the kink, its continuation beyond is not the skill's), the closest converged projection
onto a face model whose result lies on that face and within ``support_radius`` of the face's own
training states. A face model is only known near its states and extrapolates across the kink,
so it never replaces a valid interior projection. Where no piece gives a valid result, the
interior model's (bounded) projection is kept and flagged ``fallback``.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import torch

from .._checks import check_states
from ..manifold.fit import fit_manifold
from ..manifold.limits import DATA_ATOL, JointLimitWarning, data_limits, limit_side
from ..manifold.model import TangentSpaceModel
from ..manifold.problem import states_of
from .projection import projection


@dataclass
class PiecewiseManifold:
    """A skill manifold with a kink at the joint limits.

    Attributes:
        interior: the model of the training states off the limits (with the limits).
        faces: F models, one per face (with the limits).
        sides: (F, D) int8, the limit pattern of each face (−1 lower, +1 upper, 0 free).
        lower, upper: (D,) float64 joint limits.
    """

    interior: TangentSpaceModel
    faces: list
    sides: torch.Tensor
    lower: torch.Tensor
    upper: torch.Tensor


@dataclass
class PiecewiseProjection:
    """Projections of B states onto a :class:`PiecewiseManifold`.

    Attributes:
        q: (B, D) projections; distance: (B,) ||state − q||; converged: (B,) bool.
        piece: (B,) int64, −1 the interior model, f >= 0 face model f.
        fallback: (B,) bool, no piece gave a valid projection (the interior one is kept).
    """

    q: torch.Tensor
    distance: torch.Tensor
    converged: torch.Tensor
    piece: torch.Tensor
    fallback: torch.Tensor


def _subset(data, index: torch.Tensor):
    return data.subset(index) if hasattr(data, "subset") else states_of(data)[0][index]


def fit_piecewise(data, d=2, num_kernels: int = 10, *, lower=None, upper=None,
                  min_face: int | None = None, **fit_kwargs) -> PiecewiseManifold:
    """Fit the interior piece and each face piece of a skill's manifold.

    Args:
        data: SkillData or an (N, D) tensor of states.
        d, num_kernels: as :func:`fit_manifold`, for every piece.
        lower, upper: (D,) joint limits (default: the data's own); required.
        min_face: a face needs this many training states for a model of its own (default
            num_kernels + 1, a few more than the fit's least); the states of smaller faces join
            the interior fit.
        fit_kwargs: further arguments of :func:`fit_manifold`.

    Returns:
        :class:`PiecewiseManifold`.

    Raises:
        ValueError: no limits, or no training states off the limits; as :func:`fit_manifold`.
    """
    q = states_of(data)[0]
    with warnings.catch_warnings():     # states on a limit are what this fit is for
        warnings.simplefilter("ignore", JointLimitWarning)
        lower, upper = data_limits(data, lower, upper, q)
    if lower is None:
        raise ValueError("lower, upper: a piecewise fit needs joint limits (the data has none)")
    min_face = num_kernels + 1 if min_face is None else int(min_face)
    side = limit_side(q.to(torch.float64), lower, upper, DATA_ATOL)           # (N, D)
    at = (side != 0).any(-1)
    patterns, inverse, counts = torch.unique(side[at], dim=0, return_inverse=True,
                                             return_counts=True)
    rows = at.nonzero().squeeze(-1)
    interior = ~at
    faces, sides = [], []
    for f in range(patterns.shape[0]):
        members = rows[inverse == f]
        if counts[f] < min_face:
            interior[members] = True
            continue
        sides.append(patterns[f])
        faces.append(members)
    if not bool(interior.any()):
        raise ValueError("data: no training states off the limits for the interior piece")
    kwargs = dict(fit_kwargs, lower=lower, upper=upper)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", JointLimitWarning)
        inner = fit_manifold(_subset(data, interior.nonzero().squeeze(-1)), d, num_kernels,
                             **kwargs)
        models = [fit_manifold(_subset(data, m), d, num_kernels, **kwargs) for m in faces]
    sides_t = (torch.stack(sides) if sides else torch.zeros(0, q.shape[1])).to(torch.int8)
    return PiecewiseManifold(inner, models, sides_t, lower, upper)


def project_piecewise(manifold: PiecewiseManifold, q, *, support_radius: float = 1.0,
                      **settings) -> PiecewiseProjection:
    """Project states onto a :class:`PiecewiseManifold` (the rule of the module docstring).

    Args:
        q: (B, D) states (or (D,)); float32 or float64.
        support_radius: a face projection counts only within this many ℓ (the face data's mean
            neighbour distance) of the face's training states.
        settings: :class:`ProjectionSettings` overrides, for every piece.

    Returns:
        :class:`PiecewiseProjection`.

    Raises:
        ValueError: not a PiecewiseManifold, a bad ``support_radius``; as :func:`projection`.
    """
    if not isinstance(manifold, PiecewiseManifold):
        raise ValueError(f"manifold: expected a PiecewiseManifold, got "
                         f"{type(manifold).__name__}")
    if not (isinstance(support_radius, (int, float)) and support_radius > 0
            and math.isfinite(support_radius)):
        raise ValueError(f"support_radius: expected a positive number, got {support_radius!r}")
    q = check_states("q", q, manifold.interior.dim)
    inner = projection(manifold.interior, q, **settings)
    valid = inner.converged & ~inner.at_limit
    out, dist, converged = inner.q.clone(), inner.distance.clone(), inner.converged.clone()
    piece = torch.full_like(valid, -1, dtype=torch.long)
    best = torch.full_like(dist, math.inf)
    todo = (~valid).nonzero().squeeze(-1)
    lower, upper = manifold.lower.to(q), manifold.upper.to(q)
    if todo.numel() and manifold.faces:
        for f, model in enumerate(manifold.faces):
            res = projection(model, q[todo], **settings)
            on_face = (limit_side(res.q, lower, upper, DATA_ATOL)
                       == manifold.sides[f].to(q.device)).all(-1)
            ok = res.converged & on_face & (res.support_distance <= support_radius)
            take = ok & (res.distance < best[todo])
            rows = todo[take]
            out[rows], dist[rows], best[rows] = res.q[take], res.distance[take], res.distance[take]
            converged[rows] = True
            piece[rows] = f
    fallback = ~valid & (piece < 0)
    return PiecewiseProjection(out, dist, converged, piece, fallback)


__all__ = ["PiecewiseManifold", "PiecewiseProjection", "fit_piecewise", "project_piecewise"]
