"""Commands within the joint limits: the part of :class:`~torchmanifold.ManifoldController`
that makes its command a box step (:func:`torchmanifold.manifold.limits.box_step`) and flags
the trials at a limit, and that skips the check, from host bounds alone, while the plans lie
well inside the limits."""
from __future__ import annotations

import math

import torch

from ..manifold.limits import SOLVER_ATOL, box_step, limit_side
from ..planning.batch import branches_on_data


class CommandLimits:
    """Joint-limit handling of the controller's commands (a base of ManifoldController; uses
    its ``lower``, ``upper``, ``settings``, ``scale``, ``at_limit``)."""

    _limits_cast = None
    _plan_inside = False
    _plan_room = (0.0, math.inf)     # (room inside the limits, top reference speed)

    def _plan_bounds(self, traj) -> None:
        """Whether the plans lie well inside the limits (then so does every reference state, a
        point on a segment between two waypoints: the step's limit check skips it), and by how
        much (on the host): the room between the waypoints and (lower + atol, upper − atol),
        and the top speed of the references (the segments' dq/dσ times dσ/dt <= 1.875 /
        duration), which bound how far a step's state and its next one can be from them."""
        self._plan_inside, self._plan_room = False, (0.0, math.inf)
        if self.lower is not None and branches_on_data(traj.path) and traj.path.numel():
            lower, upper, _, _ = self._limits_for(traj.path)
            span = upper - lower
            margin = 4.0 * SOLVER_ATOL[traj.path.dtype] + 1e-4 * torch.where(
                torch.isfinite(span), span, torch.zeros_like(span))
            path = traj.path
            self._plan_inside = bool(((path > lower + margin) & (path < upper - margin)).all())
            if self._plan_inside:
                atol = SOLVER_ATOL[path.dtype]
                room = torch.minimum(path - lower, upper - path).amin() - atol
                slope = traj._table()[1][..., path.shape[-1]:]
                speed = slope.norm(dim=-1).amax(-1) * (1.875 / traj.duration)
                self._plan_room = (float(room), float(speed.amax()))

    def _inside_by_bounds(self, worst: float, dt: float) -> bool:
        """Whether this step's state and its next one lie strictly inside (lower + atol,
        upper − atol), from host bounds alone (then the box step leaves the command as it is):
        both lie within ||e|| + dt ||u|| of a reference state, with ||e|| <= worst and ||u|| <=
        feedforward·(top reference speed) + (k_T + K_M) worst, and every reference state lies
        at least the plan's room inside. Half of the room is kept for rounding."""
        room, speed = self._plan_room
        s = self.settings
        cap = 1.0 / dt
        k_m = min(cap, s.normal_gain * (1.0 + 1.001 * worst / self.scale))
        reach = worst + dt * (abs(s.feedforward) * speed + (min(s.tangent_gain, cap) + k_m)
                              * worst)
        return reach <= 0.5 * room

    def _within_limits(self, q: torch.Tensor, ref: torch.Tensor, u: torch.Tensor,
                       dt: float | None) -> torch.Tensor:
        """The command as a box step (with dt), and the trials at a limit flagged."""
        lower, upper, inside_lo, inside_hi = self._limits_for(q)
        atol = SOLVER_ATOL[q.dtype]
        new = q if dt is None else torch.add(q, u, alpha=dt)
        if branches_on_data(q):          # the usual step, well inside the box: nothing to do
            # strictly inside (lower + atol, upper − atol) is within the closed box of the next
            # floats inward; the reference is within it when the whole plan is (_set_plan)
            x = torch.stack([q] + ([] if self._plan_inside else [ref]) + ([] if dt is None
                                                                           else [new]))
            if torch.equal(x.clamp(inside_lo, inside_hi), x):
                return u
        new = q if dt is None else q + dt * u
        at = (limit_side(q, lower, upper, atol) != 0).any(-1) | \
            (limit_side(ref, lower, upper, atol) != 0).any(-1)
        if dt is not None:
            moved, _ = box_step(q, dt * u, lower, upper, atol)
            limited = (moved != new).any(-1)     # box_step leaves a free step bit for bit
            u = torch.where(limited[:, None], (moved - q) / dt, u)
            at = at | limited
        self.at_limit = self.at_limit | at
        return u

    def _limits_for(self, q: torch.Tensor):
        """(lower, upper, and the closed box of the floats strictly inside (lower + atol,
        upper − atol)) in q's dtype and device, cast once."""
        cached = self._limits_cast
        if cached is None or cached[0].dtype != q.dtype or cached[0].device != q.device:
            lower, upper = self.lower.to(q), self.upper.to(q)
            atol = SOLVER_ATOL[q.dtype]
            inf = torch.full_like(lower, math.inf)
            cached = self._limits_cast = (lower, upper, torch.nextafter(lower + atol, inf),
                                          torch.nextafter(upper - atol, -inf))
        return cached


__all__ = ["CommandLimits"]
