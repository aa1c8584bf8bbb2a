"""Batched closed-loop rollouts in joint space with an optional perturbation (§V-C, §VI-A2).

The robot is kinematic: q̇ = u, integrated by explicit Euler steps of fixed length dt, for B
trials at once (the loop is over time steps only). A controller is anything with
``reset(start, goal, t)``, ``step(q, t, dt) -> (B, D) velocities`` and ``settings.duration``:
:class:`~torchmanifold.control.ManifoldController` or the naive
:class:`~torchmanifold.baselines.QuinticController`.

**Perturbation.** At t_p = ``time`` × duration a push moves every trial's state by an offset δ
(B, D) of norm ``size`` in a random direction (seeded), or by given ``offsets``. It lasts
``push`` × duration (0: an instantaneous jump); while it acts the controller is overridden
(q̇ = δ / push time; the robot is being shoved) and afterwards the controller reacts.

**Joint limits.** A perturbation that would push a state past its joint limits is *rejected*,
not clipped: random directions are drawn by rejection so that the *planned* state at t_p plus δ
stays inside the limits by ``limit_margin``, and if an executed state plus δ would still leave
them, :func:`rollout` raises a ``ValueError`` naming ``perturbation``. Clipping would change the
perturbation's size and direction per trial without saying so, so that two methods compared on
"the same" perturbations would not get the same ones, and a state pressed against a hard stop is
not the kinematic model integrated here.

**Joint stops.** The integration never leaves the limits: a step q + dt·u that would cross a
limit stops at it (a hard joint stop, :func:`torchmanifold.manifold.limits.box_step`), and the
trial is flagged (``clamped``); ``at_limit`` flags the trials with some state on a limit. A
:class:`~torchmanifold.control.ManifoldController` keeps its own commands within the limits, so
its trials are never clamped.

**Obstacles.** With a controller that plans around obstacles (``controller.has_obstacles``, e.g.
a :class:`~torchmanifold.control.ManifoldController` given ``obstacles=``, moving or not), the
robot's clearance from the obstacles of each time — every link for a skill's robot in fk mode —
is recorded at every executed state (``clearance`` (B, S), ``min_clearance`` (B,)), beside the
clearance asked for (``required_clearance``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from .._checks import FLOAT_DTYPES, check_finite, check_states
from ..manifold.limits import SOLVER_ATOL, box_step, limit_side


@dataclass(frozen=True, eq=False)
class Perturbation:
    """A push during the motion.

    Attributes:
        size: ||δ|| of each trial's offset (rad), > 0.
        time: when it starts, as a fraction of the controller's duration (the paper: 0.25).
        push: how long it acts, as a fraction of the duration (0: a jump).
        seed: seed of the random directions.
        offsets: optional (B, D) offsets to use instead of random ones (size is then ignored).
        limit_margin: random offsets keep the planned state this far (rad) inside the limits.
        max_tries: random directions tried per trial before giving up.

    Raises:
        ValueError: naming the field: ``size`` not positive (without ``offsets``), ``time``
            outside [0, 1), ``push`` outside [0, 1 − time), ``limit_margin`` < 0, ``offsets``
            not a finite float32/float64 (B, D) tensor.
    """

    size: float = 0.5
    time: float = 0.25
    push: float = 0.0
    seed: int = 0
    offsets: torch.Tensor | None = None
    limit_margin: float = 0.05
    max_tries: int = 1000

    def __post_init__(self):
        if self.offsets is None and not (math.isfinite(self.size) and self.size > 0):
            raise ValueError(f"size: expected a positive number, got {self.size!r}")
        if not 0 <= self.time < 1:
            raise ValueError(f"time: expected a fraction 0 <= time < 1, got {self.time!r}")
        if not 0 <= self.push < 1 - self.time:
            raise ValueError(f"push: expected 0 <= push < 1 - time, got {self.push!r}")
        if not self.limit_margin >= 0:
            raise ValueError(f"limit_margin: expected >= 0, got {self.limit_margin!r}")
        if self.offsets is not None:
            if not isinstance(self.offsets, torch.Tensor) or self.offsets.dtype not in FLOAT_DTYPES \
                    or self.offsets.dim() != 2:
                raise ValueError("offsets: expected a (B, D) float32 or float64 tensor")
            check_finite("offsets", self.offsets)


@dataclass(frozen=True)
class RolloutSettings:
    """Settings of :func:`rollout`.

    Attributes:
        dt: integration step, seconds.
        settle: extra time after the controller's duration, as a fraction of it.
        goal_tol: a trial has reached its goal when ||q(end) − goal|| <= goal_tol (rad).

    Raises:
        ValueError: naming the field: ``dt`` or ``goal_tol`` not positive, ``settle`` < 0.
    """

    dt: float = 0.002
    settle: float = 0.0
    goal_tol: float = 1e-2

    def __post_init__(self):
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt: expected a positive number of seconds, got {self.dt!r}")
        if not self.settle >= 0:
            raise ValueError(f"settle: expected >= 0, got {self.settle!r}")
        if not self.goal_tol > 0:
            raise ValueError(f"goal_tol: expected > 0, got {self.goal_tol!r}")


@dataclass
class RolloutResult:
    """Executed motions of B trials.

    Attributes:
        times: (S,) seconds of the recorded states.
        states: (B, S, D) executed states; states[:, 0] is the start.
        controls: (B, S, D) commanded velocities (zero during a push and at the last sample).
        goal: (B, D).
        final_error: (B,) ||states[:, -1] − goal||; reached: (B,) bool, <= goal_tol.
        offsets: (B, D) the perturbation offsets (zeros when unperturbed).
        pushed: (B, D) the states at the end of the push (NaN when unperturbed).
        perturbed_index: index into times of the push's start (-1 when unperturbed);
            released_index: index of its end.
        method: the controller's name.
        at_limit: (B,) bool, some executed state lies on a joint limit.
        clamped: (B,) bool, some integration step was stopped at a limit (the controller
            commanded past it).
        clearance: (B, S) the robot's clearance from the obstacles at each recorded state and
            its time (None without obstacles); min_clearance: (B,) its minimum;
            required_clearance: the clearance the controller was asked to keep (a number).
    """

    times: torch.Tensor
    states: torch.Tensor
    controls: torch.Tensor
    goal: torch.Tensor
    final_error: torch.Tensor
    reached: torch.Tensor
    offsets: torch.Tensor
    pushed: torch.Tensor
    perturbed_index: int = -1
    released_index: int = -1
    method: str = ""
    settings: RolloutSettings = field(default_factory=RolloutSettings)
    at_limit: torch.Tensor | None = None
    clamped: torch.Tensor | None = None
    clearance: torch.Tensor | None = None
    min_clearance: torch.Tensor | None = None
    required_clearance: float | None = None


def random_offsets(size: float, anchors, lower: torch.Tensor, upper: torch.Tensor,
                   generator: torch.Generator, margin: float = 0.05,
                   max_tries: int = 1000) -> torch.Tensor:
    """Random offsets of norm ``size`` that keep every anchor state inside the joint limits.

    Args:
        size: ||δ||.
        anchors: (B, D) states, or a list of (B, D) states (e.g. the planned states at t_p of
            several methods, so that all of them get the same perturbations).
        lower, upper: (D,) joint limits.
        generator: for the directions (drawn in float64 on the CPU, so the same seed gives the
            same offsets on any device and dtype).
        margin: required distance (rad) inside the limits.
        max_tries: directions tried per trial.

    Returns:
        (B, D) offsets in the anchors' dtype and device.

    Raises:
        ValueError: naming ``perturbation`` when no direction of that size fits for some trial.
    """
    anchors = [anchors] if isinstance(anchors, torch.Tensor) else list(anchors)
    a0 = anchors[0]
    b, dim = a0.shape
    lo = lower.to(torch.float64).cpu() + margin
    hi = upper.to(torch.float64).cpu() - margin
    stack = torch.stack([a.detach().to(torch.float64).cpu() for a in anchors])     # (A, B, D)
    out = torch.zeros(b, dim, dtype=torch.float64)
    todo = torch.arange(b)
    for _ in range(max_tries):
        v = torch.randn(len(todo), dim, generator=generator, dtype=torch.float64)
        v = size * v / v.norm(dim=-1, keepdim=True)
        moved = stack[:, todo] + v
        ok = ((moved >= lo) & (moved <= hi)).all(-1).all(0)
        out[todo[ok]] = v[ok]
        todo = todo[~ok]
        if len(todo) == 0:
            return out.to(a0)
    raise ValueError(f"perturbation: no random direction of size {size} keeps trials "
                     f"{todo.tolist()} inside the joint limits (margin {margin}) after "
                     f"{max_tries} tries; use a smaller size")


def _limits(controller, lower, upper, dim, like):
    robot = getattr(controller, "robot", None)
    model = getattr(controller, "model", None)
    if lower is None and upper is None and getattr(model, "lower", None) is not None:
        lower, upper = model.lower, model.upper
    if lower is None and robot is not None:
        lower = robot.lower
    if upper is None and robot is not None:
        upper = robot.upper
    out = []
    for name, v, fill in (("lower", lower, -math.inf), ("upper", upper, math.inf)):
        if v is None:
            v = torch.full((dim,), fill)
        v = torch.as_tensor(v).to(like)
        if v.shape != (dim,):
            raise ValueError(f"{name}: expected ({dim},) joint limits, got {tuple(v.shape)}")
        out.append(v)
    if not bool((out[0] < out[1]).all()):
        raise ValueError("lower: expected lower < upper for every joint")
    return out


def _offsets(controller, perturbation, start: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor,
             duration: float, dt: float) -> tuple[torch.Tensor, int, int]:
    """The perturbation's (B, D) offsets and the steps it starts and ends at (-1: none)."""
    if perturbation is None:
        return torch.zeros_like(start), -1, -1
    p_index = int(round(perturbation.time * duration / dt))
    r_index = p_index + max(int(round(perturbation.push * duration / dt)), 0)
    if perturbation.offsets is not None:
        offsets = perturbation.offsets.to(start)
        if offsets.shape != start.shape:
            raise ValueError(f"perturbation: expected offsets of shape {tuple(start.shape)}, "
                             f"got {tuple(offsets.shape)}")
        return offsets, p_index, r_index
    planned, _ = controller.reference(p_index * dt)
    g = torch.Generator().manual_seed(perturbation.seed)
    return random_offsets(perturbation.size, planned, lo, hi, g, perturbation.limit_margin,
                          perturbation.max_tries), p_index, r_index


