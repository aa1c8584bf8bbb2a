"""What the viewer animates: motions of B queries over T frames (a plan's paths, a rollout's
executed states), each with an optional baseline, read from the library's results.

Shapes: B queries, T frames (waypoints or recorded states), D (= J) joints, m task dimensions.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

BASELINES = ("straight", "initial", "unconstrained", "oracle", None)


def _array(name: str, x, dim: int | None = None) -> np.ndarray:
    if torch.is_tensor(x):
        x = x.detach().cpu().double().numpy()
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a tensor or array of joint states, got "
                        f"{type(x).__name__}") from None
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[1] < 1:
        raise ValueError(f"{name}: expected (B, T, D) paths or one (T, D) path, got shape "
                         f"{a.shape}")
    if dim is not None and a.shape[2] != dim:
        raise ValueError(f"{name}: expected paths of D={dim} joints (the robot's), got D="
                         f"{a.shape[2]}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: paths must be finite (NaN or Inf found)")
    return a


@dataclass(frozen=True, eq=False)
class Motion:
    """B animated motions of T frames.

    Attributes:
        name: label in the viewer (``"geodesic"``, ``"rollout"``, ...).
        paths: (B, T, D) float64 joint states.
        baseline: (B, T, D) the baseline drawn beside them (a ghost robot and its tip trace), or
            None; baseline_name: its label.
        times: (T,) seconds of the frames (a rollout's), or None (waypoints).
        push: rollout only: (start, end) frame indices of the push, or None.
        push_states: rollout only: (B, 2, D) the state just before the push and the pushed
            state (the rollout's ``pushed``), or None.
        labels: (B,) per-query text for the viewer's query list.
    """

    name: str
    paths: np.ndarray
    baseline: np.ndarray | None = None
    baseline_name: str = ""
    times: np.ndarray | None = None
    push: tuple[int, int] | None = None
    push_states: np.ndarray | None = None
    labels: tuple[str, ...] = field(default=())

    @property
    def num_queries(self) -> int:
        return self.paths.shape[0]

    @property
    def num_frames(self) -> int:
        return self.paths.shape[1]


def straight_line(paths: np.ndarray) -> np.ndarray:
    """(B, T, D): the joint-space straight lines from paths[:, 0] to paths[:, -1], T points."""
    s = np.linspace(0.0, 1.0, paths.shape[1])[None, :, None]
    return paths[:, :1] + s * (paths[:, -1:] - paths[:, :1])


def oracle_states(skill, paths: np.ndarray) -> np.ndarray:
    """(B, T, D): the oracle's optimum for the task point of every waypoint of (B, T, D)
    paths (``skill.solve``, seeded), the waypoint itself where the oracle finds none."""
    flat = torch.as_tensor(paths.reshape(-1, paths.shape[-1]), dtype=torch.float64)
    sol = skill.solve(skill.task(flat).detach(), generator=torch.Generator().manual_seed(0),
                      warn_ties=False)
    q = torch.where(sol.ok[:, None], sol.q, flat)
    return q.numpy().reshape(paths.shape)


def plan_motion(result, dof: int, baseline: str | None = "straight", name: str = "geodesic",
                skill=None) -> Motion:
    """The motion of a plan.

    Args:
        result: a :class:`~torchmanifold.GeodesicResult` (or its constrained subclass), or
            (B, T, D) / (T, D) paths.
        dof: the robot's joints (D).
        baseline: ``"straight"`` (the joint-space straight line between each path's ends),
            ``"initial"`` (the result's initial path, Algorithm 1), ``"unconstrained"`` (a
            constrained result's plain geodesic), ``"oracle"`` (the oracle's optimum at each
            waypoint's task point: how far the plan is from the skill's optimal states; needs
            ``skill``) or None.
        name: the motion's label.
        skill: the :class:`~torchmanifold.Skill` of the plan (for ``"oracle"``).

    Raises:
        ValueError: naming ``result`` (shape, D, non-finite) or ``baseline`` (unknown, or not
            held by the result).
    """
    if baseline not in BASELINES:
        raise ValueError(f"baseline: expected one of {BASELINES}, got {baseline!r}")
    paths = _array("result", getattr(result, "path", result), dof)
    base = None
    if baseline == "straight":
        base = straight_line(paths)
    elif baseline == "oracle":
        if skill is None or not hasattr(skill, "solve"):
            raise ValueError("baseline: 'oracle' needs skill=, the plan's tm.Skill (its oracle "
                             f"solves each waypoint's task point), got {skill!r}")
        base = oracle_states(skill, paths)
    elif baseline is not None:
        held = getattr(result, baseline, None)
        if held is None:
            raise ValueError(f"baseline: {baseline!r} needs a result that holds it (a "
                             f"{'GeodesicResult' if baseline == 'initial' else 'ConstrainedGeodesicResult'}"
                             f"), got {type(result).__name__}")
        base = _array(f"result.{baseline}", held, dof)
    labels = []
    for i in range(paths.shape[0]):
        text = f"query {i}"
        conv = getattr(result, "converged", None)
        if conv is not None:
            text += "" if bool(conv[i]) else " (not converged)"
        labels.append(text)
    return Motion(name, paths, base, {"straight": "straight line in joint space",
                                      "oracle": "the oracle's optima at the waypoints"}.get(
        baseline or "", baseline or ""), labels=tuple(labels))


def rollout_motion(result, dof: int, name: str = "rollout") -> Motion:
    """The motion of a controller rollout (:func:`torchmanifold.rollout`'s
    :class:`~torchmanifold.RolloutResult`): its executed states over its recorded times, the
    push's frames, and each trial's outcome in its label.

    Raises:
        TypeError: ``result`` is not a rollout result.
    """
    if not hasattr(result, "states") or not hasattr(result, "times"):
        raise TypeError(f"rollout_result: expected a tm.RolloutResult (tm.rollout's result), got "
                        f"{type(result).__name__}")
    states = _array("rollout_result.states", result.states, dof)
    times = np.asarray(torch.as_tensor(result.times).detach().cpu().double().numpy())
    push = push_states = None
    if int(result.perturbed_index) >= 0:
        a = int(result.perturbed_index)
        end = int(result.released_index) if int(result.released_index) >= a else a
        push = (a, min(end, states.shape[1] - 1))
        pushed = _array("rollout_result.pushed", result.pushed[:, None], dof)[:, 0] \
            if result.pushed is not None and bool(torch.isfinite(torch.as_tensor(
                result.pushed)).all()) else states[:, push[1]]
        push_states = np.stack([states[:, max(a - 1, 0)], pushed], 1)
    labels = []
    for i in range(states.shape[0]):
        ok = "reached" if bool(result.reached[i]) else "not reached"
        labels.append(f"trial {i} ({ok}, error {float(result.final_error[i]):.3g})")
    return Motion(name, states, None, "", times, push, push_states, tuple(labels))
