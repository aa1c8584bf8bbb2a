"""Orthonormal tangent bases and full frames of the learnt tangent spaces, for the solvers.

LAPACK's QR runs one small matrix at a time, which dominates a planner that needs tens of
thousands of (D × d) bases per step; Gram–Schmidt and Householder reflections written as batched
vector operations are many times faster for the small d and D of robot skills.
"""
from __future__ import annotations

import torch

from .._ops import row_dot
from ..manifold.field import tangent_of_features, theta_rows
from ..manifold.model import TangentSpaceModel
from ..manifold.pieces import piece_mask


class TangentField:
    """H_θ of a model with its tensors cast once to the solver's dtype and device.

    The solvers evaluate H_θ tens of times per query; this keeps the casts out of the loop. The
    maths is the model's own (:func:`~torchmanifold.manifold.rbf.rbf_features` and
    :func:`~torchmanifold.manifold.field.tangent_of_features`), so a field and its model agree.

    Args:
        model: the fitted model; dtype, device: those of the solver's states.
    """

    def __init__(self, model: TangentSpaceModel, dtype: torch.dtype, device):
        theta = model.theta.detach().to(dtype=dtype, device=device)     # (D, d, K)
        self.dim, self.d, self.num_kernels = theta.shape
        self.model = model
        self.theta = theta
        self.theta_rows = theta_rows(theta)                                     # (K, D d)
        self.centres = model.centres.detach().to(dtype=dtype, device=device)       # (K, D)
        self.sigma = model.sigma.detach().to(dtype=dtype, device=device)
        # the constant parts of rbf_features, computed once (the same operations, so the
        # features agree with the model's bit for bit)
        self._centre_sq = row_dot(self.centres, self.centres)                     # (K,)
        self._two_var = 2.0 * self.sigma * self.sigma
        self._neg_two_var = -self._two_var          # −sq / t = sq / (−t), exactly
        # a piecewise model (manifold.pieces): the features are masked to each state's piece
        self.layout = model.layout
        if self.layout is not None:
            self.lower = model.lower.to(dtype=dtype, device=device)
            self.upper = model.upper.to(dtype=dtype, device=device)

    @classmethod
    def of(cls, model, like: torch.Tensor) -> "TangentField":
        """``model`` itself when it is already a field of like's dtype, else a new field."""
        if isinstance(model, TangentField) and model.theta.dtype == like.dtype \
                and model.theta.device == like.device:
            return model
        if isinstance(model, TangentField):
            model = model.model
        return cls(model, like.dtype, like.device)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """RBF features (:func:`rbf_features`), masked to x's piece in a piecewise model
        (:func:`~torchmanifold.manifold.pieces.piece_mask`). x: (S, D) -> (S, K)."""
        if x.requires_grad and torch.is_grad_enabled():
            sq = (torch.addmm(self._centre_sq, x, self.centres.T, alpha=-2.0)
                  + row_dot(x, x)[:, None]).clamp_min(0.0)              # squared_distances
            f = torch.exp(-sq / self._two_var)
        else:                            # the same operations in place on the fresh table
            f = torch.addmm(self._centre_sq, x, self.centres.T, alpha=-2.0)
            f.add_(row_dot(x, x)[:, None]).clamp_min_(0.0).div_(self._neg_two_var).exp_()
        if self.layout is not None:
            f = f * piece_mask(x, self.layout, self.lower, self.upper)
        return f

    def tangent_of_features(self, f: torch.Tensor) -> torch.Tensor:
        """H from features. f: (S, K) -> (S, D, d)."""
        return tangent_of_features(f, self.theta_rows, self.dim, self.d)

    def tangent(self, x: torch.Tensor) -> torch.Tensor:
        """H_θ(x). x: (S, D) -> (S, D, d)."""
        return self.tangent_of_features(self.features(x))