def _push(q: torch.Tensor, offsets: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor,
          t: float) -> torch.Tensor:
    """q + offsets, or a ValueError naming ``perturbation`` where it leaves the limits."""
    moved = q + offsets
    bad = ~((moved >= lo) & (moved <= hi)).all(-1)
    if bool(bad.any()):
        raise ValueError(f"perturbation: pushes trials {bad.nonzero().squeeze(-1).tolist()} "
                         f"past the joint limits at t = {t:.3g} s; the rollout rejects "
                         f"such perturbations rather than clipping them")
    return moved


def _checked(controller, start, goal, perturbation, lower, upper):
    """The rollout's checked (B, D) start and goal and (D,) joint limits."""
    dim = getattr(controller, "dim", None)
    start = check_states("start", start, dim)
    goal = check_states("goal", goal, start.shape[1], like=start)
    if perturbation is not None and not isinstance(perturbation, Perturbation):
        raise ValueError(f"perturbation: expected a Perturbation or None, "
                         f"got {type(perturbation).__name__}")
    lo, hi = _limits(controller, lower, upper, start.shape[1], start)
    for name, x in (("start", start), ("goal", goal)):
        if not bool(((x >= lo) & (x <= hi)).all()):
            raise ValueError(f"{name}: states outside the joint limits")
    return start, goal, lo, hi


