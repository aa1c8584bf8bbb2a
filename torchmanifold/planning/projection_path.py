"""The iteration of the projection (§IV-C): the moving point is the free end of a short
on-manifold path from the start (see :mod:`.projection`'s docstring), and each iteration

1. pulls the end towards the target (:func:`newton_pull`, or the paper's step),
2. spreads the interior waypoints evenly (the exact err_length step),
3. pulls the path, end included, back onto the manifold (a Gauss–Newton step on err_M),

all within the joint limits where the model has them (the active set of :mod:`.faces`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .._bases import householder_frame
from .._ops import matvec, rmatvec
from ..manifold.limits import JointLimits
from .batch import ActiveBatch, any_rows
from .faces import _bounded_rows, face_frames, neighbours_along
from .frames import TangentField, tangent_frames
from .layout import layout_for
from .steps import bounded_manifold_step, length_step, manifold_step


DEFAULT_TOL = {torch.float64: 1e-9, torch.float32: 1e-5}


@dataclass(frozen=True)
class ProjectionSettings:
    """Settings of :func:`projection`.

    Attributes:
        num_points: T waypoints of the path from the start to the projection (>= 2).
        step: α of the paper's update, in (0, 1].
        max_iter: iterations at most.
        tol: converged when no waypoint moves by more than tol × (1 + ||q − start||), or
            away from the joint limits when the contraction of the last two iterations'
            moves bounds the moves still to come below that (:func:`_converged`);
            None: 1e-9 (float64), 1e-5 (float32).
        support_radius: flag a projection farther than this many ℓ (the data's mean neighbour
            distance) from every training state.
        bound: None (the closest point of the learnt manifold, wherever it is), or hold the
            projection within this many training-state spacings (:func:`~.support.anchor_spacing`) of a
            training state (see the module docstring); more ``num_points`` place the cut finer.
        newton: the end's move where no waypoint lies on a joint limit: True, the Newton step
            of :func:`newton_pull` (the tangent space's turn included: quadratic convergence);
            False, the paper's step α P(q')(q − q') alone (linear convergence). Both have the
            same fixed points.

    Raises:
        ValueError: naming the field: ``num_points`` not an integer >= 2, ``step`` outside
            (0, 1], ``max_iter`` not a non-negative integer, ``tol``, ``support_radius`` or
            ``bound`` not positive (``tol`` and ``bound`` may be None), ``newton`` not a bool.
    """

    num_points: int = 6
    step: float = 1.0
    max_iter: int = 100
    tol: float | None = None
    support_radius: float = 2.0
    bound: float | None = None
    newton: bool = True

    def __post_init__(self):
        if not isinstance(self.num_points, int) or self.num_points < 2:
            raise ValueError(f"num_points: expected an integer >= 2, got {self.num_points!r}")
        if not 0 < self.step <= 1:
            raise ValueError(f"step: expected 0 < step <= 1, got {self.step!r}")
        if not isinstance(self.max_iter, int) or self.max_iter < 0:
            raise ValueError(f"max_iter: expected a non-negative integer, got {self.max_iter!r}")
        if self.tol is not None and not self.tol > 0:
            raise ValueError(f"tol: expected a positive number or None, got {self.tol!r}")
        if not self.support_radius > 0:
            raise ValueError(f"support_radius: expected a positive number, "
                             f"got {self.support_radius!r}")
        if self.bound is not None and not self.bound > 0:
            raise ValueError(f"bound: expected None or a positive number, got {self.bound!r}")
        if not isinstance(self.newton, bool):
            raise ValueError(f"newton: expected True or False, got {self.newton!r}")


def tangent_at(field: TangentField, x: torch.Tensor):
    """The field at states x ((B, n, D) or (B, D)), once for every step that needs it there:
    (layout, features, H, orthonormal U, frames), each with x's rows (B, n) or (B,) in the
    layout's form (:func:`.layout.layout_for` of their number); the frames are
    :func:`.frames.tangent_frames`' (their first d vectors are U, the rest span the normal
    space), U a view of them."""
    rows = x.shape[:-1]
    lo = layout_for(field, rows.numel())
    f = field.features(lo.flat(lo.from_path(x), 1), lo)
    h = field.tangent_of_features(f, lo)
    frames = lo.unflat(householder_frame(h, lo), 2, rows)
    u = lo.sub(frames, slice(None), slice(None, field.d))   # the pull and the spread:
    return lo, lo.unflat(f, 1, rows), lo.unflat(h, 2, rows), u, frames   # basis-invariant


def newton_pull(field: TangentField, x: torch.Tensor, q: torch.Tensor, at=None) -> torch.Tensor:
    """The tangential move of x towards the closest point to q: a Newton step on Uᵀ(q − x) = 0.

    The paper's step P(x)(q − x) ignores that the tangent space turns as x moves: on a manifold
    of curvature κ it over- or undershoots by the factor 1 ± κ·dist, so the iteration converges
    only linearly. Along a tangential move U a, Uᵀ d[P r] = (M − I) a with r = q − x and
    M[:, j] = R⁻ᵀ dH[u_j]ᵀ N r (H = U R, N = I − UUᵀ; the second fundamental form applied to
    the normal part of r), so the Newton move is U a with (I − M) a = Uᵀ r. Where that system
    is singular or its move more than twice the paper's (x near a centre of curvature, where the
    stationary point is no minimum) the paper's move is taken. Both vanish at the same points.

    Args:
        x: (B, D) on-manifold states; q: (B, D) targets.
        at: optional :func:`tangent_at` (field, x) already evaluated.

    Returns:
        (B, D) moves U a.
    """
    lo, f, h, u = (tangent_at(field, x) if at is None else at)[:4]
    xl, r = lo.from_path(x), lo.from_path(q - x)
    r_tri = lo.gram(u, h)                                                # H = U R
    a0 = lo.coords(u, r)                                                 # Uᵀ r
    normal = r - lo.combine(u, a0)                                       # N r
    # dH along each u_j: ∂f_k/∂x·u_j = f_k (μ_k − x)·u_j / σ²; m: vector i of M per j
    dh = field.tangent_slopes(f, xl, lo.swap(u), lo)
    turn = lo.matrix(lo.swap(lo.coords(dh, lo.inner(normal, 1))))      # column j: dH[u_j]ᵀ N r
    # (I − M) a = Uᵀ r times Rᵀ: (Rᵀ − [dH[u_j]ᵀ N r]_j) a = Rᵀ Uᵀ r, one solve
    a = lo.solve_small(lo.swap(r_tri) - turn, lo.coords(lo.matrix(r_tri), a0))
    aa = lo.dot(a, a)
    ok = aa <= 4.0 * lo.dot(a0, a0)          # False where aa is NaN or inf (a0 is finite)
    return lo.to_path(lo.combine(u, torch.where(lo.bcast(ok), a, a0)))


@dataclass
class _Bounds:
    """The joint-limit state of one projection iteration: rows (B,) some waypoint on a bound;
    side0 (B, T, D) the sides at the iteration's start; released (B, T, D) the coordinates
    released from a bound; stuck (B, T, D) bounds held for good."""

    rows: torch.Tensor
    side0: torch.Tensor | None
    released: torch.Tensor | None
    stuck: torch.Tensor


def _boxed(limits: JointLimits | None, q: torch.Tensor, move: torch.Tensor):
    """(the box step's move, whether q and q + move lie strictly inside the limits:
    :meth:`JointLimits.move_inside`; True without limits)."""
    return (move, True) if limits is None else limits.move_inside(q, move)


def _at_end(at):
    """:func:`tangent_at` of waypoints 1 … T−1 -> that of the end alone."""
    lo, f, h, u = at[:4]
    return lo, lo.pick(f, -1, slice(None)), *(lo.pick(x, -1, slice(None), slice(None))
                                               for x in (h, u))


def _pull_end(field, limits, work, goal, settings, bounds: _Bounds, release: bool, at=None):
    """Step 1: the end's move towards the goal (B, D), within the limits, and whether it
    stayed strictly inside them (:func:`_boxed`); ``at``: :func:`tangent_at` waypoints
    1 … T−1 of work, where no waypoint lies on a bound."""
    end = work[:, -1]
    if any_rows(bounds.rows):
        # a waypoint on a bound is released when its pull points back into the box — unless
        # it was released before and came straight back to the bound (the pull and the err_M
        # step disagree: the closest point is on the bound), which would repeat forever
        frames_end, end_mask = face_frames(field, limits, end[:, None],
                                           (goal - end)[:, None] if release else None,
                                           bounds.stuck[:, -1:])
        bounds.released[:, -1] = (bounds.side0[:, -1] != 0) & (end_mask[:, 0] > 0)
        u_end = frames_end[:, 0, :, :field.d]                            # (B, D, d)
        pull = settings.step * matvec(u_end, rmatvec(u_end, goal - end))
        if settings.newton:          # the queries with nothing on a bound: as unbounded
            pull = torch.where(bounds.rows[:, None], pull,
                               settings.step * newton_pull(field, end, goal))
    elif settings.newton:
        pull = settings.step * newton_pull(field, end, goal, _at_end(at))
    else:
        lo, _, _, u_end = _at_end(at)
        pull = settings.step * lo.to_path(lo.combine(u_end, lo.coords(
            u_end, lo.from_path(goal - end))))
    return _boxed(limits, end, pull)


def _spread(field, limits, work, bounds: _Bounds, release: bool, at=None):
    """Step 2: the interior waypoints' length step (B, T−2, D), within the limits, and
    whether it stayed strictly inside them (:func:`_boxed`); ``at`` as :func:`_pull_end`'s."""
    inner = work[:, 1:-1]
    if any_rows(bounds.rows):
        lap = work[:, 2:] - 2.0 * inner + work[:, :-2]
        frames, inner_mask = face_frames(field, limits, inner, lap if release else None,
                                         neighbours_along(limits, work) | bounds.stuck[:, 1:-1])
        bounds.released[:, 1:-1] = (bounds.side0[:, 1:-1] != 0) & (inner_mask > 0)
        move = length_step(work, frames[..., :field.d])
    else:
        lo, u = at[0], at[3]
        move = length_step(work, lo.pick(u, slice(None, -1), slice(None), slice(None)), lo)
    return _boxed(limits, inner, move)


