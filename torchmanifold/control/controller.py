"""Reactive control on and to a learnt skill manifold (§IV-C/D, Figs. 5 and 6).

:class:`ManifoldController` follows a geodesic plan and reacts to perturbations, for B trials at
once. Per control step, at time t and state q:

- **Feedforward**: the plan's reference velocity q̇_ref(t) (a geodesic from
  :func:`torchmanifold.geodesic`, timed by :func:`torchmanifold.time_parameterise`).
- **Feedback** on the tracking error e = q_ref(t) − q, split at the current state by the
  orthonormal tangent basis U(q) of the learnt manifold: the on-manifold part e_T = UUᵀe with
  a low gain k_T (compliant along the manifold, where any state is an acceptable one) and the
  off-manifold part e_N = e − e_T with the state-dependent gain
  K_M(q) = k_N (1 + δ(q)/s), δ(q) = ||e_N|| (the manifold distance to first order, the reference
  being on the manifold) and s = ``distance_scale`` (default ℓ, the data's mean neighbour
  distance): stiff against leaving the manifold, and stiffer the farther off it is.

      u = q̇_ref + k_T e_T + K_M(q) e_N

- **Perturbations** (Fig. 5): a tracking error above ``replan_error`` × s marks a trial as
  perturbed. Its state is projected onto the manifold (:func:`torchmanifold.projection`,
  started from the last tracked state, as §IV-C1 suggests), and a geodesic is planned from the
  projection to the goal (receding horizon). When the manifold distance exceeds
  ``return_distance`` × s the trial first *returns* to the projection, u = K_M(q)(q' − q) with
  δ(q) = ||q' − q|| (the exact manifold distance) — the shortest way back to the manifold —
  and starts the new plan once within ``return_tol`` × s of q'; otherwise it starts the new
  plan at once. A replanned motion ends when the original would have (``duration`` after the
  reset), but lasts at least ``min_duration`` × ``duration``.

The per-step work for B trials is one evaluation of H_θ's span (the features up to a common
factor per state: one affine map and a softmax), its QR (Gram–Schmidt from 64 trials on), the
reference from the plan's per-segment coefficients (:class:`~torchmanifold.Trajectory`) and a few
products (no solver), with one host read (the perturbation check, whose error bound also shows
most steps well inside the joint limits): for one robot about 20 tensor operations, whose fixed
cost per call is the step's floor on a CPU. The projection and the
geodesic run only at a perturbation, for the trials it hit.

**Joint limits** (the model's, else the robot's): the plans and projections lie within them
(the planners keep them), and with ``dt`` given the command is a box step
(:func:`torchmanifold.manifold.limits.box_step`): its components that would push a joint on a
limit further out are dropped and the rest is shortened so that q + dt·u stays within the
limits. ``at_limit`` (B,) flags the trials whose command was limited, whose state or reference
lay on a limit, at any step since :meth:`~ManifoldController.reset`.

**Obstacles, also moving ones** (beyond the paper): ``obstacles=`` takes what
:func:`torchmanifold.geodesic` takes (state-space points, or task-space Sphere/Box shapes with
``obstacle_options={"task": skill, ...}``), or a callable ``obstacles(t)`` returning them at time
t, and :meth:`~ManifoldController.update_obstacles` replaces them between steps. Every plan
(at reset, after a perturbation, and replans) avoids the obstacles of its time with the
clearance inflated by ``obstacle_inflation`` (a margin for the tracking error). Every
``obstacle_check_every`` steps the rest of each trial's plan — from the current state along the
reference to the goal — is checked against the current obstacles on the continuous path
(:func:`torchmanifold.planning.obstacles.path_clearance`); where it comes closer than the
clearance × (1 + obstacle_inflation) / 2, the trial replans from its current state to the goal
for the remaining time (``obstacle_replans`` counts them). :meth:`~ManifoldController.clearance_at`
gives the robot's clearance at a state and time (what :func:`~torchmanifold.control.rollout`
records).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import torch

from .._checks import check_states
from .._ops import row_dot
from ..manifold.limits import SOLVER_ATOL, box_step, check_limits, limit_side
from ..manifold.model import TangentSpaceModel
from ..planning import geodesic, projection, time_parameterise
from ..planning.batch import branches_on_data
from ..planning.frames import TangentField, orthonormalise


#: below this many trials the tangent bases come from one LAPACK QR call
QR_TRIALS = 64


@dataclass(frozen=True)
class ControllerSettings:
    """Settings of :class:`ManifoldController`.

    Attributes:
        duration: seconds from start to goal of the plan made at :meth:`~ManifoldController.reset`.
        num_points: T waypoints of each planned geodesic.
        feedforward: weight of the reference velocity (1: full feedforward).
        tangent_gain: k_T, feedback gain along the manifold, 1/s.
        normal_gain: k_N, the off-manifold gain at the manifold, 1/s; K_M(q) = k_N (1 + δ/s).
        distance_scale: s in K_M (rad); None: the model's mean neighbour distance ℓ.
        replan_error: tracking error, in units of s, above which a trial counts as perturbed
            (projected and replanned).
        return_distance: manifold distance, in units of s, above which a perturbed trial first
            returns to its projection before following the new plan.
        return_tol: distance to the projection, in units of s, at which the return ends.
        min_duration: fraction of ``duration``: the shortest replanned motion.
        max_speed: optional limit on each trial's ||u|| (rad/s); None: none.
        projection_start: ``"last_tracked"`` (the state before the perturbation, §IV-C1) or
            ``"nearest"`` (the nearest training state).
        obstacle_inflation: >= 1: plans keep this multiple of the obstacle clearance.
        obstacle_check_every: the rest of the plan is checked against the obstacles every this
            many control steps.
    """

    duration: float = 1.0
    num_points: int = 20
    feedforward: float = 1.0
    tangent_gain: float = 5.0
    normal_gain: float = 20.0
    distance_scale: float | None = None
    replan_error: float = 0.6
    return_distance: float = 0.1
    return_tol: float = 0.05
    min_duration: float = 0.1
    max_speed: float | None = None
    projection_start: str = "last_tracked"
    obstacle_inflation: float = 1.5
    obstacle_check_every: int = 1

    def __post_init__(self):
        for name in ("duration", "replan_error", "return_distance", "return_tol", "min_duration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        for name in ("feedforward", "tangent_gain", "normal_gain"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a non-negative number, got {v!r}")
        if not isinstance(self.num_points, int) or self.num_points < 2:
            raise ValueError(f"num_points: expected an integer >= 2, got {self.num_points!r}")
        if self.distance_scale is not None and not self.distance_scale > 0:
            raise ValueError(f"distance_scale: expected a positive number or None, "
                             f"got {self.distance_scale!r}")
        if self.max_speed is not None and not self.max_speed > 0:
            raise ValueError(f"max_speed: expected a positive number or None, got {self.max_speed!r}")
        if not (isinstance(self.obstacle_inflation, (int, float))
                and math.isfinite(self.obstacle_inflation) and self.obstacle_inflation >= 1):
            raise ValueError(f"obstacle_inflation: expected a number >= 1, "
                             f"got {self.obstacle_inflation!r}")
        if not isinstance(self.obstacle_check_every, int) or self.obstacle_check_every < 1:
            raise ValueError(f"obstacle_check_every: expected a positive integer, "
                             f"got {self.obstacle_check_every!r}")
        if self.projection_start not in ("last_tracked", "nearest"):
            raise ValueError(f"projection_start: expected 'last_tracked' or 'nearest', "
                             f"got {self.projection_start!r}")


def check_model_for(model: TangentSpaceModel, skill=None, robot=None) -> None:
    """Check that ``model`` was learnt for ``skill`` / ``robot``: the state dimension D always,
    and the skill and robot names when the model's ``meta`` records them (models trained by the
    pipeline do; ``tm.fit_manifold`` models may not).

    Raises:
        ValueError: naming ``model``, when they do not match.
    """
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    meta = model.meta or {}
    if skill is not None:
        robot = skill.robot if robot is None else robot
        m_skill = meta.get("skill")
        if m_skill is not None and m_skill != skill.name:
            raise ValueError(f"model: learnt for skill {m_skill!r}, but the controller was given "
                             f"skill {skill.name!r}")
    if robot is not None:
        m_robot = meta.get("robot")
        if m_robot is not None and m_robot != robot.name:
            raise ValueError(f"model: learnt for robot {m_robot!r}, but the controller was given "
                             f"robot {robot.name!r}")
        if model.dim != robot.dof:
            raise ValueError(f"model: a model of a D={model.dim} state space cannot control "
                             f"robot {robot.name!r} with {robot.dof} joints")


class ManifoldController:
    """The controller of Fig. 6 for B trials (see the module docstring).

    Args:
        model: the fitted :class:`TangentSpaceModel`.
        settings: :class:`ControllerSettings`; keyword overrides replace fields.
        skill, robot: optional; checked against the model (D, and the names in ``model.meta``).
        geodesic_settings, projection_settings: optional keyword dicts for the solvers.
        obstacles: optional obstacles (see the module docstring): what ``tm.geodesic`` takes,
            or a callable t -> obstacles (moving obstacles).
        obstacle_options: keyword arguments of the obstacle planning and checks:
            ``obstacle_mode``, ``task``, ``obstacle_settings``, ``clearance``, ``link_points``,
            ``link_radius`` (as for ``tm.geodesic``).

    Use ``reset(start, goal)`` to plan, then ``step(q, t, dt)`` once per control period.
    Per trial it records ``replans`` (B,), and of the last perturbation ``event_time`` (B,),
    ``event_state`` (B, D), ``projection`` (B, D), ``projection_distance`` (B,),
    ``replanned_path`` (B, T, D) (NaN where none); ``initial_path`` (B, T, D) is the first plan;
    ``obstacle_replans`` (B,) the replans for obstacles.
    """

    name = "manifold"

    def __init__(self, model: TangentSpaceModel, settings: ControllerSettings | None = None, *,
                 skill=None, robot=None, geodesic_settings: dict | None = None,
                 projection_settings: dict | None = None, obstacles=None,
                 obstacle_options: dict | None = None, **overrides):
        check_model_for(model, skill, robot)
        self.model = model
        self.robot = robot if robot is not None else (skill.robot if skill is not None else None)
        self.settings = replace(settings or ControllerSettings(), **overrides)
        ell = model.mean_edge_length
        scale = self.settings.distance_scale
        if scale is None:
            if not (math.isfinite(ell) and ell > 0):
                raise ValueError("settings: the model records no mean neighbour distance; give "
                                 "distance_scale")
            scale = ell
        self.scale = float(scale)
        self.geodesic_settings = dict(geodesic_settings or {})
        self.projection_settings = dict(projection_settings or {})
        self.dim = model.dim
        if model.lower is not None:
            lower, upper = model.lower, model.upper
        elif self.robot is not None:
            lower, upper = self.robot.lower, self.robot.upper
        else:
            lower = upper = None
        self.lower, self.upper = check_limits(lower, upper, self.dim)
        self._field: TangentField | None = None
        self._limits_cast = None
        self._returning_any = False     # whether self.returning has a True (kept on the host)
        self.traj = None
        self._t0_host: float | None = None   # the plans' common start time, when they share one
        self._plan_inside = False
        self._plan_room = (0.0, math.inf)     # (room inside the limits, top reference speed)
        self._init_obstacles(obstacles, obstacle_options)

    # ------------------------------------------------------------------ helpers
    def _field_for(self, x: torch.Tensor) -> TangentField:
        f = self._field
        if f is None or f.theta.dtype != x.dtype or f.theta.device != x.device:
            f = self._field = TangentField(self.model, x.dtype, x.device)
            # exp(−||q − c_k||²/2σ²) = exp(q·c_k/σ² − ||c_k||²/2σ²) · exp(−||q||²/2σ²): with
            # one σ the last factor is the same for every kernel, and scaling H by a positive
            # number per state leaves its span, the tangent space, as it is; so the step's
            # features are one affine map and a softmax (the exp shifted by the row maximum,
            # which cannot overflow, and normalised)
            self._affine = None if f.layout is not None or f.sigma.dim() else (
                -0.5 * f._centre_sq / (f.sigma * f.sigma), f.centres.T / (f.sigma * f.sigma))
        return f

    def _tangent(self, q: torch.Tensor) -> torch.Tensor:
        """H_θ at the states up to a positive factor per state (the same span).
        q: (B, D) -> (B, D, d)."""
        f = self._field_for(q)
        if self._affine is None:                 # a piecewise model: the masked features
            return f.tangent(q)
        w = torch.softmax(torch.addmm(self._affine[0], q, self._affine[1]), -1)   # (B, K)
        return (w @ f.theta_rows).view(-1, f.dim, f.d)

    def tangent_basis(self, q: torch.Tensor) -> torch.Tensor:
        """Orthonormal tangent bases at the states. q: (B, D) -> (B, D, d)."""
        h = self._tangent(q)
        # LAPACK's QR is one call for a few trials; Gram–Schmidt as batched ops for many
        return torch.linalg.qr(h)[0] if h.shape[0] < QR_TRIALS else orthonormalise(h)

    def _plan(self, start: torch.Tensor, goal: torch.Tensor, idx: torch.Tensor | None = None,
              t: float | None = None):
        res = geodesic(self.model, start, goal, num_points=self.settings.num_points,
                       **self.geodesic_settings, **self._obstacle_kwargs(idx, t))
        return res

    def _set_rows(self, idx: torch.Tensor, path: torch.Tensor, duration: float, t: float):
        """Replace the plans of trials idx by path (n, T, D), starting at time t."""
        full = self.traj.path.clone()
        full[idx] = path
        if idx.shape[0] == full.shape[0]:           # every trial: one start time, one duration
            self._set_plan(time_parameterise(full, float(duration)), float(t))
            return
        dur = self.traj.duration.clone()
        dur[idx] = duration
        self.t0 = self.t0.clone()
        self.t0[idx] = t
        self._set_plan(time_parameterise(full, dur), None)

    def _set_plan(self, traj, t0: float | None) -> None:
        """Make traj the current plans; t0: their common start time (t0 filled with it), or
        None where the trials' start times differ (self.t0 holds them)."""
        self.traj = traj
        self._t0_host = t0
        if t0 is not None:
            self.t0 = torch.full_like(traj.duration, t0)
        # whether the plans lie well inside the limits (then so does every reference state, a
        # point on a segment between two waypoints: the step's limit check skips it), and by
        # how much (on the host): the room between the waypoints and (lower + atol, upper −
        # atol), and the top speed of the references (the segments' dq/dσ times dσ/dt <= 1.875
        # / duration), which bound how far a step's state and its next one can be from them
        self._plan_inside, self._plan_room = False, (0.0, math.inf)
        if self.lower is not None and branches_on_data(traj.path):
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

    def _remaining(self, t: float) -> float:
        s = self.settings
        return max(self.end_time - t, s.min_duration * s.duration)

    # ------------------------------------------------------------------ public
    def reset(self, start, goal, t: float = 0.0) -> None:
        """Plan geodesics from start to goal for all trials.

        Args:
            start: (B, D) start states; goal: (B, D) goal states (same dtype/device).
            t: the time the motion starts (seconds).
        """
        start = check_states("start", start, self.dim)
        goal = check_states("goal", goal, self.dim, like=start)
        s = self.settings
        b = start.shape[0]
        self.goal = goal.clone()
        self.start_time = float(t)
        self.end_time = float(t) + s.duration
        self._obstacle_time = float(t)
        res = self._plan(start, goal, None, float(t))
        self.plan_result = res
        self.initial_path = res.path.clone()
        self._set_plan(time_parameterise(res.path, float(s.duration)), float(t))
        like = dict(dtype=start.dtype, device=start.device)
        self.returning = torch.zeros(b, dtype=torch.bool, device=start.device)
        self._returning_any = False
        self.target = torch.full_like(start, math.nan)
        self.pending = torch.full_like(res.path, math.nan)
        self.last_tracked = start.clone()
        self.replans = torch.zeros(b, dtype=torch.long, device=start.device)
        self.event_time = torch.full((b,), math.nan, **like)
        self.event_state = torch.full_like(start, math.nan)
        self.projection = torch.full_like(start, math.nan)
        self.projection_distance = torch.full((b,), math.nan, **like)
        self.projection_converged = torch.ones(b, dtype=torch.bool, device=start.device)
        self.replan_converged = torch.ones(b, dtype=torch.bool, device=start.device)
        self.replanned_path = torch.full_like(res.path, math.nan)
        self.at_limit = res.at_limit.clone() if res.at_limit is not None else \
            torch.zeros(b, dtype=torch.bool, device=start.device)
        self.obstacle_replans = torch.zeros(b, dtype=torch.long, device=start.device)
        self._steps = 0

    def reference(self, t) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, D) reference states and velocities of the current plans at time t."""
        if self._t0_host is not None:                 # one start time: the timing on the host
            return self.traj.state_at(float(t) - self._t0_host)
        return self.traj.state_at(float(t) - self.t0)

    def step(self, q, t: float, dt: float | None = None) -> torch.Tensor:
        """Joint velocities u for all trials at time t.

        Args:
            q: (B, D) current states.
            t: seconds.
            dt: the integration step, when known: each feedback gain is capped at 1/dt so that
                an explicit Euler step never overshoots its target.

        Returns:
            (B, D) joint velocities.
        """
        if self.traj is None:
            raise RuntimeError("step: call reset(start, goal) first")
        goal = self.goal
        if not isinstance(q, torch.Tensor) or q.shape != goal.shape or q.dtype != goal.dtype \
                or q.device != goal.device:      # (the finiteness check is in 2.)
            q = check_states("q", q, self.dim)
            if q.shape != goal.shape or q.dtype != goal.dtype or q.device != goal.device:
                raise ValueError(f"q: expected {goal.shape[0]} states of dtype {goal.dtype} on "
                                 f"{goal.device}, got {tuple(q.shape)} {q.dtype} on {q.device}")
        s, t = self.settings, float(t)
        cap = math.inf if dt is None else 1.0 / dt
        # 1. trials back at their projection start their new plans
        if self._returning_any:
            back = self.returning & ((self.target - q).norm(dim=-1) <= s.return_tol * self.scale)
            if bool(back.any()):
                idx = back.nonzero().squeeze(-1)
                self._set_rows(idx, self.pending[idx], self._remaining(t), t)
                self.returning = self.returning & ~back
                self._returning_any = bool(self.returning.any())
        # 1b. obstacles: replan the trials whose remaining plan stopped being clear
        if self._obstacles is not None:
            self._check_obstacles(q, t)
        ref, vel = self.reference(t)
        e = ref - q
        # 2. perturbation: project, replan, maybe return first; the one host read of a step,
        # which also catches a NaN/Inf state (its error is not <= the threshold; max keeps NaN)
        radius = s.replan_error * self.scale
        err = torch.linalg.vector_norm(e, dim=-1)                                # (B,)
        worst = float(err if err.shape[0] == 1 else err.amax())                 # max ||e||
        if not worst <= radius:
            check_states("q", q, self.dim)
            trig = ~(err <= radius) & ~self.returning
            if bool(trig.any()):
                idx = trig.nonzero().squeeze(-1)
                self._perturbed(idx, q, t)
                ref, vel = self.reference(t)
                e = ref - q
                worst = math.inf
        # 3. feedback split at the current state: e_Tᵀ = eᵀ U Uᵀ
        u_basis = self.tangent_basis(q)                                        # (B, D, d)
        e_t = torch.bmm(torch.bmm(e.unsqueeze(1), u_basis), u_basis.mT).squeeze(1)
        e_n = e - e_t
        # K_M = k_N (1 + δ/s), at most 1/dt
        delta = torch.linalg.vector_norm(e_n, dim=-1, keepdim=True)             # (B, 1)
        u = torch.add(vel if s.feedforward == 1.0 else s.feedforward * vel, e_t,
                      alpha=min(s.tangent_gain, cap))
        if s.normal_gain * (1.0 + 1.001 * worst / self.scale) <= cap:   # δ <= ||e||: below it
            u = u.add_(e_n, alpha=s.normal_gain).addcmul_(delta, e_n,
                                                          value=s.normal_gain / self.scale)
        else:
            k_m = (delta * (s.normal_gain / self.scale)).add_(s.normal_gain).clamp_max_(cap)
            u = u.addcmul_(k_m, e_n)
        if self._returning_any:
            r = self.target - q
            dist = row_dot(r, r).sqrt()
            k_r = (s.normal_gain * (1.0 + dist / self.scale)).clamp_max(cap)[:, None]
            u = torch.where(self.returning[:, None], k_r * r, u)
        if s.max_speed is not None:
            speed = row_dot(u, u).sqrt()[:, None]
            u = u * (s.max_speed / speed.clamp_min(s.max_speed))
        if self.lower is not None and not (dt is not None and not self._returning_any
                                           and self._inside_by_bounds(worst, dt)):
            u = self._within_limits(q, ref, u, dt)
        if self._returning_any:
            self.last_tracked = torch.where(self.returning[:, None], self.last_tracked, q)
        else:
            self.last_tracked = q.detach().clone() if q.requires_grad else q.clone()
        return u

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

    def _perturbed(self, idx: torch.Tensor, q: torch.Tensor, t: float) -> None:
        """Project the perturbed trials' states, plan from the projections to the goals."""
        s = self.settings
        start = self.last_tracked[idx] if s.projection_start == "last_tracked" else None
        proj = projection(self.model, q[idx], start, **self.projection_settings)
        plan = self._plan(proj.q, self.goal[idx], idx, t)
        self.replans[idx] += 1
        self.event_time[idx] = t
        self.event_state[idx] = q[idx]
        self.projection[idx] = proj.q
        self.projection_distance[idx] = proj.distance
        self.projection_converged[idx] = proj.converged
        self.replan_converged[idx] = plan.converged
        self.replanned_path[idx] = plan.path
        if plan.at_limit is not None:
            self.at_limit[idx] = self.at_limit[idx] | plan.at_limit | proj.at_limit
        far = proj.distance > s.return_distance * self.scale
        if bool(far.any()):
            f = idx[far]
            self.returning[f] = True
            self._returning_any = True
            self.target[f] = proj.q[far]
            self.pending[f] = plan.path[far]
        if bool((~far).any()):
            self._set_rows(idx[~far], plan.path[~far], self._remaining(t), t)

    # ------------------------------------------------------------------ obstacles
    def _init_obstacles(self, obstacles, options) -> None:
        allowed = {"obstacle_mode", "task", "obstacle_settings", "clearance", "link_points",
                   "link_radius"}
        options = dict(options or {})
        bad = sorted(set(options) - allowed)
        if bad:
            raise ValueError(f"obstacle_options: unknown keys {bad}; expected some of "
                             f"{sorted(allowed)}")
        if obstacles is None and options:
            raise ValueError("obstacle_options: given without obstacles")
        self._obstacles = obstacles
        self._obstacle_options = options
        self._obstacle_time = 0.0

    @property
    def has_obstacles(self) -> bool:
        """Whether the controller plans around obstacles."""
        return self._obstacles is not None

    def update_obstacles(self, obstacles) -> None:
        """Replace the obstacles (what ``tm.geodesic`` takes, or a callable t -> obstacles);
        the next step checks the plans against them."""
        if obstacles is None:
            raise ValueError("obstacles: expected obstacles (give a far-away one to clear them)")
        self._obstacles = obstacles

    def obstacles_at(self, t: float):
        """The obstacles at time t (the callable's value, or the current ones)."""
        obs = self._obstacles
        return obs(float(t)) if callable(obs) and not isinstance(obs, torch.Tensor) else obs

    def _options(self, inflate: float) -> dict:
        from ..planning.obstacles import ObstacleSettings
        opts = dict(self._obstacle_options)
        settings = opts.pop("obstacle_settings", None) or ObstacleSettings()
        mode = opts.pop("obstacle_mode", None)
        clearance = opts.pop("clearance", None)
        if clearance is None:
            shapes = not isinstance(self.obstacles_at(self._obstacle_time), torch.Tensor)
            fk = mode == "fk" or (mode is None and shapes)
            clearance = settings.margin if fk else self.model.mean_nearest_distance
        return dict(obstacle_mode=mode, obstacle_settings=settings,
                    clearance=float(clearance) * inflate, **opts)

    def _obstacle_kwargs(self, idx: torch.Tensor | None, t: float | None) -> dict:
        if self._obstacles is None:
            return {}
        obs = self.obstacles_at(self._obstacle_time if t is None else t)
        return dict(obstacles=_select_obstacles(obs, idx), **self._options(
            self.settings.obstacle_inflation))

    def required_clearance(self) -> float:
        """The clearance asked for (before ``obstacle_inflation``)."""
        return float(self._options(1.0)["clearance"])

    def clearance_at(self, q: torch.Tensor, t: float) -> torch.Tensor:
        """(B, D) states at time t -> (B,) their clearance from the obstacles of time t
        (points: state units; fk: the robot's task-space distance; all links for a skill)."""
        from ..planning.obstacles import path_clearance
        kw = self._obstacle_kwargs(None, t)
        obs = kw.pop("obstacles")
        return path_clearance(self.model, q[:, None], obs, mode=kw.pop("obstacle_mode"),
                              settings=kw.pop("obstacle_settings"), clearance=kw.pop("clearance"),
                              **kw)[1]

    def _remaining_path(self, q: torch.Tensor, t: float) -> torch.Tensor:
        """(B, T, D): the current state, then the reference from t to the plan's end."""
        n = self.settings.num_points
        end = self.t0 + self.traj.duration
        frac = torch.linspace(0.0, 1.0, n, dtype=q.dtype, device=q.device)
        times = (t - self.t0)[:, None] + frac[None] * (end - t).clamp_min(0.0)[:, None]
        ref = self.traj.at(times)[0]
        return torch.cat([q[:, None], ref], 1)

    def _check_obstacles(self, q: torch.Tensor, t: float) -> None:
        """Replan, from their current states, the trials whose rest of the plan is no longer
        clear of the obstacles of time t (returning trials are left to their return)."""
        from ..planning.obstacles import path_clearance
        self._steps += 1
        self._obstacle_time = t
        if (self._steps - 1) % self.settings.obstacle_check_every:
            return
        s = self.settings
        kw = self._obstacle_kwargs(None, t)
        obs = kw.pop("obstacles")
        trigger = kw.pop("clearance") * (1.0 + s.obstacle_inflation) / (2.0 * s.obstacle_inflation)
        _, low, _ = path_clearance(self.model, self._remaining_path(q, t), obs,
                                   mode=kw.pop("obstacle_mode"),
                                   settings=kw.pop("obstacle_settings"), clearance=trigger, **kw)
        bad = (low < trigger) & ~self.returning
        if not bool(bad.any()):
            return
        idx = bad.nonzero().squeeze(-1)
        with warnings.catch_warnings():   # a start inside the inflated clearance is expected
            warnings.simplefilter("ignore", UserWarning)
            plan = self._plan(q[idx], self.goal[idx], idx, t)
        self.obstacle_replans[idx] += 1
        self.replanned_path[idx] = plan.path
        if plan.at_limit is not None:
            self.at_limit[idx] = self.at_limit[idx] | plan.at_limit
        self._set_rows(idx, plan.path, self._remaining(t), t)


def _select_obstacles(obs, idx: torch.Tensor | None):
    """The obstacles of the trials idx: (B, M, D) points and per-trial shapes are indexed."""
    if idx is None:
        return obs
    from ..planning.shapes import Box, Sphere, _as_shapes
    if isinstance(obs, torch.Tensor):
        return obs[idx.to(obs.device)] if obs.dim() == 3 and obs.shape[0] > 1 else obs
    shapes = _as_shapes(obs)
    if shapes is None:
        return obs
    out = []
    for sh in shapes:
        if sh.batch() == 1:
            out.append(sh)
            continue
        c, v = sh.tensors(torch.float64, None)
        i = idx.to(c.device)
        if isinstance(sh, Sphere):
            out.append(Sphere(c[i], v[i] if v.shape[0] > 1 else v[0]))
        else:
            out.append(Box(c[i] if c.shape[0] > 1 else c[0], v[i] if v.shape[0] > 1 else v[0]))
    return out


__all__ = ["ControllerSettings", "ManifoldController", "check_model_for"]
