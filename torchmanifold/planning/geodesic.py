"""The free geodesic solver behind ``tm.geodesic`` (§IV-A2–4, Algorithm 1, Fig. 2).

A path of T waypoints q_1 … q_T with both ends fixed is planned in two phases:

1. **Initialisation** (Algorithm 1): both ends grow towards each other by geodesic steps of the
   training data's mean neighbour distance ℓ — the direction to the other end projected onto the
   tangent space, H Hᵀ diff/|diff| — until they are within ℓ of each other (or stop getting closer);
   the grown polyline is resampled to T waypoints by arc length.
2. **Optimisation** of the two errors of §IV-A4, each in its own subspace, per waypoint:

   - err_length = Σ ||q_i − q_{i−1}||², along the tangent space at each waypoint: the exact
     minimiser over tangential moves q_i + U_i a_i (U_i an orthonormal tangent basis), one
     block-tridiagonal (T−2)d × (T−2)d solve — a Newton step where the paper takes a gradient step;
   - err_M = Σ_i ||(I − P(q̄_i))(q_{i+1} − q_i)||², the part of each segment that leaves the
     tangent space at its midpoint q̄_i (Eq. 1 with ε eliminated), along the normal space at each
     waypoint: Gauss–Newton steps (the Jacobian includes the turn of the tangent space), each one block-tridiagonal
     (T−2)(D−d) solve each. This keeps ("sticks") the waypoints on the manifold.

   At convergence the discrete acceleration of the path is normal to the manifold (a discrete
   geodesic) and the segments lie in the tangent spaces.

Everything is batched over queries; the only Python loops are over iterations. Obstacles are
the business of :mod:`.obstacles`, whose solver bends this one's paths.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch

from .._checks import check_finite, check_states
from .._ops import matvec, rmatvec, row_dot
from ..manifold.limits import JointLimits
from ..manifold.model import TangentSpaceModel
from .batch import ActiveBatch, any_rows, in_chunks, released
from .frames import TangentField, tangent_bases, tangent_frames
from .layout import ROWS, Scratch, layout_for
from .faces import _bounded_rows, face_frames, neighbours_along, path_at_limit
from .steps import (_clip, _moved, bounded_manifold_step, length_step, manifold_error,
                    manifold_step, straight_line)
from .support import support_distance
from .trajectory import path_length, resample_path

INITS = ("algorithm1", "straight")
DEFAULT_TOL = {torch.float64: 1e-7, torch.float32: 1e-4}


@dataclass(frozen=True)
class GeodesicSettings:
    """Settings of :func:`geodesic`.

    Attributes:
        num_points: T waypoints, endpoints included (>= 2).
        init: ``"algorithm1"`` (the paper's growth from both ends) or ``"straight"`` (the straight
            line in state space).
        max_iter: optimisation iterations at most.
        tol: a query has converged when no waypoint moves by more than tol × the mean segment
            length in an iteration; None: 1e-7 for float64, 1e-4 for float32.
        retraction_steps: Gauss–Newton steps on err_M after each length step.
        step_length: ℓ of Algorithm 1; None: the model's mean neighbour distance.
        max_init_steps: growth steps of Algorithm 1 at most (each end).
        support_radius: a query is flagged as extrapolation when a waypoint lies farther than
            support_radius × ℓ from every training state.

    Raises:
        ValueError: naming the field: ``num_points`` not an integer >= 2, an unknown ``init``,
            ``max_iter``, ``retraction_steps`` or ``max_init_steps`` not a non-negative
            integer, ``tol`` or ``step_length`` not positive (or None), ``support_radius`` not
            positive.
    """

    num_points: int = 20
    init: str = "algorithm1"
    max_iter: int = 100
    tol: float | None = None
    retraction_steps: int = 1
    step_length: float | None = None
    max_init_steps: int = 1000
    support_radius: float = 2.0

    def __post_init__(self):
        if not isinstance(self.num_points, int) or self.num_points < 2:
            raise ValueError(f"num_points: expected an integer >= 2, got {self.num_points!r}")
        if self.init not in INITS:
            raise ValueError(f"init: expected one of {INITS}, got {self.init!r}")
        for name in ("max_iter", "retraction_steps", "max_init_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
        if self.tol is not None and not self.tol > 0:
            raise ValueError(f"tol: expected a positive number or None, got {self.tol!r}")
        if self.step_length is not None and not (self.step_length > 0
                                                 and math.isfinite(self.step_length)):
            raise ValueError(f"step_length: expected a positive number or None, "
                             f"got {self.step_length!r}")
        if not self.support_radius > 0:
            raise ValueError(f"support_radius: expected a positive number, "
                             f"got {self.support_radius!r}")


@dataclass
class GeodesicResult:
    """Planned paths, per query.

    Attributes:
        path: (B, T, D) waypoints; path[:, 0] is the start and path[:, -1] the goal, exactly.
        length: (B,) polyline length.
        converged: (B,) bool, the step tolerance was met within max_iter.
        iterations: (B,) optimisation iterations run (0 for a trivial path).
        manifold_error: (B,) sqrt(Σ||(I − P(q̄))Δ||² / Σ||Δ||²): the share of the path's
            segments that leaves the learnt tangent spaces (0 for a path on the manifold).
        support_distance: (B,) the largest distance from a waypoint to its nearest training state,
            in units of ℓ.
        extrapolation: (B,) bool, support_distance > settings.support_radius: the query leaves the
            data's support, where the model is not to be trusted.
        initial: (B, T, D) the initial path (Algorithm 1 or the straight line).
        settings: the settings used.
        at_limit: (B,) bool, some waypoint lies on a joint limit of the model (every waypoint
            lies within them; all False for a model without limits).

    Paths planned around obstacles come as its subclass
    :class:`~torchmanifold.planning.obstacles.ConstrainedGeodesicResult`.
    """

    path: torch.Tensor
    length: torch.Tensor
    converged: torch.Tensor
    iterations: torch.Tensor
    manifold_error: torch.Tensor
    support_distance: torch.Tensor
    extrapolation: torch.Tensor
    initial: torch.Tensor
    settings: GeodesicSettings = field(default_factory=GeodesicSettings)
    at_limit: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.path.shape[0]


# ---------------------------------------------------------------------------- phases
def algorithm1(model, start: torch.Tensor, goal: torch.Tensor, ell: float,
               num_points: int, max_steps: int, limits: JointLimits | None = None
               ) -> torch.Tensor:
    """The initial path of Algorithm 1, batched.

    Both ends take geodesic steps towards each other — ℓ times the direction to the other end
    projected onto the tangent space (at most a third of the gap, so they never cross) — until
    they are within ℓ, stop getting closer, or max_steps is reached; the two grown halves are
    joined and resampled to T waypoints by arc length. With joint limits every step is a box
    step (:meth:`JointLimits.step`) and an end on a bound grows along the face (the tangent
    space with the bound coordinates held, :func:`face_frames`), so the grown ends, and the
    resampled path between them, stay within the limits. (The paper's recursion grows each half
    towards the midpoint of the gap; the midpoint lies on the segment joining the two ends, so the
    projected step directions are the same.)

    Args:
        start, goal: (B, D); ell: step length ℓ; num_points: T.

    Returns:
        (B, T, D) with the exact endpoints.
    """
    left, right = start, goal
    lefts, rights = [left], [right]
    prev = torch.full(start.shape[:1], math.inf, dtype=start.dtype, device=start.device)
    active = torch.ones(start.shape[0], dtype=torch.bool, device=start.device)
    field = TangentField.of(model, start)
    clear = limits is None               # the ends known off every bound (after a box step)
    for _ in range(max_steps):
        diff = right - left
        dist = diff.norm(dim=-1)
        active = active & (dist >= ell) & (dist < prev)
        if not bool(active.any()):
            break
        prev = torch.where(active, dist, prev)
        unit = diff / dist.clamp_min(torch.finfo(dist.dtype).tiny)[:, None]
        ends = torch.stack([left, right], 1)
        towards = torch.stack([unit, -unit], 1)
        if not clear and any_rows(_bounded_rows(limits, ends)):
            # an end on a bound grows along the face: the learnt field continues past the bound,
            # and the set of optima runs along it
            u = face_frames(field, limits, ends)[0][..., :field.d]
            steps = matvec(u, rmatvec(u, towards))                       # (B, 2, D)
        else:                            # P(x) v = U Uᵀ v
            lo = layout_for(field, 2 * ends.shape[0])
            u = tangent_bases(field, lo.from_path(ends), lo)             # d vectors per (B, 2)
            steps = lo.to_path(lo.combine(u, lo.coords(u, lo.from_path(towards))))
        steps = steps * ((dist / 3.0).clamp_max(ell) * active)[:, None, None]   # min(ℓ, dist/3)
        if limits is not None:
            steps, clear = limits.move_inside(ends, steps)
        left, right = (ends + steps).unbind(1)
        lefts.append(left)
        rights.append(right)
    polyline = torch.cat([torch.stack(lefts, 1), torch.stack(rights[::-1], 1)], 1)
    return resample_path(polyline, num_points)


def optimise_path(model, path: torch.Tensor, settings: GeodesicSettings, *,
                  trust: float | None = None, length_steps: bool = True,
                  limits: JointLimits | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The two-step optimisation of §IV-A4 from an initial path; endpoints stay fixed.

    Args:
        path: (B, T, D) initial paths, T >= 3.
        trust: clip every waypoint's move (each length step and each err_M step) to trust × the
            path's mean segment length (None: unclipped). On a winding curve (d = 1) a
            waypoint's tangent *line* leaves the curve within a fraction of a segment, and the
            exact length step, the minimiser of a model linearised at each waypoint, then sends
            waypoints along it across the tube (:mod:`.demonstration`'s graph paths).
        length_steps: take the err_length steps (False: only the err_M steps, which move the
            path onto the learnt tangent spaces without shortening it).
        limits: optional joint limits (the path must start inside them): every move is a box
            step, the length step of a waypoint on a bound runs along the face its descent
            presses on and the err_M step holds its bound coordinates (:func:`face_frames`),
            and segments along a face are measured against the face's tangent space. Queries
            with no waypoint on a bound take exactly the unbounded steps.

    Returns:
        ((B, T, D) paths, (B,) converged, (B,) iterations).
    """
    b = path.shape[0]
    tol = settings.tol if settings.tol is not None else DEFAULT_TOL[path.dtype]
    active = torch.ones(b, dtype=torch.bool, device=path.device)
    iterations = torch.zeros(b, dtype=torch.long, device=path.device)
    path = path.clone()
    field = TangentField.of(model, path)
    batch = ActiveBatch(b, path.device)             # the queries still iterating
    work = path
    scratch = Scratch()                  # the rows-last err_M step's tables, reused
    # clear: no waypoint can lie on a bound (the fixed ends lie off every bound and the last
    # move kept the moved ones strictly inside, JointLimits.move_inside): no bounded rows test
    ends_clear = limits is None or not any_rows(_bounded_rows(limits, path[:, [0, -1]]))
    clear = limits is None
    for it in range(settings.max_iter):
        limit = None
        if trust is not None:
            steps = work[:, 1:] - work[:, :-1]
            limit = trust * row_dot(steps, steps).sqrt().mean(-1)                # (B',)
        # one frame per interior waypoint: tangent part for the length step, normal for err_M's
        rows = None if clear else _bounded_rows(limits, work)
        lo = layout_for(field, work.shape[0] * (work.shape[1] - 2), bounded=any_rows(rows))
        if any_rows(rows):
            inner = work[:, 1:-1]
            lap = work[:, 2:] - 2.0 * inner + work[:, :-2]      # the length step's descent
            frames = face_frames(field, limits, inner, lap, neighbours_along(limits, work))[0]
        else:
            frames = tangent_frames(field, lo.from_path(work[:, 1:-1]), layout=lo)
        moved = 0.0
        if length_steps:
            move = length_step(work, lo.sub(frames, slice(None), slice(None, field.d)), lo)
            work, move, inside = _moved(work, _clip(move, limit), limits)
            clear = ends_clear and inside
            moved = row_dot(move, move).amax(-1).sqrt()
        for _ in range(settings.retraction_steps):
            rows = None if clear else _bounded_rows(limits, work)
            if not any_rows(rows):
                fix = manifold_step(field, work, frames, layout=lo,
                                    scratch=None if lo is ROWS else scratch)
            else:
                if lo is not ROWS:       # the length step reached a bound: the held step
                    frames, lo = lo.stack_to_rows(frames), ROWS
                fix = bounded_manifold_step(field, limits, work, frames, rows=rows)
            work, fix, inside = _moved(work, _clip(fix, limit), limits)
            clear = ends_clear and inside
            moved = moved + row_dot(fix, fix).amax(-1).sqrt()
        steps = work[:, 1:] - work[:, :-1]
        done = moved <= tol * row_dot(steps, steps).sqrt().mean(-1)
        if bool(done.any()):             # converged queries leave the batch, with their paths
            rows = batch.idx[done]
            path[rows], iterations[rows], active[rows] = work[done], it + 1, False
            (work,) = batch.leave(done, work)
            if batch.empty:
                break
    if settings.max_iter and not batch.empty:    # max_iter: the rest keep their last paths
        path[batch.idx], iterations[batch.idx] = work, settings.max_iter
    return path, ~active, iterations