def _retract(field, limits, work, clear: bool = False, at=None):
    """Step 3: the err_M step of the waypoints 1 … T−1 (B, T−1, D), within the limits, and
    whether it stayed strictly inside them (:func:`_boxed`); ``clear``: no waypoint of work
    lies on a bound (known to the caller). ``at``: :func:`tangent_at` of the waypoints 1 … T−1
    at the iteration's start, whose frames give the normal moves (the frames where the
    waypoints were before the pull and the spread: at a fixed point the same); None: the
    frames where they are now."""
    moving = work[:, 1:]
    rows = None if limits is None or clear else _bounded_rows(limits, work)
    lo = layout_for(field, moving.shape[0] * moving.shape[1], any_rows(rows))
    frames = (at[4] if at is not None and at[0] is lo
              else tangent_frames(field, lo.from_path(moving), layout=lo))
    if any_rows(rows):
        # a kink segment is measured: it ties the end on a bound to the path's leaf
        fix = bounded_manifold_step(field, limits, work, frames, free_kinks=False, rows=rows)
    else:
        fix = manifold_step(field, work, frames, layout=lo)
    return _boxed(limits, moving, fix)


def _moves(field, limits, work, goal, settings, bounds: _Bounds, release: bool,
           defer: bool = False, start_clear: bool = True):
    """Steps 1–3 of one iteration, moving ``work`` (B, T, D) in place: ((B,) how far its
    waypoints moved — the end's pull, the largest spread and the largest err_M move, added —
    and whether every move stayed strictly inside the limits (:func:`_boxed`)).

    ``defer``: no waypoint lies on a bound at the start: the pull and the spread are taken
    without their box tests, and the err_M step's test, of the waypoints after both, stands
    for all three (False: the caller runs the iteration again from the same work, tested).
    ``start_clear``: the start lies off every bound."""
    t = work.shape[1]
    box = None if defer else limits
    # the field at waypoints 1 … T−1, shared by the pull and the spread
    at = None if any_rows(bounds.rows) else tangent_at(field, work[:, 1:])
    pull, inside = _pull_end(field, box, work, goal, settings, bounds, release, at)
    work[:, -1].add_(pull)
    moved = torch.linalg.vector_norm(pull, dim=-1)
    if t > 2:
        move, spread_inside = _spread(field, box, work, bounds, release, at)
        inside = inside and spread_inside
        work[:, 1:-1].add_(move)
        moved = moved + torch.linalg.vector_norm(move, dim=-1).amax(-1)
    fix, inside = _retract(field, limits, work, start_clear and inside, at)
    work[:, 1:].add_(fix)
    return moved + torch.linalg.vector_norm(fix, dim=-1).amax(-1), inside