def _result(controller, settings, states, controls, goal, lo, hi, clamped, clearance,
            **perturbation) -> RolloutResult:
    """The rollout's record: (B, S+1, D) states and controls, the final errors, the flags."""
    atol = SOLVER_ATOL[states.dtype]
    times = torch.arange(states.shape[1], dtype=states.dtype, device=states.device) * settings.dt
    final_error = (states[:, -1] - goal).norm(dim=-1)
    watch = clearance is not None
    return RolloutResult(times=times, states=states, controls=controls, goal=goal.clone(),
                         final_error=final_error, reached=final_error <= settings.goal_tol,
                         method=getattr(controller, "name", type(controller).__name__),
                         settings=settings,
                         at_limit=(limit_side(states, lo, hi, atol) != 0).flatten(1).any(-1),
                         clamped=clamped, clearance=clearance,
                         min_clearance=clearance.amin(-1) if watch else None,
                         required_clearance=controller.required_clearance() if watch else None,
                         **perturbation)


def rollout(controller, start, goal, *, perturbation: Perturbation | None = None,
            settings: RolloutSettings | None = None, lower=None, upper=None,
            **overrides) -> RolloutResult:
    """Run a controller from start to goal for B trials, with an optional perturbation.

    Args:
        controller: a ManifoldController, QuinticController or anything with the same
            ``reset``/``step``/``settings.duration``; it is reset here.
        start: (B, D) start states; goal: (B, D) goal states.
        perturbation: optional :class:`Perturbation`.
        settings: :class:`RolloutSettings`; keyword overrides replace fields.
        lower, upper: optional (D,) joint limits (default: the controller's model's, else its
            robot's); the integration stops at them (flagged, ``clamped``).

    Returns:
        RolloutResult: S = ceil(duration × (1 + settle) / dt) + 1 recorded states
        per trial (explicit Euler steps of ``dt``), in ``start``'s dtype, on its device;
        ``states[:, 0]`` is ``start`` and every state lies within the joint limits.

    Raises:
        ValueError: naming the argument: ``start``/``goal`` not finite float32/float64 (B, D) of
            one dtype and device (and the controller's D), or outside the joint limits;
            ``lower``/``upper`` not (D,) or not lower < upper; a ``perturbation`` that is no
            :class:`Perturbation`, whose offsets are not (B, D), that would push a state past
            the joint limits, or for which no random direction keeps inside them; a setting
            out of range (:class:`RolloutSettings`).
        TypeError: an override that is no field of :class:`RolloutSettings`.
    """
    from dataclasses import replace
    settings = replace(settings or RolloutSettings(), **overrides)
    start, goal, lo, hi = _checked(controller, start, goal, perturbation, lower, upper)
    dim = start.shape[1]
    duration = float(controller.settings.duration)
    dt = settings.dt
    steps = int(math.ceil(duration * (1.0 + settings.settle) / dt - 1e-9))
    b = start.shape[0]
    controller.reset(start, goal, 0.0)

    offsets, p_index, r_index = _offsets(controller, perturbation, start, lo, hi, duration,
                                         dt)
    bounded = bool(torch.isfinite(lo).any() or torch.isfinite(hi).any())
    atol = SOLVER_ATOL[start.dtype]
    clamped = torch.zeros(b, dtype=torch.bool, device=start.device)
    states = start.new_empty(b, steps + 1, dim)
    controls = torch.zeros_like(states)
    q = start.clone()
    states[:, 0] = q
    push_rate = None
    pushed = torch.full_like(start, math.nan)
    watch = bool(getattr(controller, "has_obstacles", False))
    clearance = start.new_full((b, steps + 1), math.nan) if watch else None
    if watch:
        clearance[:, 0] = controller.clearance_at(q, 0.0)
    for k in range(steps):
        t = k * dt
        if k == p_index:
            moved = _push(q, offsets, lo, hi, t)
            if r_index == p_index:           # a jump at t_p (states[:, p_index] is before it)
                q = moved
                pushed = q.clone()
            else:
                push_rate = offsets / ((r_index - p_index) * dt)
        if p_index <= k < r_index and push_rate is not None:
            u = push_rate
        else:
            u = controller.step(q, t, dt)
            controls[:, k] = u
        if bounded:                          # a hard joint stop at the limits
            q_next, _ = box_step(q, dt * u, lo, hi, atol)
            clamped, q = clamped | ((q_next - (q + dt * u)).abs() > atol).any(-1), q_next
        else:
            q = q + dt * u
        states[:, k + 1] = q
        if watch:
            clearance[:, k + 1] = controller.clearance_at(q, (k + 1) * dt)
        if k + 1 == r_index and r_index > p_index:
            pushed = q.clone()
    return _result(controller, settings, states, controls, goal, lo, hi, clamped, clearance,
                   offsets=offsets, pushed=pushed, perturbed_index=p_index,
                   released_index=r_index)

__all__ = ["Perturbation", "RolloutResult", "RolloutSettings", "random_offsets", "rollout"]
