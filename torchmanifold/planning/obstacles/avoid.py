"""Algorithm 2 (§IV-B, Figs. 3–4): paths bent around obstacles by the paper's spring system,
per iteration and for all queries at once.

1. **forces** on every interior waypoint q_i: springs to its two neighbours, |f| = L − ||q_j − q_i||
   (repulsive below the rest length L, attractive above it), averaged; and the obstacle term of
   :mod:`.clearance` (points: averaged over the obstacle points o_k within βr of q_i,
   |f| = βr − ||q_i − o_k||, away from o_k; fk: the tangent Gauss–Newton move that brings the
   violation Σ_p max(0, β margin − sd_p(q)) to zero, capped at ℓ);
2. the mean force is **projected onto the tangent space**, H Hᵀ f̄ (orthonormal bases), and the
   waypoint moves by γ times it (with ``sideways``, only the obstacle term's part across the
   path, all on the query's main side with ``one_side``);
3. **curvature smoothing** (§IV-B2): C^i = (q_{i+1} − 2q_i + q_{i−1}) / s², its mean C̄ over the
   path; each waypoint moves by w s²/2 (C^i − C̄) projected onto the tangent space — the descent
   direction of ½Σ||C^i − C̄||² (a discrete Laplacian smoothing towards uniform curvature);
4. a Gauss–Newton step on err_M (:func:`~torchmanifold.planning.steps.bounded_manifold_step`)
   keeps the waypoints on the learnt manifold; the endpoints never move.

A query stops when the whole path is clear (the paper's 𝒪 = ∅) or when no waypoint moves by
more than tol × the mean segment length.
"""
from __future__ import annotations

import torch

from ..._ops import row_dot
from ..batch import ActiveBatch
from ..frames import TangentField, tangent_frames
from ..steps import bounded_manifold_step
from .clearance import is_clear
from .settings import ObstacleSettings


