"""Joint limits of a skill manifold: the box l <= q <= u, and how solvers move inside it.

Where a skill's optimum saturates a joint limit, the set of optima has a boundary: it runs on
the interior up to the bound and continues *along* the bound (the face q_j = u_j). A smooth
learnt tangent field carries on past the bound, so the solvers keep their states inside the box
by two rules (see :mod:`torchmanifold.planning.geodesic`):

- every move is a **box step** (:meth:`JointLimits.step`): the components of a move that would
  push a coordinate already at a bound further out are dropped (the move is projected onto the
  face), and the rest of the move is shortened so that no coordinate crosses a bound; the
  coordinates that reach a bound are placed on it exactly;
- on a face the tangent space is the learnt one with the bound coordinates masked out (an
  **active set**), so tangential moves run along the face and the on-manifold step works in the
  remaining directions.

This module holds the maths that needs no model: checks, at-limit masks, the box step and the
distance to the box. It is imported by the model (limits are buffers), by fitting (the warning
when the data touch a limit) and by the planners.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import torch

from .._checks import FLOAT_DTYPES
from .._device import branches_on_data

#: a training state within this distance (rad) of a bound counts as at the limit
DATA_ATOL = 1e-6
#: solvers place states on a bound exactly; this slack only absorbs rounding of given states
SOLVER_ATOL = {torch.float64: 1e-12, torch.float32: 1e-6}


class JointLimitWarning(UserWarning):
    """The training data touch a joint limit: the set of optima has a boundary there."""


def check_limits(lower, upper, dim: int, dtype=torch.float64, device=None
                 ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """Validate optional joint limits.

    Args:
        lower, upper: (D,) limits, both or neither (None: unbounded); ±inf entries allowed.
        dim: D.

    Returns:
        ((D,) lower, (D,) upper) in ``dtype`` on ``device``, or (None, None).

    Raises:
        ValueError: naming ``lower``/``upper``: only one given, wrong shape, NaN, or lower >= upper.
    """
    if lower is None and upper is None:
        return None, None
    if lower is None or upper is None:
        raise ValueError("lower, upper: give both joint limits or neither")
    out = []
    for name, v in (("lower", lower), ("upper", upper)):
        if isinstance(v, torch.Tensor) and v.dtype not in FLOAT_DTYPES:
            raise ValueError(f"{name}: expected float joint limits, got dtype {v.dtype}")
        try:
            t = torch.as_tensor(v, dtype=torch.float64).detach().clone()
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"{name}: expected ({dim},) joint limits ({exc})") from None
        if t.shape != (dim,):
            raise ValueError(f"{name}: expected ({dim},) joint limits, got shape {tuple(t.shape)}")
        if bool(torch.isnan(t).any()):
            raise ValueError(f"{name}: expected joint limits without NaN")
        out.append(t)
    if not bool((out[0] < out[1]).all()):
        bad = (out[0] >= out[1]).nonzero().squeeze(-1).tolist()
        raise ValueError(f"lower: expected lower < upper for every joint, not so for joints {bad}")
    return out[0].to(dtype=dtype, device=device), out[1].to(dtype=dtype, device=device)


def limit_side(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor,
               atol: float) -> torch.Tensor:
    """Which bound each coordinate is at.

    Args:
        q: (..., D) states; lower, upper: (D,).
        atol: distance that counts as at the bound.

    Returns:
        (..., D) int8: +1 at (or beyond) the upper bound, −1 at the lower one, 0 inside.
    """
    return _side(q, lower + atol, upper - atol)


def _side(q: torch.Tensor, inner_lower: torch.Tensor, inner_upper: torch.Tensor) -> torch.Tensor:
    """:func:`limit_side` from the bounds moved inwards by atol."""
    return (q >= inner_upper).to(torch.int8) - (q <= inner_lower).to(torch.int8)


def at_limit(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor,
             atol: float = DATA_ATOL) -> torch.Tensor:
    """(..., D) states -> (..., D) bool: the coordinate lies within atol of a bound (or beyond)."""
    return limit_side(q, lower, upper, atol) != 0


def limit_violation(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """How far states lie outside the box: (..., D) -> (...,), the largest coordinate excess
    (0 inside)."""
    excess = torch.maximum(lower - q, q - upper).clamp_min(0.0)
    return excess.amax(-1)


def box_step(q: torch.Tensor, move: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor,
             atol: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Move states inside the box without crossing a bound.

    1. A coordinate at a bound whose move points out of the box does not move (the move is
       projected onto the face);
    2. the remaining move is scaled by the largest α <= 1 that keeps every coordinate inside
       (per state, so a tangential move stays tangential);
    3. coordinates that reach a bound are placed on it exactly.

    Args:
        q: (..., D) states inside the box; move: (..., D) proposed moves; lower, upper: (D,).
        atol: distance that counts as at the bound.

    Returns:
        ((..., D) moved states, (..., D) bool: the coordinate was held or stopped at a bound).
    """
    side = limit_side(q, lower, upper, atol)
    held = ((side > 0) & (move > 0)) | ((side < 0) & (move < 0))
    move = torch.where(held, torch.zeros_like(move), move)
    tiny = torch.finfo(q.dtype).tiny
    room = torch.where(move > 0, (upper - q) / move.clamp_min(tiny),
                       torch.where(move < 0, (lower - q) / move.clamp_max(-tiny),
                                   torch.full_like(q, math.inf)))
    alpha = room.clamp_min(0.0).amin(-1, keepdim=True).clamp_max(1.0)
    new = q + alpha * move
    hit_up = (move > 0) & (new >= upper - atol)
    hit_lo = (move < 0) & (new <= lower + atol)
    new = torch.where(hit_up, upper.expand_as(new), torch.where(hit_lo, lower.expand_as(new), new))
    return new, held | hit_up | hit_lo