# ---------------------------------------------------------------------------- public
def step_length_of(model: TangentSpaceModel, settings: GeodesicSettings) -> float:
    """ℓ: the settings' step_length, else the model's mean neighbour distance."""
    if settings.step_length is not None:
        return float(settings.step_length)
    ell = model.mean_edge_length
    if not (math.isfinite(ell) and ell > 0):
        raise ValueError("step_length: the model has no mean neighbour distance "
                         "(mean_edge_length); pass step_length=ℓ explicitly")
    return ell


@dataclass(frozen=True)
class GeodesicQuery:
    """A checked geodesic call: what :func:`solve` plans (see :meth:`check`).

    Attributes:
        start, goal: (B, D) checked states (one dtype and device); settings: the settings with
        the call's overrides; limits: the model's joint limits in that dtype, or None; ell: ℓ;
        initial: (B, T, D) given initial paths, or None (Algorithm 1 or the straight line).
    """

    start: torch.Tensor
    goal: torch.Tensor
    settings: GeodesicSettings
    limits: JointLimits | None
    ell: float
    initial: torch.Tensor | None = None

    @classmethod
    def check(cls, model, start, goal, num_points: int | None = None, *,
              settings: GeodesicSettings | None = None, initial=None,
              **overrides) -> "GeodesicQuery":
        """Check the arguments of a geodesic call (see :func:`free_geodesic`).

        Raises:
            ValueError: naming the argument at fault.
        """
        if not isinstance(model, TangentSpaceModel):
            raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
        if settings is not None and not isinstance(settings, GeodesicSettings):
            raise ValueError(f"settings: expected a GeodesicSettings, got "
                             f"{type(settings).__name__}")
        settings = settings or GeodesicSettings()
        if initial is not None and num_points is None:
            num_points = initial.shape[1] if isinstance(initial, torch.Tensor) \
                and initial.dim() == 3 else None
        if num_points is not None:
            overrides["num_points"] = num_points
        settings = replace(settings, **overrides) if overrides else settings
        start = check_states("start", start, model.dim)
        goal = check_states("goal", goal, model.dim, like=start)
        limits = JointLimits.of(model, start)
        if limits is not None:
            limits.check("start", start)
            limits.check("goal", goal)
        if initial is not None:
            initial = _check_initial(initial, start, goal, settings.num_points)
            if limits is not None:
                limits.check("initial", initial.reshape(-1, model.dim))
        return cls(start, goal, settings, limits, step_length_of(model, settings), initial)


