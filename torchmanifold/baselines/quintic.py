"""The naive baseline of Table I: quintic polynomial interpolation in joint space (Craig 1989).

Each joint follows q(t) = a₀ + a₁t + a₂t² + a₃t³ + a₄t⁴ + a₅t⁵ on [0, T] with the six boundary
conditions q, q̇, q̈ at both ends (Craig, *Introduction to Robotics*, §7.3). With zero velocities
and accelerations at both ends this is q₀ + (q_f − q₀)(10τ³ − 15τ⁴ + 6τ⁵), τ = t/T: the straight
line in joint space with a minimum-jerk timing law. It knows nothing of the task cost.

:class:`QuinticController` tracks such a plan with a uniform proportional gain and, when the
tracking error jumps (a perturbation), replans a quintic from the current state to the goal over
the time that is left — the "naive planner" the paper compares against. It has the same
``reset``/``step`` interface as :class:`torchmanifold.control.ManifoldController`, so
:func:`torchmanifold.control.rollout` runs either.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .._checks import check_states


@dataclass
class QuinticTrajectory:
    """Per-joint quintic polynomials, one per trial.

    Attributes:
        coefficients: (B, 6, D) a₀ … a₅ in seconds (q(t) = Σ a_k t^k).
        duration: (B,) T, seconds; the trajectory is held at its end points outside [0, T].
    """

    coefficients: torch.Tensor
    duration: torch.Tensor

    @property
    def start(self) -> torch.Tensor:
        """(B, D) q(0)."""
        return self.coefficients[:, 0]

    @property
    def path(self) -> torch.Tensor:
        """(B, 2, D) the end points (the path in joint space is a straight line for zero
        boundary velocities and accelerations)."""
        end, _, _ = self.evaluate(self.duration)
        return torch.stack([self.start, end[:, 0]], 1)

    def evaluate(self, t) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Positions, velocities and accelerations at time t.

        Args:
            t: a scalar, (B,) or (B, S) times in seconds; clamped to [0, T] (velocity and
                acceleration are zero outside).

        Returns:
            ((B, S, D) positions, (B, S, D) velocities, (B, S, D) accelerations).
        """
        a = self.coefficients
        t = torch.as_tensor(t, dtype=a.dtype, device=a.device)
        if t.dim() == 0:
            t = t.expand(a.shape[0])
        if t.dim() == 1:
            t = t[:, None]
        if t.dim() != 2 or t.shape[0] != a.shape[0]:
            raise ValueError(f"t: expected a scalar, (B,) or (B, S) times with B = {a.shape[0]}, "
                             f"got shape {tuple(t.shape)}")
        dur = self.duration[:, None]
        inside = ((t > 0) & (t < dur)).to(a.dtype)[..., None]
        tc = torch.minimum(t.clamp_min(0.0), dur)[..., None]                  # (B, S, 1)
        powers = torch.cat([torch.ones_like(tc), tc, tc ** 2, tc ** 3, tc ** 4, tc ** 5], -1)
        k = torch.arange(6, dtype=a.dtype, device=a.device)
        pos = powers @ a                                                       # (B, S, D)
        vel = (powers[..., :5] * k[1:]) @ a[:, 1:]
        acc = (powers[..., :4] * (k[2:] * k[1:5])) @ a[:, 2:]
        return pos, vel * inside, acc * inside

    def at(self, t) -> tuple[torch.Tensor, torch.Tensor]:
        """Reference state and velocity at time t, like :meth:`Trajectory.at`:
        ((B, S, D), (B, S, D))."""
        pos, vel, _ = self.evaluate(t)
        return pos, vel