@dataclass(frozen=True)
class JointLimits:
    """A model's joint limits in a solver's dtype and device.

    Attributes:
        lower, upper: (D,) bounds; atol: what counts as at a bound (:data:`SOLVER_ATOL`).
        inner_lower, inner_upper: (D,) lower + atol and upper − atol: a coordinate at or below
            inner_lower is on the lower bound, at or above inner_upper on the upper one
            (computed once, for the solvers' per-step tests).
    """

    lower: torch.Tensor
    upper: torch.Tensor
    atol: float
    inner_lower: torch.Tensor = field(init=False, repr=False, compare=False)
    inner_upper: torch.Tensor = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "inner_lower", self.lower + self.atol)
        object.__setattr__(self, "inner_upper", self.upper - self.atol)

    @classmethod
    def of(cls, model, like: torch.Tensor) -> "JointLimits | None":
        """The limits of ``model`` (anything with ``lower``/``upper``) cast like ``like``, or
        None for an unbounded model."""
        lower, upper = getattr(model, "lower", None), getattr(model, "upper", None)
        if lower is None or upper is None:
            return None
        return cls(lower.detach().to(like), upper.detach().to(like), SOLVER_ATOL[like.dtype])

    def side(self, q: torch.Tensor) -> torch.Tensor:
        """(..., D) -> (..., D) int8, see :func:`limit_side`."""
        return _side(q, self.inner_lower, self.inner_upper)

    def at(self, q: torch.Tensor) -> torch.Tensor:
        """(..., D) -> (..., D) bool: on a bound (:meth:`side` != 0, in two comparisons)."""
        return (q <= self.inner_lower) != (q >= self.inner_upper)

    def step(self, q: torch.Tensor, move: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:func:`box_step` with these limits."""
        return box_step(q, move, self.lower, self.upper, self.atol)

    def move(self, q: torch.Tensor, move: torch.Tensor) -> torch.Tensor:
        """The move of :meth:`step` (q + move is the stepped state), ``move`` itself — bit for
        bit — for the states it leaves unchanged, so that unbounded queries take exactly the
        unbounded steps."""
        return self.move_inside(q, move)[0]

    def move_inside(self, q: torch.Tensor, move: torch.Tensor) -> tuple[torch.Tensor, bool]:
        """(:meth:`move`, whether every coordinate of q and of q + move is known to lie
        strictly inside the box, off every bound): the usual case, answered from the data on
        the CPU only (a host read, :func:`branches_on_data`; elsewhere False), where the box
        step leaves the move as it is."""
        if branches_on_data(q):
            target = q + move
            if bool(((torch.minimum(q, target) > self.inner_lower)
                     & (torch.maximum(q, target) < self.inner_upper)).all()):
                return move, True
        new = self.step(q, move)[0]
        return torch.where((new == q + move).all(-1, keepdim=True), move, new - q), False

    def violation(self, q: torch.Tensor) -> torch.Tensor:
        """(..., D) -> (...,): :func:`limit_violation`."""
        return limit_violation(q, self.lower, self.upper)

    def check(self, name: str, q: torch.Tensor) -> torch.Tensor:
        """Reject states outside the box (beyond rounding, ``atol``).

        Raises:
            ValueError: naming ``name``, the states and joints that lie outside.
        """
        excess = self.violation(q)
        bad = excess > self.atol
        if bool(bad.any()):
            rows = bad.nonzero().squeeze(-1).tolist()
            raise ValueError(f"{name}: states {rows[:10]}{'...' if len(rows) > 10 else ''} lie "
                             f"outside the model's joint limits (by up to {float(excess.max()):.3g}"
                             f" rad); give states within lower <= q <= upper")
        return q


def warn_at_limits(q: torch.Tensor, lower, upper, names=None, atol: float = DATA_ATOL,
                   stacklevel: int = 3) -> int:
    """Warn once when training states lie at a joint limit.

    Args:
        q: (N, D) training states; lower, upper: (D,) limits or None; names: optional joint
            names for the message.

    Returns:
        The number of states at a limit (0: no warning).
    """
    if lower is None or upper is None:
        return 0
    lower = torch.as_tensor(lower).to(q)
    upper = torch.as_tensor(upper).to(q)
    at = at_limit(q, lower, upper, atol)                      # (N, D)
    count = int(at.any(-1).sum())
    if count:
        per = at.sum(0).tolist()
        joints = ", ".join(f"{names[j] if names else j}: {n}" for j, n in enumerate(per) if n)
        warnings.warn(f"fit_manifold: {count} of {q.shape[0]} training states lie at a joint limit "
                      f"(within {atol:g} rad; states per joint: {joints}). The set of optima has "
                      f"a boundary there — it runs along the limit — and the learnt tangent field "
                      f"is one-sided near it; the planners keep their states within the limits "
                      f"and flag results that touch one (at_limit).",
                      JointLimitWarning, stacklevel=stacklevel)
    return count


def data_limits(data, lower, upper, states: torch.Tensor
                ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """The joint limits of a fit: the ``lower``/``upper`` arguments, else the data's own
    (``SkillData.lower``/``upper``), else none; checked against the training states, with one
    :class:`JointLimitWarning` when some of them lie at a limit.

    Args:
        data: SkillData or an (N, D) tensor; lower, upper: (D,) or None; states: (N, D).

    Raises:
        ValueError: naming ``lower``/``upper``: malformed, or training states outside them.
    """
    if lower is None and upper is None:
        lower, upper = getattr(data, "lower", None), getattr(data, "upper", None)
    lower, upper = check_limits(lower, upper, states.shape[1])
    if lower is None:
        return None, None
    excess = limit_violation(states.to(torch.float64), lower, upper)
    if bool((excess > DATA_ATOL).any()):
        raise ValueError(f"lower, upper: {int((excess > DATA_ATOL).sum())} training states lie "
                         f"outside the joint limits (by up to {float(excess.max()):.3g} rad)")
    meta = getattr(data, "meta", None) or {}
    warn_at_limits(states, lower, upper, names=meta.get("joint_names"), stacklevel=4)
    return lower, upper


__all__ = ["data_limits", "DATA_ATOL", "JointLimitWarning", "JointLimits", "SOLVER_ATOL", "at_limit",
           "box_step", "check_limits", "limit_side", "limit_violation", "warn_at_limits"]