def _converged(moved, prev, tol_w, free, rows_before, rows_after):
    """(B,) converged: no waypoint moved by more than tol_w, or — for a query with no waypoint
    on a bound in this iteration and the one before — the moves left are certified below
    tol_w by the contraction of the last two moves: at the rate θ = moved / prev < ½ the moves
    still to come sum to at most moved θ / (1 − θ) <= 2 moved² / prev, which is tested (it
    implies θ < ½ where moved > tol_w). Returns (converged, free: no waypoint of the query on
    a bound at this iteration's start or end, for the next call; None: every query)."""
    now = None
    for rows in (rows_before, rows_after):
        if rows is not None:
            now = ~rows if now is None else now & ~rows
    certified = 2.0 * moved * moved <= tol_w * prev      # False at the first (prev NaN)
    for mask in (now, free):
        if mask is not None:
            certified = certified & mask
    return (moved <= tol_w) | certified, now


def project_paths(field: TangentField, target: torch.Tensor, start: torch.Tensor,
                  settings: ProjectionSettings, limits: JointLimits | None = None,
                  release: bool = True):
    """The iteration of the module docstring.

    Args:
        target: (B, D) the states to project; start: (B, D) on-manifold starts (inside the
            limits, when there are limits).
        limits: optional joint limits (see :mod:`.projection`'s docstring); queries whose path
            touches no bound take exactly the unbounded steps.
        release: the active-set strategy at the bounds: True, a waypoint on a bound leaves it
            when its pull points back into the box (:func:`.faces.face_frames`; a waypoint
            that comes straight back is held from then on); False, a coordinate that reaches a
            bound stays on it.

    Returns:
        ((B, T, D) paths whose last waypoint is the projection, (B,) converged, (B,) iterations).
    """
    b, t = target.shape[0], settings.num_points
    tol = settings.tol if settings.tol is not None else DEFAULT_TOL[target.dtype]
    scale = 1.0 + (target - start).norm(dim=-1)
    path = start[:, None].repeat(1, t, 1)                # every waypoint at the start
    converged = torch.zeros(b, dtype=torch.bool, device=target.device)
    iterations = torch.zeros(b, dtype=torch.long, device=target.device)
    batch = ActiveBatch(b, target.device)
    work, goal, tol_w = path.clone(), target, tol * scale        # work: moved in place
    stuck = torch.zeros_like(path, dtype=torch.bool)        # (B, T, D) bounds held for good
    # clear: no waypoint can lie on a bound (the start lies off every bound and the last box
    # steps kept the moved waypoints strictly inside): the bounded rows need no test
    start_clear = limits is None or not any_rows(_bounded_rows(limits, start[:, None]))
    # (every waypoint at the start); on: (B,) some waypoint on a bound, None for none
    on = None if start_clear else _bounded_rows(limits, work)
    prev = torch.full_like(scale, math.nan)       # the previous iteration's move, per query
    free = None               # (B,) no waypoint on a bound then, per query; None: every one
    for it in range(settings.max_iter):
        bounds = _Bounds(on, None, None, stuck)
        if any_rows(bounds.rows):
            bounds.side0, bounds.released = limits.side(work), torch.zeros_like(stuck)
        if on is None and limits is not None:
            # every waypoint strictly inside: the box steps are known to have left the pull
            # and the spread as they are when the err_M step's test (which sees the
            # waypoints after both) passes; else the iteration runs again with each tested
            before = work.clone()
            moved, inside = _moves(field, limits, work, goal, settings, bounds, release, True)
            if not inside:
                work = before
                moved, inside = _moves(field, limits, work, goal, settings, bounds, release)
        else:
            moved, inside = _moves(field, limits, work, goal, settings, bounds, release,
                                   start_clear=start_clear)
        if any_rows(bounds.rows):
            back = (limits.side(work) == bounds.side0) & (bounds.side0 != 0)
            stuck = (stuck | bounds.released) & back
        on = None if start_clear and inside else _bounded_rows(limits, work)
        done, free = _converged(moved, prev, tol_w, free, bounds.rows, on)
        prev = moved
        finished = int(done.sum())
        if finished == b:                # every query converged at once: the paths are work
            return work, torch.ones_like(converged), torch.full_like(iterations, it + 1)
        if finished:                     # converged queries leave the batch, with their paths
            rows = batch.idx[done]
            path[rows], iterations[rows], converged[rows] = work[done], it + 1, True
            work, goal, tol_w, stuck, on, prev, free = batch.leave(
                done, work, goal, tol_w, stuck, on, prev, free)
            if batch.empty:
                break
    if settings.max_iter and not batch.empty:    # max_iter: the rest keep their last paths
        path[batch.idx], iterations[batch.idx] = work, settings.max_iter
    return path, converged, iterations


__all__ = ["DEFAULT_TOL", "ProjectionSettings", "newton_pull", "project_paths"]