def quintic(start, goal, duration, *, start_velocity=None, goal_velocity=None,
            start_acceleration=None, goal_acceleration=None) -> QuinticTrajectory:
    """Quintic interpolation from start to goal in joint space (Craig 1989, Eq. 7.19).

    Args:
        start: (B, D) initial states; goal: (B, D) final states (same dtype and device).
        duration: T in seconds, a positive scalar or (B,).
        start_velocity, goal_velocity, start_acceleration, goal_acceleration: optional (B, D)
            boundary derivatives; zero when omitted (the naive planner of Table I).

    Returns:
        QuinticTrajectory: (B, 6, D) coefficients, in ``start``'s dtype, on its
        device: at t = 0 and t = duration it takes the given states, velocities and
        accelerations exactly (up to rounding).

    Raises:
        ValueError: naming the argument: states not finite float32/float64 (B, D), a ``goal``
            of another shape, dtype or device than ``start``, a boundary derivative not (B, D),
            or a ``duration`` not positive and finite (scalar or (B,)).
    """
    q0 = check_states("start", start)
    qf = check_states("goal", goal, like=q0)
    b, dim = q0.shape
    dur = torch.as_tensor(duration, dtype=q0.dtype, device=q0.device)
    if dur.dim() == 0:
        dur = dur.expand(b)
    if dur.shape != (b,) or not bool(torch.isfinite(dur).all()) or not bool((dur > 0).all()):
        raise ValueError(f"duration: expected a positive scalar or ({b},) positive seconds")
    bounds = {}
    for name, v in (("start_velocity", start_velocity), ("goal_velocity", goal_velocity),
                    ("start_acceleration", start_acceleration),
                    ("goal_acceleration", goal_acceleration)):
        if v is None:
            bounds[name] = torch.zeros_like(q0)
        else:
            v = check_states(name, v, dim)
            if v.shape[0] != b:
                raise ValueError(f"{name}: expected {b} rows like start, got {v.shape[0]}")
            bounds[name] = v.to(q0)
    v0, vf = bounds["start_velocity"], bounds["goal_velocity"]
    a0, af = bounds["start_acceleration"], bounds["goal_acceleration"]
    T = dur[:, None]
    dq = qf - q0
    c3 = (20 * dq - (8 * vf + 12 * v0) * T - (3 * a0 - af) * T ** 2) / (2 * T ** 3)
    c4 = (-30 * dq + (14 * vf + 16 * v0) * T + (3 * a0 - 2 * af) * T ** 2) / (2 * T ** 4)
    c5 = (12 * dq - 6 * (vf + v0) * T - (a0 - af) * T ** 2) / (2 * T ** 5)
    coeffs = torch.stack([q0, v0, a0 / 2, c3, c4, c5], 1)
    return QuinticTrajectory(coeffs, dur.clone())


