"""The learnt tangent-space model H_θ of a skill manifold (§III-A/C)."""
from __future__ import annotations

import math
from pathlib import Path

import torch
from torch import nn

from .._checks import FLOAT_DTYPES, check_finite, check_matrix
from .._files import atomic_file
from .field import tangent_of_features, theta_rows
from .limits import check_limits
from .pieces import PieceLayout, check_layout, piece_mask
from .rbf import RBFFeatures

FORMAT_VERSION = 3
#: versions :meth:`TangentSpaceModel.from_checkpoint` reads (1: before joint limits, unbounded;
#: 2: the RBF buffers as ``centres``/``sigma`` before the :class:`RBFFeatures` layer)
READABLE_VERSIONS = (1, 2, 3)
#: state-dict keys of the RBF buffers before the RBF layer (format 2 and older), and now
LEGACY_RBF_KEYS = {"centres": "rbf.centres", "sigma": "rbf.sigma"}


def _mean_nearest(x: torch.Tensor, fallback: float) -> float:
    """(N, D) states -> their mean distance to the nearest other (distinct) state; chunked so
    that N² distances are never held at once; ``fallback`` for fewer than two distinct states."""
    x = x.detach().to(torch.float64)
    best = []
    for i in range(0, len(x), 1024):
        dist = torch.cdist(x[i:i + 1024], x, compute_mode="donot_use_mm_for_euclid_dist")
        dist = torch.where(dist > 0, dist, torch.full_like(dist, math.inf))
        best.append(dist.amin(1))
    best = torch.cat(best) if best else x.new_zeros(0)
    best = best[torch.isfinite(best)]
    return float(best.mean()) if len(best) else float(fallback)


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read or is not a compatible TangentSpaceModel.

    Raised by :meth:`TangentSpaceModel.load` and :meth:`TangentSpaceModel.from_checkpoint`
    (a missing or unreadable file, another format, an unsupported format version, missing or
    inconsistent entries); a subclass of ``ValueError``.
    """


class TangentSpaceModel(nn.Module):
    """H_θ(x) = [Θ¹f(x) … Θᴰf(x)]ᵀ ∈ R^{D×d}: a linear model on K RBF features.

    Row k of H_θ(x) is Θ^k f(x) with Θ^k a (d, K) matrix; the columns of H_θ(x) span the tangent
    space at x. The features f are the RBF layer ``self.rbf`` (:class:`RBFFeatures`). Only Θ is
    a parameter; the RBF centres, the bandwidth, the training states and the joint limits are
    buffers, so ``.to(device, dtype)`` moves everything and gradients flow to Θ
    and to the input. ``d``, ℓ, ``meta`` and the limits travel in the ``state_dict`` as its extra
    state, so ``load_state_dict`` into a fresh model of the same shapes restores a model that
    plans.

    Args:
        centres: (K, D) RBF centres μ.
        sigma: RBF bandwidth σ: a scalar, or (K,) one per kernel (a piecewise model's pieces
            keep their own).
        d: manifold dimension, 1 <= d < D.
        anchors: (N, D) training states (projection and planning start from them).
        theta: optional (D, d, K) initial parameters; zeros otherwise.
        mean_edge_length: ℓ, the mean neighbour distance of the training data in state space.
        meta: plain metadata saved with the model (robot, skill, fitting settings...).
        lower, upper: optional (D,) joint limits of the state space (both or neither); the
            planners keep every state within them. None: unbounded.
        kernel_piece, piece_sides: optional (K,) piece of each kernel and (F, D) limit pattern
            of each face: a piecewise field (:mod:`.pieces`; needs the limits). None: one piece.
        nearest_distance: the training states' mean nearest-neighbour distance in state space
            (the default obstacle clearance of :func:`torchmanifold.geodesic`); None/NaN: computed
            from ``anchors`` when first needed (:attr:`mean_nearest_distance`).

    The model takes the dtype and device of ``centres`` (float32 or float64; the other tensors
    are converted to them). :meth:`forward` takes (B, D) float32 or float64 states and returns
    (B, D, d) in the states' dtype; :meth:`projector` returns (B, D, D).

    Raises:
        ValueError: naming the argument: ``centres`` or ``anchors`` not a finite float32/float64
            matrix (``anchors`` with D columns), ``d`` not an integer in [1, D), ``sigma`` not
            positive of shape () or (K,), ``theta`` not (D, d, K), ``lower``/``upper`` given
            alone, not (D,), NaN or lower >= upper, or pieces without limits.
    """

    def __init__(self, centres: torch.Tensor, sigma, d: int, anchors: torch.Tensor,
                 theta: torch.Tensor | None = None, mean_edge_length: float = float("nan"),
                 meta: dict | None = None, lower=None, upper=None, kernel_piece=None,
                 piece_sides=None, nearest_distance: float | None = None):
        super().__init__()
        centres = check_matrix("centres", centres)
        num_kernels, dim = centres.shape
        if not isinstance(d, int) or not 1 <= d < dim:
            raise ValueError(f"d: expected an integer with 1 <= d < D = {dim}, got {d!r}")
        anchors = check_matrix("anchors", anchors, cols=dim).to(centres)
        sigma = torch.as_tensor(sigma, dtype=centres.dtype, device=centres.device)
        if sigma.shape not in ((), (num_kernels,)) or not bool((sigma > 0).all()):
            raise ValueError(f"sigma: expected a positive scalar or (K,) = ({num_kernels},) "
                             f"positive values, got {sigma}")
        if theta is None:
            theta = torch.zeros(dim, d, num_kernels, dtype=centres.dtype, device=centres.device)
        if tuple(theta.shape) != (dim, d, num_kernels):
            raise ValueError(f"theta: expected shape (D, d, K) = {(dim, d, num_kernels)}, "
                             f"got {tuple(theta.shape)}")
        self.theta = nn.Parameter(theta.detach().clone().to(centres))
        self.rbf = RBFFeatures(centres, sigma)
        self.register_buffer("anchors", anchors.detach().clone())
        lower, upper = check_limits(lower, upper, dim, dtype=centres.dtype, device=centres.device)
        # not persistent: they travel in the extra state, so that a bounded and an unbounded
        # model have the same state_dict keys
        self.register_buffer("lower", lower, persistent=False)
        self.register_buffer("upper", upper, persistent=False)
        self.register_buffer("kernel_piece", None, persistent=False)
        self.register_buffer("piece_sides", None, persistent=False)
        self.set_pieces(kernel_piece, piece_sides)
        self.d = d
        self.mean_edge_length = float(mean_edge_length)
        self.meta = dict(meta or {})
        #: forward's NaN/Inf check of x: None checks where it costs no host sync (not on
        #: CUDA, where it would stall every call), True always, False never
        self.validate_finite: bool | None = None
        self._nearest = float("nan") if nearest_distance is None else float(nearest_distance)

    # ------------------------------------------------------------------ state
    @property
    def mean_nearest_distance(self) -> float:
        """The training states' mean nearest-neighbour distance in state space (the anchors',
        duplicates skipped): the default obstacle clearance of the points mode.

        Stored with the model (extra state and checkpoint); a model saved before it was stored
        computes it from its anchors on first use — the same number, since the anchors are the
        training states. A model with a single anchor falls back to ℓ (``mean_edge_length``).
        """
        if not math.isfinite(self._nearest):
            self._nearest = _mean_nearest(self.anchors, self.mean_edge_length)
        return self._nearest

    @property
    def bounded(self) -> bool:
        """Whether the model has joint limits."""
        return self.lower is not None

    def set_limits(self, lower, upper) -> "TangentSpaceModel":
        """Replace the joint limits ((D,) each, or both None); returns the model."""
        lower, upper = check_limits(lower, upper, self.dim, dtype=self.centres.dtype,
                                    device=self.centres.device)
        if lower is None and getattr(self, "kernel_piece", None) is not None:
            raise ValueError("lower, upper: a piecewise model needs joint limits")
        self.lower, self.upper = lower, upper
        return self

    @property
    def layout(self) -> PieceLayout | None:
        """The piece layout of a piecewise model (:mod:`.pieces`), None for one piece."""
        if self.kernel_piece is None:
            return None
        return PieceLayout(self.kernel_piece, self.piece_sides)

    @property
    def piecewise(self) -> bool:
        """Whether the field has face pieces (:mod:`.pieces`)."""
        return self.kernel_piece is not None

    def set_pieces(self, kernel_piece, piece_sides) -> "TangentSpaceModel":
        """Replace the piece layout ((K,) and (F, D), or both None); returns the model."""
        layout = check_layout(kernel_piece, piece_sides, self.centres.shape[0],
                              self.centres.shape[1], device=self.centres.device)
        if layout is not None and self.lower is None:
            raise ValueError("kernel_piece: a piecewise model needs joint limits (lower, upper)")
        self.kernel_piece = None if layout is None else layout.kernel_piece
        self.piece_sides = None if layout is None else layout.sides
        return self

    def get_extra_state(self) -> dict:
        """d, ℓ, meta, the limits and the piece layout, saved in the ``state_dict`` beside the
        tensors."""
        return {"d": self.d, "mean_edge_length": self.mean_edge_length, "meta": self.meta,
                "nearest_distance": self.mean_nearest_distance,
                "lower": None if self.lower is None else self.lower.detach().cpu(),
                "upper": None if self.upper is None else self.upper.detach().cpu(),
                **self._piece_state()}

    def _piece_state(self) -> dict:
        if self.kernel_piece is None:
            return {}
        return {"kernel_piece": self.kernel_piece.detach().cpu(),
                "piece_sides": self.piece_sides.detach().cpu()}

    def set_extra_state(self, state) -> None:
        """Restore :meth:`get_extra_state`; d must match Θ's shape."""
        if not isinstance(state, dict) or "d" not in state:
            raise ValueError("state_dict: the extra state of a TangentSpaceModel is missing "
                             "or malformed")
        if int(state["d"]) != self.theta.shape[1]:
            raise ValueError(f"state_dict: d = {state['d']} does not match theta of shape "
                             f"{tuple(self.theta.shape)}")
        self.d = int(state["d"])
        self.mean_edge_length = float(state.get("mean_edge_length", float("nan")))
        self.meta = dict(state.get("meta") or {})
        # older state dicts lack it: recomputed from the anchors when first needed
        self._nearest = float(state.get("nearest_distance", float("nan")))
        self.set_pieces(None, None)
        self.set_limits(state.get("lower"), state.get("upper"))
        self.set_pieces(state.get("kernel_piece"), state.get("piece_sides"))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # state dicts from before the RBF layer (format 2) name its buffers centres / sigma
        for old, new in LEGACY_RBF_KEYS.items():
            if prefix + old in state_dict and prefix + new not in state_dict:
                state_dict[prefix + new] = state_dict.pop(prefix + old)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    # ------------------------------------------------------------------ sizes
    @property
    def centres(self) -> torch.Tensor:
        """(K, D) RBF centres μ (the RBF layer's buffer)."""
        return self.rbf.centres

    @property
    def sigma(self) -> torch.Tensor:
        """() RBF bandwidth σ, or (K,) one per kernel (the RBF layer's buffer)."""
        return self.rbf.sigma

    @property
    def dim(self) -> int:
        """D, the state dimension."""
        return self.centres.shape[1]

    @property
    def num_kernels(self) -> int:
        """K, the number of RBF kernels."""
        return self.centres.shape[0]

    # ------------------------------------------------------------------ maths
    def _check_input(self, x) -> torch.Tensor:
        if not isinstance(x, torch.Tensor) or x.dtype not in FLOAT_DTYPES:
            raise ValueError("x: expected a float32 or float64 tensor of shape (B, D)")
        if x.dim() != 2 or x.shape[1] != self.dim:
            raise ValueError(f"x: expected shape (B, {self.dim}) for a model of a D={self.dim} "
                             f"state space, got {tuple(x.shape)}")
        if self.validate_finite or (self.validate_finite is None and not x.is_cuda):
            check_finite("x", x)
        return x

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """RBF features, masked to x's piece in a piecewise model. x: (B, D) -> (B, K);
        unchecked, for solvers."""
        f = self.rbf(x)
        if self.kernel_piece is not None:
            f = f * piece_mask(x, self.layout, self.lower.to(x), self.upper.to(x))
        return f

    def tangent(self, x: torch.Tensor) -> torch.Tensor:
        """H_θ(x) without input checks (solvers call this in their inner loops).

        Args:
            x: (B, D) states.

        Returns:
            (B, D, d) tangent basis, in x's dtype.
        """
        return tangent_of_features(self.features(x), theta_rows(self.theta.to(x)), self.dim, self.d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Tangent basis H_θ(x).

        Args:
            x: (B, D) states (float32 or float64; the model follows x's dtype).

        Returns:
            (B, D, d) tangent basis; its columns span the tangent space at x (not orthonormal).
        """
        return self.tangent(self._check_input(x))

    def orthonormal_basis(self, x: torch.Tensor) -> torch.Tensor:
        """An orthonormal basis of span H_θ(x). x: (B, D) -> (B, D, d)."""
        q, _ = torch.linalg.qr(self.forward(x))
        return q

    def projector(self, x: torch.Tensor) -> torch.Tensor:
        """Orthogonal projector onto the tangent space.

        Args:
            x: (B, D) states.

        Returns:
            (B, D, D) P(x) = Q Qᵀ with Q an orthonormal basis of span H_θ(x).
        """
        q = self.orthonormal_basis(x)
        return q @ q.transpose(-1, -2)

    # ------------------------------------------------------------------ files
    def checkpoint(self) -> dict:
        """Everything needed to rebuild the model, as plain tensors and numbers."""
        return {
            "format": "torchmanifold.TangentSpaceModel",
            "format_version": FORMAT_VERSION,
            "d": self.d,
            "dim": self.dim,
            "num_kernels": self.num_kernels,
            "mean_edge_length": self.mean_edge_length,
            "nearest_distance": self.mean_nearest_distance,
            "meta": self.meta,
            "lower": None if self.lower is None else self.lower.detach().cpu(),
            "upper": None if self.upper is None else self.upper.detach().cpu(),
            **self._piece_state(),
            "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()
                           if isinstance(v, torch.Tensor)},
        }

    def save(self, path) -> Path:
        """Write the model to ``path`` atomically (a temporary file renamed into place)."""
        path = Path(path)
        with atomic_file(path) as fh:
            torch.save(self.checkpoint(), fh)
        return path

    @classmethod
    def from_checkpoint(cls, ckpt: dict) -> "TangentSpaceModel":
        """Rebuild a model from :meth:`checkpoint`'s dict, validating it."""
        if not isinstance(ckpt, dict) or ckpt.get("format") != "torchmanifold.TangentSpaceModel":
            raise CheckpointError("checkpoint: not a torchmanifold TangentSpaceModel checkpoint")
        version = ckpt.get("format_version")
        if version not in READABLE_VERSIONS:
            raise CheckpointError(f"checkpoint: format version {version!r} is not supported "
                                  f"(this torchmanifold reads versions {READABLE_VERSIONS})")
        try:
            sd = dict(ckpt["state_dict"])
            for old, new in LEGACY_RBF_KEYS.items():    # format 2 and older
                if old in sd and new not in sd:
                    sd[new] = sd.pop(old)
            model = cls(sd["rbf.centres"], sd["rbf.sigma"], int(ckpt["d"]), sd["anchors"],
                        theta=sd["theta"], mean_edge_length=ckpt["mean_edge_length"],
                        meta=ckpt.get("meta"), lower=ckpt.get("lower"),
                        upper=ckpt.get("upper"), kernel_piece=ckpt.get("kernel_piece"),
                        piece_sides=ckpt.get("piece_sides"),
                        nearest_distance=ckpt.get("nearest_distance"))
        except (KeyError, TypeError) as exc:
            raise CheckpointError(f"checkpoint: missing or malformed entry ({exc})") from None
        except ValueError as exc:
            raise CheckpointError(f"checkpoint: inconsistent contents ({exc})") from None
        return model

    @classmethod
    def load(cls, path, map_location="cpu") -> "TangentSpaceModel":
        """Read a model written by :meth:`save`.

        Raises:
            CheckpointError: the file is missing, unreadable, not a model checkpoint, or of an
                unsupported format version.
        """
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"path: no checkpoint file at {path}")
        try:
            ckpt = torch.load(path, map_location=map_location, weights_only=True)
        except Exception as exc:  # torch raises many types for corrupt files
            raise CheckpointError(f"path: cannot read checkpoint {path} ({type(exc).__name__}: {exc})") from None
        return cls.from_checkpoint(ckpt).to(map_location)

    def extra_repr(self) -> str:
        sigma = (f"{float(self.sigma):.4g}" if self.sigma.dim() == 0
                 else f"{float(self.sigma.min()):.4g}..{float(self.sigma.max()):.4g}")
        return (f"D={self.dim}, d={self.d}, K={self.num_kernels}, sigma={sigma}, "
                f"anchors={self.anchors.shape[0]}, bounded={self.bounded}"
                + (f", faces={self.piece_sides.shape[0]}" if self.piecewise else ""))
