"""Orthonormal tangent bases and full frames of the learnt tangent spaces, for the solvers.

The kernels are written once for both memory layouts of :mod:`torchmanifold._layout` (a state
per row: (S, D) rows first, (D, S) rows last); Gram–Schmidt and Householder reflections as
batched vector operations (:mod:`torchmanifold._bases`) replace LAPACK's one-matrix-at-a-time QR.
"""
from __future__ import annotations

import torch

from .._bases import householder_frame, orthonormalise
from .._layout import ROWS, Layout, Slot
from .._ops import row_dot
from .._stamps import cacheable, stamp, unchanged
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
        self.theta_cols = theta.permute(1, 0, 2).reshape(self.d * self.dim, -1)  # (d D, K)
        self.centres = model.centres.detach().to(dtype=dtype, device=device)       # (K, D)
        self.sigma = model.sigma.detach().to(dtype=dtype, device=device)
        # the constant parts of rbf_features, computed once (the same operations, so the
        # features agree with the model's bit for bit)
        self._centre_sq = row_dot(self.centres, self.centres)                     # (K,)
        self._two_var = 2.0 * self.sigma * self.sigma
        self._neg_two_var = -self._two_var          # −sq / t = sq / (−t), exactly
        self._var = self.sigma * self.sigma
        self.slope_cols = self.theta_cols * (1.0 / self._var)           # Θ_k / σ_k²
        # a piecewise model (manifold.pieces): the features are masked to each state's piece
        self.layout = model.layout
        if self.layout is not None:
            self.lower = model.lower.to(dtype=dtype, device=device)
            self.upper = model.upper.to(dtype=dtype, device=device)

    @classmethod
    def of(cls, model, like: torch.Tensor) -> "TangentField":
        """``model`` itself when it is already a field of like's dtype, else the model's field
        in that dtype and device (:meth:`cached`)."""
        if isinstance(model, TangentField) and model.theta.dtype == like.dtype \
                and model.theta.device == like.device:
            return model
        if isinstance(model, TangentField):
            model = model.model
        return cls.cached(model, like.dtype, like.device)

    @classmethod
    def cached(cls, model: TangentSpaceModel, dtype: torch.dtype, device) -> "TangentField":
        """The field of ``model`` in dtype and device, made once and kept on the model for as
        long as its tensors (Θ, the centres, σ, the limits and the piece layout) are the same,
        unchanged: an in-place update (a version counter) or a new tensor makes a new field.

        A model that is no :class:`TangentSpaceModel`, or whose tensors were made in inference
        mode (they have no version counters), gets a new field every call."""
        if not isinstance(model, TangentSpaceModel):
            return cls(model, dtype, device)
        device = torch.device(device)
        sources = (model.theta, model.centres, model.sigma, model.lower, model.upper,
                   model.kernel_piece, model.piece_sides)
        if not cacheable(*sources):
            return cls(model, dtype, device)
        cache = model.__dict__.get("_tangent_fields")
        if cache is None:
            cache = {}
            object.__setattr__(model, "_tangent_fields", cache)
        hit = cache.get((dtype, device))
        if hit is not None and all(unchanged(t, kept) for t, kept in zip(sources, hit[0])):
            return hit[1]
        with torch.no_grad(), torch.inference_mode(False):      # normal tensors, kept
            field = cls(model, dtype, device)
            kept = tuple(stamp(t) for t in sources)
        cache[(dtype, device)] = (kept, field)
        return field

    def features(self, x: torch.Tensor, layout: Layout = ROWS, out: Slot | None = None
                 ) -> torch.Tensor:
        """RBF features (:func:`rbf_features`), masked to x's piece in a piecewise model
        (:func:`~torchmanifold.manifold.pieces.piece_mask`, rows first only).

        x: (S, D) -> (S, K) (:data:`ROWS`) or (D, S) -> (K, S) (:data:`COLS`); ``out`` a slot
        for the result (rows last)."""
        if x.requires_grad and torch.is_grad_enabled():
            if layout is not ROWS:
                raise ValueError("x: features under autograd need the rows-first layout")
            sq = (torch.addmm(self._centre_sq, x, self.centres.T, alpha=-2.0)
                  + row_dot(x, x)[:, None]).clamp_min(0.0)              # squared_distances
            f = torch.exp(-sq / self._two_var)
        else:                            # the same operations in place on the fresh table
            f = layout.apply(self.centres, x, bias=self._centre_sq, alpha=-2.0, out=out)
            f.add_(layout.bcast(layout.dot(x, x))).clamp_min_(0.0)
            f.div_(layout.const(self._neg_two_var, x.dim() - 1)).exp_()
        if self.layout is not None:
            if layout is not ROWS:
                raise ValueError("layout: a piecewise model's features need the rows-first "
                                 "layout")
            f = f * piece_mask(x, self.layout, self.lower, self.upper)
        return f

    def tangent_slopes(self, f: torch.Tensor, x: torch.Tensor, w: torch.Tensor,
                       layout: Layout = ROWS, slot=None) -> torch.Tensor:
        """dH[w] = Σ_k Θ_k ∂f_k/∂x·w with ∂f_k/∂x·w = f_k (μ_k − x)·w / σ_k²: the turn of H_θ
        along directions w.

        The 1/σ² goes where it costs least: on the (S, K) features rows first, into Θ rows
        last (where the (K, J, S) table of slopes is large).

        Args:
            f: features at x (a vector of K per row); x: states (a vector of D per row);
            w: directions, vectors of D over an inner rows axis j ((S, J, D) or (D, J, S)).
            slot: ``slot.get(name)``, the rows-last tables' buffers
                (:func:`~torchmanifold._layout.slots`).

        Returns:
            a stack of d vectors of D per (S, J) ((S, J, D, d) or (d, D, J, S)).
        """
        slot = {} if slot is None else slot
        coef = layout.apply(self.centres, w, out=slot.get("coef"))          # μ_k·w
        # x·w_j for every j: w's components as the vectors of a stack, x their coefficients
        coef.sub_(layout.bcast(layout.combine(w, x, slot.get("mids_w"))))
        if layout is ROWS:
            coef.mul_(layout.inner(f / self._var, 1))
            return self.tangent_of_features(coef, layout)
        coef.mul_(layout.inner(f, 1))
        flat = coef.reshape(coef.shape[0], -1)
        buf = _buffer(slot.get("dh"), coef, (self.slope_cols.shape[0], flat.shape[1]))
        return torch.mm(self.slope_cols, flat, out=buf).reshape(self.d, self.dim,
                                                                *coef.shape[1:])

    def tangent_of_features(self, f: torch.Tensor, layout: Layout = ROWS,
                            out: Slot | None = None) -> torch.Tensor:
        """H from features, a stack of d vectors of D per row: f (..., K) -> (..., D, d)
        (:data:`ROWS`) or (K, ...) -> (d, D, ...) (:data:`COLS`)."""
        if layout is ROWS:
            if f.dim() == 2:
                return tangent_of_features(f, self.theta_rows, self.dim, self.d)
            flat = tangent_of_features(f.reshape(-1, f.shape[-1]), self.theta_rows,
                                       self.dim, self.d)
            return flat.reshape(*f.shape[:-1], self.dim, self.d)
        flat = f.reshape(f.shape[0], -1)
        buf = _buffer(out, f, (self.theta_cols.shape[0], flat.shape[1]))
        return torch.mm(self.theta_cols, flat, out=buf).reshape(self.d, self.dim, *f.shape[1:])

    def tangent(self, x: torch.Tensor, layout: Layout = ROWS) -> torch.Tensor:
        """H_θ(x). x: (S, D) -> (S, D, d) (or (D, S) -> (d, D, S) rows last)."""
        return self.tangent_of_features(self.features(x, layout), layout)