# ---------------------------------------------------------------------------- controller
@dataclass(frozen=True)
class QuinticSettings:
    """Settings of :class:`QuinticController`.

    Attributes:
        duration: seconds from start to goal of the plan made at :meth:`reset`.
        gain: proportional feedback gain on the tracking error, 1/s (the same in every direction).
        replan_error: a tracking error ||q_ref − q|| above this (rad) counts as a perturbation:
            a new quintic is planned from the current state to the goal.
        min_duration: fraction of ``duration``: the shortest replanned motion (when little or no
            time is left).
        max_speed: optional limit on ||u|| (rad/s); None: none.

    Raises:
        ValueError: naming the field: ``duration``, ``replan_error`` or ``min_duration`` not
            positive, ``gain`` negative, ``max_speed`` not positive (or None).
    """

    duration: float = 1.0
    gain: float = 20.0
    replan_error: float = 0.1
    min_duration: float = 0.1
    max_speed: float | None = None

    def __post_init__(self):
        for name in ("duration", "replan_error", "min_duration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        if not (isinstance(self.gain, (int, float)) and math.isfinite(self.gain) and self.gain >= 0):
            raise ValueError(f"gain: expected a non-negative number, got {self.gain!r}")
        if self.max_speed is not None and not self.max_speed > 0:
            raise ValueError(f"max_speed: expected a positive number or None, got {self.max_speed!r}")


class QuinticController:
    """The naive planner: quintic interpolation to the goal, replanned after a perturbation.

    ``reset(start, goal)`` plans; ``step(q, t, dt)`` returns the joint velocity
    u = q̇_ref(t) + k (q_ref(t) − q) for all B trials, replanning trials whose tracking error
    exceeds ``replan_error`` (from the current state, zero boundary velocity, over the time left
    until the motion's end, at least ``min_duration``).

    Args:
        settings: :class:`QuinticSettings`; keyword overrides replace fields.
        dim: optional D the states must have.

    ``reset`` raises ``ValueError`` for states that are not finite float32/float64 (B, D) (of
    ``dim`` columns, when given) or a goal unlike the start; ``step`` raises ``RuntimeError``
    before a ``reset`` and ``ValueError`` for another number of states, and returns (B, D)
    joint velocities in the states' dtype.

    Raises:
        TypeError: an override that is no field of :class:`QuinticSettings`.
    """

    name = "naive"

    def __init__(self, settings: QuinticSettings | None = None, *, dim: int | None = None,
                 **overrides):
        from dataclasses import replace
        self.settings = replace(settings or QuinticSettings(), **overrides)
        self.dim = dim
        self.plan: QuinticTrajectory | None = None

    def reset(self, start, goal, t: float = 0.0) -> None:
        """Plan from start to goal. start, goal: (B, D); t: the time the motion starts."""
        start = check_states("start", start, self.dim)
        goal = check_states("goal", goal, start.shape[1])
        if goal.shape[0] != start.shape[0] or goal.dtype != start.dtype:
            raise ValueError(f"goal: expected {start.shape[0]} states of dtype {start.dtype} like "
                             f"start, got {tuple(goal.shape)} {goal.dtype}")
        s = self.settings
        self.goal = goal.clone()
        self.start_time = float(t)
        self.end_time = float(t) + s.duration
        b = start.shape[0]
        self.plan = quintic(start, goal, s.duration)
        self.initial_path = self.plan.path.clone()
        self.t0 = torch.full((b,), float(t), dtype=start.dtype, device=start.device)
        self.replans = torch.zeros(b, dtype=torch.long, device=start.device)
        self.event_time = torch.full((b,), math.nan, dtype=start.dtype, device=start.device)
        self.event_state = torch.full_like(start, math.nan)
        self.replanned_path = torch.full_like(self.initial_path, math.nan)

    def reference(self, t) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, D) reference states and velocities at time t."""
        ref, vel = self.plan.at(float(t) - self.t0)
        return ref[:, 0], vel[:, 0]

    def step(self, q, t: float, dt: float | None = None) -> torch.Tensor:
        """Joint velocities for all trials. q: (B, D) current states; t: seconds; dt: the
        integration step, when known (the feedback gain is capped at 1/dt). Returns (B, D)."""
        if self.plan is None:
            raise RuntimeError("step: call reset(start, goal) first")
        q = check_states("q", q, self.goal.shape[1])
        if q.shape[0] != self.goal.shape[0]:
            raise ValueError(f"q: expected {self.goal.shape[0]} states, got {q.shape[0]}")
        s = self.settings
        ref, vel = self.reference(t)
        err = ref - q
        trig = err.norm(dim=-1) > s.replan_error
        if bool(trig.any()):
            idx = trig.nonzero().squeeze(-1)
            dur = max(self.end_time - float(t), s.min_duration * s.duration)
            new = quintic(q[idx], self.goal[idx], dur)
            coeffs = self.plan.coefficients.clone()
            coeffs[idx] = new.coefficients
            duration = self.plan.duration.clone()
            duration[idx] = new.duration
            self.plan = QuinticTrajectory(coeffs, duration)
            self.t0 = self.t0.clone()
            self.t0[idx] = float(t)
            self.replans[idx] += 1
            self.event_time[idx] = float(t)
            self.event_state[idx] = q[idx]
            self.replanned_path[idx] = new.path
            ref, vel = self.reference(t)
            err = ref - q
        k = s.gain if dt is None else min(s.gain, 1.0 / dt)
        u = vel + k * err
        if s.max_speed is not None:
            speed = u.norm(dim=-1, keepdim=True)
            u = u * (s.max_speed / speed.clamp_min(s.max_speed))
        return u


__all__ = ["QuinticController", "QuinticSettings", "QuinticTrajectory", "quintic"]