def _spring_force(path: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
    """The mean spring force on each interior waypoint from its two neighbours.

    Args:
        path: (b, T, D); rest: (b,) rest lengths L.

    Returns:
        (b, T−2, D): ½[(s_i − L) u_i − (s_{i−1} − L) u_{i−1}], u_i the unit segment i → i+1.
    """
    delta = path[:, 1:] - path[:, :-1]
    s = row_dot(delta, delta).sqrt()
    unit = delta / s.clamp_min(torch.finfo(path.dtype).tiny)[..., None]
    f = (s - rest[:, None])[..., None] * unit                           # (b, T−1, D)
    return 0.5 * (f[:, 1:] - f[:, :-1])


def _curvature_move(path: torch.Tensor) -> torch.Tensor:
    """s²/2 (C^i − C̄) of §IV-B2 for the interior waypoints: (b, T, D) -> (b, T−2, D)."""
    lap = path[:, 2:] - 2.0 * path[:, 1:-1] + path[:, :-2]               # s² C^i
    return 0.5 * (lap - lap.mean(1, keepdim=True))


def finite_moves(move: torch.Tensor) -> torch.Tensor:
    """(…, D) moves with the non-finite ones set to 0: a guard, so that a waypoint whose step
    is not finite skips it instead of poisoning the path (the err_M step along a face of several
    held joints, which once gave NaN, now drops the tangent columns that became dependent,
    ``steps.py``; tests/planning/test_steps_faces.py)."""
    return torch.where(torch.isfinite(move).all(-1, keepdim=True), move, torch.zeros_like(move))


def _project(bases: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """U Uᵀ v: (…, D, d), (…, D) -> (…, D)."""
    return (bases @ (bases.transpose(-1, -2) @ v[..., None]))[..., 0]


def _default_side(bases: torch.Tensor, along: torch.Tensor) -> torch.Tensor:
    """A deterministic sideways direction for an obstacle that lies exactly on a path (no push
    has a sideways part): the first tangent basis vector not along the path, made
    perpendicular to it, its sign aligned with the middle waypoint's. (b, n, D, d), (b, n, D)
    -> (b, n, D) unit vectors."""
    tiny = torch.finfo(bases.dtype).tiny
    best = None
    for k in range(bases.shape[-1]):
        e = bases[..., k]
        e = e - row_dot(e, along)[..., None] * along
        if best is None:
            best = e
        else:
            best = torch.where((row_dot(best, best) < 1e-6)[..., None], e, best)
    best = best / row_dot(best, best).sqrt().clamp_min(tiny)[..., None]
    ref = best[:, best.shape[1] // 2:best.shape[1] // 2 + 1]
    return torch.where((row_dot(best, ref.expand_as(best)) < 0)[..., None], -best, best)


def _sideways(push: torch.Tensor, bases: torch.Tensor, work: torch.Tensor,
              one_side: bool) -> torch.Tensor:
    """The obstacle pushes (b, n, D) without their share along the path (its part along the
    path only bunches the waypoints up on either side of an obstacle, against the springs);
    with ``one_side`` the pushes that point against the sum of a query's pushes are flipped,
    so that the whole path goes round the obstacle on one side."""
    along = _project(bases, work[:, 2:] - work[:, :-2])
    along = along / row_dot(along, along).sqrt().clamp_min(torch.finfo(work.dtype).tiny)[..., None]
    raw = push
    push = push - row_dot(push, along)[..., None] * along
    if not one_side:
        return push
    side = push.sum(1, keepdim=True)                                    # (b, 1, D)
    size = row_dot(raw, raw).sqrt()                                      # (b, n)
    weak = row_dot(side, side)[:, 0].sqrt() <= 1e-6 * size.sum(1)
    if bool((weak & (size.sum(1) > 0)).any()):   # an obstacle dead on the path
        push = torch.where(weak[:, None, None], _default_side(bases, along) * size[..., None],
                           push)
        side = push.sum(1, keepdim=True)
    flip = row_dot(push, side.expand_as(push)) < 0
    return torch.where(flip[..., None], -push, push)


def retract(field: TangentField, work: torch.Tensor, steps: int, limits=None
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """``steps`` err_M steps of the interior waypoints onto the learnt manifold (box steps
    within the limits; a non-finite step is skipped). (b, T, D) -> ((b, T, D), (b, T−2, D)
    the total move)."""
    total = torch.zeros_like(work[:, 1:-1])
    for _ in range(steps):
        fix = finite_moves(bounded_manifold_step(field, limits, work,
                                                 tangent_frames(field, work[:, 1:-1])))
        if limits is not None:
            fix = limits.move(work[:, 1:-1], fix)
        work = torch.cat([work[:, :1], work[:, 1:-1] + fix, work[:, -1:]], 1)
        total = total + fix
    return work, total


def _spring_step(field: TangentField, work: torch.Tensor, idx: torch.Tensor, term,
                 cap: torch.Tensor, settings: ObstacleSettings, limits
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One iteration of Algorithm 2 for the queries idx: ((b, T, D) moved paths, (b, T−2, D)
    the total move, (b,) the mean segment length before it)."""
    inner = work[:, 1:-1]
    delta = work[:, 1:] - work[:, :-1]
    spacing = row_dot(delta, delta).sqrt().mean(-1)                 # (b,)
    bases = tangent_frames(field, inner)[..., :field.d]
    rest = spacing if settings.rest_length is None else \
        torch.full_like(spacing, settings.rest_length)
    push = _project(bases, term.force(inner, idx, bases, cap))
    if settings.sideways:
        push = _sideways(push, bases, work, settings.one_side)
    move = settings.step * (push + _project(bases, _spring_force(work, rest)))
    if settings.smoothing > 0:
        moved_path = torch.cat([work[:, :1], inner + move, work[:, -1:]], 1)
        move = move + settings.smoothing * _project(bases, _curvature_move(moved_path))
    if limits is not None:
        move = limits.move(inner, move)
    work = torch.cat([work[:, :1], inner + move, work[:, -1:]], 1)
    work, fix = retract(field, work, settings.retraction_steps, limits)
    return work, move + fix, spacing


def avoid(field: TangentField, path: torch.Tensor, term, cap: torch.Tensor,
          settings: ObstacleSettings, limits=None, inside: torch.Tensor | None = None):
    """Algorithm 2 from initial paths; endpoints stay fixed; batched over queries.

    Args:
        field: the model's tangent field; path: (B, T, D) initial (unconstrained) paths, T >= 3.
        term: the obstacle term (:mod:`.clearance`); cap: (B,) the cap of fk mode's moves.
        limits: optional :class:`~torchmanifold.manifold.limits.JointLimits` (the path inside
            them): the force and smoothing moves are box steps, and the err_M step holds the
            coordinates on a bound (:func:`~torchmanifold.planning.steps.face_frames`), so no
            waypoint leaves them.
        inside: optional (B,) bool, the query's start or goal lies in an obstacle: it stops
            once the path between its second and last-but-one waypoints is clear.

    Returns:
        ((B, T, D) paths, (B,) bool clear (the continuous path, :func:`.clearance.is_clear`;
        in fk mode with the smoothing after it, the waypoints' poses), (B,) bool converged
        (stopped by tol), (B,) iterations).
    """
    b = path.shape[0]
    path = path.clone()
    dev = path.device
    iterations = torch.zeros(b, dtype=torch.long, device=dev)
    stopped = torch.zeros(b, dtype=torch.bool, device=dev)
    clear = torch.zeros(b, dtype=torch.bool, device=dev)
    batch = ActiveBatch(b, dev)
    work = path
    poses = settings.smooth_iter == 0
    for it in range(settings.max_iter + 1):
        now_clear = is_clear(term, work, batch.idx, poses=poses)
        if inside is not None and work.shape[1] > 3 and bool(inside[batch.idx].any()):
            core = is_clear(term, work[:, 1:-1], batch.idx, poses=poses)
            now_clear = torch.where(inside[batch.idx], core, now_clear)
        clear[batch.idx] = now_clear
        if it == settings.max_iter or bool(now_clear.all()):
            break
        if bool(now_clear.any()):        # clear queries leave the batch (the paper's 𝒪 = ∅)
            (work,) = batch.leave(now_clear, work)
        work, total, spacing = _spring_step(field, work, batch.idx, term, cap[batch.idx],
                                            settings, limits)
        iterations[batch.idx] += 1
        path[batch.idx] = work
        small = row_dot(total, total).amax(-1).sqrt() <= settings.tol * spacing
        if bool(small.any()):
            stopped[batch.idx[small]] = True
            (work,) = batch.leave(small, work)
            if batch.empty:
                break
    return path, clear, stopped, iterations


__all__ = ["avoid", "finite_moves", "retract"]