def _check_initial(initial, start: torch.Tensor, goal: torch.Tensor, t: int) -> torch.Tensor:
    """initial: (B, T, D) paths from start to goal, exactly, like start."""
    b, dim = start.shape
    if not isinstance(initial, torch.Tensor) or initial.shape != (b, t, dim):
        shape = tuple(initial.shape) if isinstance(initial, torch.Tensor) else type(initial).__name__
        raise ValueError(f"initial: expected ({b}, {t}, {dim}) paths (B, T, D), got {shape}")
    if initial.dtype != start.dtype or initial.device != start.device:
        raise ValueError(f"initial: expected dtype {start.dtype} on {start.device} like start, "
                         f"got {initial.dtype} on {initial.device}")
    check_finite("initial", initial)
    if not (torch.equal(initial[:, 0], start) and torch.equal(initial[:, -1], goal)):
        raise ValueError("initial: its first and last waypoints must be start and goal, exactly")
    return initial


def solve(model: TangentSpaceModel, query: GeodesicQuery) -> GeodesicResult:
    """The free solver: Algorithm 1 (or the straight line, or the given initial paths), then
    the optimisation of §IV-A4, for a checked :class:`GeodesicQuery`."""
    start, goal, settings, limits = query.start, query.goal, query.settings, query.limits
    ell, t = query.ell, settings.num_points
    with torch.inference_mode():         # no autograd bookkeeping (see batch.released)
        field = TangentField.cached(model, start.dtype, start.device)
        if query.initial is not None:
            initial = query.initial.clone()
        elif settings.init == "algorithm1":
            initial = algorithm1(field, start, goal, ell, t, settings.max_init_steps, limits)
        else:
            initial = straight_line(start, goal, t)
        trivial = (goal - start).norm(dim=-1) == 0
        some_trivial = any_rows(trivial)         # (else the wheres below change nothing)
        if some_trivial:
            initial = torch.where(trivial[:, None, None], start[:, None], initial)
        if t > 2:
            path, converged, iterations = optimise_path(field, initial, settings, limits=limits)
        else:
            path = initial.clone()
            converged = torch.ones(start.shape[0], dtype=torch.bool, device=start.device)
            iterations = torch.zeros(start.shape[0], dtype=torch.long, device=start.device)
        if some_trivial:
            path = torch.where(trivial[:, None, None], initial, path)
            converged = converged | trivial
            iterations = torch.where(trivial, torch.zeros_like(iterations), iterations)
        error = manifold_error(field, path, limits)
        support = support_distance(model, path, ell)
        length, at_limit = path_length(path), path_at_limit(limits, path)
    path, length, converged, iterations, error, support, initial, at_limit = released(
        path, length, converged, iterations, error, support, initial, at_limit)
    return GeodesicResult(path=path, length=length, converged=converged,
                          iterations=iterations, manifold_error=error, support_distance=support,
                          extrapolation=support > settings.support_radius, initial=initial,
                          settings=settings, at_limit=at_limit)