def _buffer(slot: Slot | None, like: torch.Tensor, shape=None):
    """The slot's buffer of ``shape`` (default like's), or None."""
    return None if slot is None else slot.get(like.shape if shape is None else shape, like)


def tangent_bases(model, x: torch.Tensor, layout: Layout = ROWS) -> torch.Tensor:
    """Orthonormal bases of span H_θ. model: a TangentSpaceModel or TangentField;
    x: (..., D) -> (..., D, d) (rows last: (D, ...) -> (d, D, ...))."""
    field = TangentField.of(model, x)
    rows = layout.rows_of(x, 1)
    u = orthonormalise(field.tangent(layout.flat(x, 1), layout), layout)
    return layout.unflat(u, 2, rows)


def tangent_frames(model, x: torch.Tensor, mask: torch.Tensor | None = None,
                   layout: Layout = ROWS) -> torch.Tensor:
    """Orthogonal frames whose first d vectors span the tangent space, the rest its normal.

    Args:
        model: a TangentSpaceModel or TangentField.
        x: (..., D) states (rows last: (D, ...)).
        mask: optional (..., D) 1 for a free coordinate, 0 for one held at a joint limit: the
            tangent space is then that of H_θ with the held rows zeroed (it runs along the
            face), and the normal part holds the held coordinates' directions.

    Returns:
        (..., D, D) with the frame's vectors as columns (rows last: (D, D, ...), vector j =
        [j]).
    """
    field = TangentField.of(model, x)
    rows = layout.rows_of(x, 1)
    h = field.tangent(layout.flat(x, 1), layout)
    if mask is not None:
        h = layout.mask(h, layout.flat(mask, 1))
    return layout.unflat(householder_frame(h, layout), 2, rows)


__all__ = ["TangentField", "householder_frame", "orthonormalise", "tangent_bases", "tangent_frames"]
