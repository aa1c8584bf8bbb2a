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

**Obstacles, also moving ones** (beyond the paper, :mod:`.obstacles`): ``obstacles=`` takes a
:class:`~torchmanifold.Obstacles` (what :func:`torchmanifold.geodesic` takes), or a callable
``obstacles(t)`` returning one at time t, and :meth:`~ManifoldController.update_obstacles`
replaces them between steps. Every plan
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
from dataclasses import replace

import torch

from .._checks import check_states
from .._ops import row_dot
from ..manifold.limits import check_limits
from ..manifold.model import TangentSpaceModel
from ..planning import geodesic, projection, time_parameterise
from ..planning.api import reject_old_keywords
from ..planning.frames import TangentField, orthonormalise
from .limits import CommandLimits
from .obstacles import ObstacleWatch
from .settings import ControllerSettings, check_model_for


#: below this many trials the tangent bases come from one LAPACK QR call
QR_TRIALS = 64


class ManifoldController(CommandLimits):
    """The controller of Fig. 6 for B trials (see the module docstring).

    Args:
        model: the fitted :class:`TangentSpaceModel`.
        settings: :class:`ControllerSettings`; keyword overrides replace fields.
        skill, robot: optional; checked against the model (D, and the names in ``model.meta``).
        geodesic_settings, projection_settings: optional keyword dicts for the solvers.
        obstacles: optional :class:`~torchmanifold.Obstacles` (see the module docstring), or
            a callable t -> Obstacles (moving obstacles).

    Raises:
        ValueError: naming the argument: ``model`` not a :class:`TangentSpaceModel`, or learnt
            for another skill or robot (names in ``model.meta``) or another D than the robot's
            joints; a setting out of range (:class:`ControllerSettings`), or no
            ``distance_scale`` for a model without a mean neighbour distance; malformed joint
            limits; ``obstacles`` that do not fit the model.
        TypeError: an old obstacle keyword (``obstacle_options=``: the options are fields of
            :class:`~torchmanifold.Obstacles` now), or an override that is no field of the
            settings.

    Use ``reset(start, goal)`` to plan, then ``step(q, t, dt)`` once per control period:
    ``reset`` raises ``ValueError`` for start and goal states that are not finite
    float32/float64 (B, D) of one dtype and device, or lie outside the joint limits;
    ``step`` raises ``RuntimeError`` before a ``reset`` and ``ValueError`` for states of
    another shape, dtype or device than the goal's, and returns (B, D) joint velocities
    (rad/s for joint states) in their dtype, on their device.
    Per trial it records ``replans`` (B,), and of the last perturbation ``event_time`` (B,),
    ``event_state`` (B, D), ``projection`` (B, D), ``projection_distance`` (B,),
    ``replanned_path`` (B, T, D) (NaN where none); ``initial_path`` (B, T, D) is the first plan;
    ``obstacle_replans`` (B,) the replans for obstacles.
    """

    name = "manifold"

    def __init__(self, model: TangentSpaceModel, settings: ControllerSettings | None = None, *,
                 skill=None, robot=None, geodesic_settings: dict | None = None,
                 projection_settings: dict | None = None, obstacles=None, **overrides):
        reject_old_keywords("ManifoldController", overrides)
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
        self._watch = None if obstacles is None else ObstacleWatch(
            model, obstacles, self.settings.obstacle_inflation)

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
        obstacles = None if self._watch is None else self._watch.for_plan(idx, t)
        return geodesic(self.model, start, goal, num_points=self.settings.num_points,
                        obstacles=obstacles, **self.geodesic_settings)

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
        self._plan_bounds(traj)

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
        if self._watch is not None:
            self._watch.time = float(t)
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
        if self._watch is not None:
            self._check_obstacles(q, t)
        ref, vel = self.reference(t)
        e = ref - q
        # 2. perturbation: project, replan, maybe return first; the one host read of a step,
        # which also catches a NaN/Inf state (its error is not <= the threshold; max keeps NaN)
        radius = s.replan_error * self.scale
        err = torch.linalg.vector_norm(e, dim=-1)                                # (B,)
        worst = float(err) if err.shape[0] == 1 else float(err.amax()) if err.numel() else 0.0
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
    @property
    def has_obstacles(self) -> bool:
        """Whether the controller plans around obstacles."""
        return self._watch is not None

    def update_obstacles(self, obstacles) -> None:
        """Replace the obstacles (:class:`~torchmanifold.Obstacles`, or a callable t ->
        Obstacles); the next step checks the plans against them."""
        if obstacles is None:
            raise ValueError("obstacles: expected obstacles (give a far-away one to clear them)")
        if self._watch is None:
            self._watch = ObstacleWatch(self.model, obstacles, self.settings.obstacle_inflation)
        else:
            self._watch.update(obstacles)

    def obstacles_at(self, t: float):
        """The :class:`~torchmanifold.Obstacles` at time t (None without obstacles)."""
        return None if self._watch is None else self._watch.at(t)

    def required_clearance(self) -> float:
        """The clearance asked for (before ``obstacle_inflation``)."""
        return self._watch.required()

    def clearance_at(self, q: torch.Tensor, t: float) -> torch.Tensor:
        """(B, D) states at time t -> (B,) their clearance from the obstacles of time t
        (points: state units; fk: the robot's task-space distance; all links for a skill)."""
        return self._watch.clearance_at(q, t)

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
        self._steps += 1
        self._watch.time = t
        if (self._steps - 1) % self.settings.obstacle_check_every:
            return
        bad = self._watch.blocked(self._remaining_path(q, t), t) & ~self.returning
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


__all__ = ["ManifoldController"]