def free_geodesic(model: TangentSpaceModel, start, goal, num_points: int | None = None, *,
                  settings: GeodesicSettings | None = None, initial=None,
                  **overrides) -> GeodesicResult:
    """Geodesic paths on the learnt manifold between start and goal states (§IV-A), without
    obstacles (``tm.geodesic`` without ``obstacles=``).

    Args:
        model: a fitted :class:`TangentSpaceModel`.
        start: (B, D) start states (or (D,) for one query); float32 or float64, on any device.
        goal: (B, D) goal states, same dtype and device as ``start``.
        num_points: T waypoints including both ends (default 20; with ``initial``, its T).
        settings: :class:`GeodesicSettings`; keyword overrides (``max_iter=...``) replace fields.
        initial: optional (B, T, D) initial paths from start to goal (their ends exactly start
            and goal, inside the joint limits), optimised instead of Algorithm 1's (``init``
            is then not used); with ``max_iter=0`` they are returned as they are.

    Returns:
        A :class:`GeodesicResult` with ``path`` (B, T, D), ``length``, ``converged``,
        ``iterations``, ``manifold_error``, the ``extrapolation`` and ``at_limit`` flags, per
        query. A query whose start equals its goal gets the trivial path (T copies, length 0,
        converged, 0 iterations).

    With joint limits on the model (``model.lower``/``model.upper``) every waypoint of the
    initial and the optimised path stays within them (:func:`optimise_path`), and
    ``at_limit`` flags the paths that touch one.

    A large batch is solved :data:`~.batch.CHUNK_QUERIES` queries at a time
    (:func:`~.batch.in_chunks`), so its working memory stays bounded.

    Raises:
        ValueError: a wrong shape or dimension, NaN/Inf, mismatched dtypes or devices,
            num_points < 2, a setting out of range, or a start or goal outside the model's
            joint limits.
    """
    query = GeodesicQuery.check(model, start, goal, num_points, settings=settings,
                                initial=initial, **overrides)
    return in_chunks(lambda s, g, i: solve(model, replace(query, start=s, goal=g, initial=i)),
                     query.start.shape[0], query.start, query.goal, query.initial)


__all__ = ["GeodesicQuery", "GeodesicResult", "GeodesicSettings", "algorithm1", "free_geodesic",
           "optimise_path", "solve"]
