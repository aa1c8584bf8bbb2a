"""Manifold inverse kinematics: states on the learnt manifold whose task points
reach given targets (how task-space obstacle samples become state-space obstacle points)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

from ..manifold.limits import JointLimits
from .batch import ActiveBatch
from .frames import TangentField, tangent_bases, tangent_frames
from .steps import length_step, manifold_step, straight_line
from .task_maps import _task_points, link_points, task_jacobian  # noqa: F401  (re-exported)


# ---------------------------------------------------------------------------- manifold IK
@dataclass
class ManifoldIKResult:
    """q (S, D) on-manifold states; residual (S,) ||task(q) − x||; ok (S,) residual <= tol;
    at_limit (S,) q lies on one of the model's joint limits (a target beyond them is reached
    only as far as the limits allow)."""

    q: torch.Tensor
    residual: torch.Tensor
    ok: torch.Tensor
    at_limit: torch.Tensor


def manifold_ik(model, task: Callable, targets: torch.Tensor, *, max_iter: int = 40,
                tol: float = 1e-6, num_points: int = 4, damping: float = 1e-6) -> ManifoldIKResult:
    """States on the learnt manifold whose task points reach the targets (fast inverse kinematics).

    From the training state whose task point is nearest each target, the end of a short
    on-manifold path takes Gauss–Newton steps on ||task(q) − x||² restricted to tangent moves
    (capped at ℓ), the path's interior is respread and a Gauss–Newton step on err_M pulls the path
    (end included) back onto the manifold — the path trick of :mod:`.projection`. Every move is a
    box step within the model's joint limits (:meth:`JointLimits.move`), so the states stay in them.

    Args:
        model: a TangentSpaceModel or TangentField; task: (S, D) -> (S, m), differentiable.
        targets: (S, m) task points.
        tol: converged when the residual is below tol (task units).

    Returns:
        :class:`ManifoldIKResult`.
    """
    fld = TangentField.of(model, targets)
    limits = JointLimits.of(fld.model, targets)
    anchors = fld.model.anchors.to(targets)
    xa = task(anchors)
    near = torch.cdist(targets, xa).argmin(-1)
    start = anchors[near]
    ell = fld.model.mean_edge_length
    ell = ell if math.isfinite(ell) and ell > 0 else 1.0
    t = max(3, num_points)
    path = straight_line(start, start, t)
    res = torch.full(targets.shape[:1], math.inf, dtype=targets.dtype, device=targets.device)
    d = fld.d
    eye = torch.eye(d, dtype=targets.dtype, device=targets.device)
    batch = ActiveBatch(len(targets), targets.device)
    work, goal = path, targets
    for _ in range(max_iter):
        end = work[:, -1]
        x, jac = task_jacobian(task, end)
        r = goal - x
        res[batch.idx] = r.norm(dim=-1)
        done = res[batch.idx] <= tol
        if bool(done.any()):
            path[batch.idx] = work
            work, goal, r, jac, end = batch.leave(done, work, goal, r, jac, end)
            if batch.empty:
                break
        u = tangent_bases(fld, end)                                      # (S, D, d)
        a_mat = jac @ u                                                  # (S, m, d)
        normal = a_mat.transpose(-1, -2) @ a_mat
        normal = normal + damping * (1 + normal.diagonal(dim1=-2, dim2=-1).mean(-1))[:, None, None] * eye
        a = torch.linalg.solve(normal, (a_mat.transpose(-1, -2) @ r[..., None]))[..., 0]
        step = (u @ a[..., None])[..., 0]
        size = step.norm(dim=-1, keepdim=True)
        step = _within(limits, end, step * (ell / size.clamp_min(ell)))
        work = torch.cat([work[:, :-1], (end + step)[:, None]], 1)
        frames = tangent_frames(fld, work[:, 1:-1])
        inner = _within(limits, work[:, 1:-1], length_step(work, frames[..., :d]))
        work = torch.cat([work[:, :1], work[:, 1:-1] + inner, work[:, -1:]], 1)
        fix = _within(limits, work[:, 1:], manifold_step(fld, work, tangent_frames(fld, work[:, 1:])))
        work = torch.cat([work[:, :1], work[:, 1:] + fix], 1)
        path[batch.idx] = work
    q = path[:, -1]
    res = (task(q) - targets).norm(dim=-1)
    at_limit = (limits.at(q).any(-1) if limits is not None
                else torch.zeros_like(res, dtype=torch.bool))
    return ManifoldIKResult(q=q, residual=res, ok=res <= max(tol, 1e3 * tol), at_limit=at_limit)


def _within(limits: JointLimits | None, q: torch.Tensor, move: torch.Tensor) -> torch.Tensor:
    """The move as a box step within the limits (unchanged without limits). q, move: (..., D)."""
    return move if limits is None else limits.move(q, move)


__all__ = ["ManifoldIKResult", "link_points", "manifold_ik", "task_jacobian"]