def orthonormalise(h: torch.Tensor) -> torch.Tensor:
    """Gram–Schmidt on the columns, each orthogonalised twice ("twice is enough").

    Args:
        h: (..., D, d) full-rank columns.

    Returns:
        (..., D, d) orthonormal columns spanning the same space.
    """
    tiny = torch.finfo(h.dtype).tiny
    cols_in = h.transpose(-1, -2).contiguous()                          # (..., d, D) rows
    cols: list[torch.Tensor] = []
    for j in range(h.shape[-1]):
        v = cols_in[..., j, :]
        for _ in range(2):
            for u in cols:
                v = v - row_dot(u, v)[..., None] * u
        cols.append(v * torch.rsqrt(row_dot(v, v).clamp_min(tiny))[..., None])
    return torch.stack(cols, dim=-1)


def householder_frame(h: torch.Tensor) -> torch.Tensor:
    """The orthogonal factor of a complete QR of h, by Householder reflections as batched ops.

    Args:
        h: (..., D, d) full-rank columns.

    Returns:
        (..., D, D) orthogonal Q; its first d columns span h's columns, the rest their normal.
    """
    dim, d = h.shape[-2], h.shape[-1]
    tiny = torch.finfo(h.dtype).tiny
    a = h.reshape(-1, dim, d).transpose(1, 2).contiguous()              # (S, d, D): columns as rows
    q = None                                                             # Qᵀ, built row-wise
    for k in range(d):
        x = a[:, k, k:]                                                  # (S, D−k) contiguous
        norm = row_dot(x, x).sqrt()
        sign = torch.where(x[:, 0] >= 0, 1.0, -1.0).to(h.dtype)
        v = torch.cat([(x[:, :1] + (sign * norm)[:, None]), x[:, 1:]], 1)   # x + sign(x₀)|x| e₁
        v = v * torch.rsqrt(row_dot(v, v).clamp_min(tiny))[:, None]
        if k + 1 < d:                          # reflect the remaining columns
            rest = a[:, k + 1:, k:]
            a[:, k + 1:, k:] = rest - 2.0 * (rest @ v[:, :, None]) * v[:, None, :]
        full = torch.cat([v.new_zeros(v.shape[0], k), v], 1) if k else v    # (S, D)
        if q is None:                          # Qᵀ = H_1 = I − 2vvᵀ
            q = torch.eye(dim, dtype=h.dtype, device=h.device) - 2.0 * full[:, :, None] * full[:, None, :]
        else:                                  # Qᵀ ← H_k Qᵀ
            q = q - 2.0 * full[:, :, None] * (full[:, None, :] @ q)
    return q.transpose(1, 2).reshape(*h.shape[:-1], dim)


def tangent_bases(model, x: torch.Tensor) -> torch.Tensor:
    """Orthonormal bases of span H_θ. model: a TangentSpaceModel or TangentField;
    x: (..., D) -> (..., D, d)."""
    field = TangentField.of(model, x)
    shape = x.shape
    return orthonormalise(field.tangent(x.reshape(-1, shape[-1]))).reshape(*shape, field.d)


def tangent_frames(model, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Orthogonal frames whose first d columns span the tangent space, the rest its normal.

    Args:
        model: a TangentSpaceModel or TangentField.
        x: (..., D) states.
        mask: optional (..., D) 1 for a free coordinate, 0 for one held at a joint limit: the
            tangent space is then that of H_θ with the held rows zeroed (it runs along the
            face), and the normal part holds the held coordinates' directions.

    Returns:
        (..., D, D).
    """
    field = TangentField.of(model, x)
    shape = x.shape
    h = field.tangent(x.reshape(-1, shape[-1]))
    if mask is not None:
        h = h * mask.reshape(-1, shape[-1])[..., None]
    return householder_frame(h).reshape(*shape, shape[-1])


__all__ = ["TangentField", "householder_frame", "orthonormalise", "tangent_bases", "tangent_frames"]
