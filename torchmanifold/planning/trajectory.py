"""Paths as trajectories: arc length, resampling, and a time parameterisation for a controller.

A path is a (B, T, D) batch of waypoint sequences. :func:`resample_path` places T' waypoints
evenly by arc length along the polyline; :func:`time_parameterise` gives it a duration with a
minimum-jerk timing law s(t) (zero velocity and acceleration at both ends), so that a controller
can ask for the reference state and velocity at any time.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .._paths import (check_path, cumulative_length, locate, path_length, resample_path,
                      segment_lengths)


def minimum_jerk(tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The quintic timing law σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1] and its derivative dσ/dτ."""
    tau = tau.clamp(0.0, 1.0)
    return (tau ** 3 * (10 - 15 * tau + 6 * tau ** 2),
            30 * tau ** 2 * (1 - tau) ** 2)


@dataclass
class Trajectory:
    """A path with a duration: reference states and velocities at any time.

    Attributes:
        path: (B, T, D) waypoints.
        duration: (B,) seconds from the first waypoint to the last.
        cumulative: (B, T) arc length at each waypoint.
    """

    path: torch.Tensor
    duration: torch.Tensor
    cumulative: torch.Tensor

    @property
    def length(self) -> torch.Tensor:
        """(B,) arc length."""
        return self.cumulative[:, -1]

    def at(self, t) -> tuple[torch.Tensor, torch.Tensor]:
        """Reference state and velocity at time t (held at the ends outside [0, duration]).

        Args:
            t: a scalar, (B,) or (B, S) times in seconds.

        Returns:
            ((B, S, D) states, (B, S, D) velocities); S = 1 for a scalar or (B,) t.
        """
        t = torch.as_tensor(t, dtype=self.path.dtype, device=self.path.device)
        if t.dim() == 0:
            t = t.expand(self.path.shape[0])
        if t.dim() == 1:
            t = t[:, None]
        if t.dim() != 2 or t.shape[0] != self.path.shape[0]:
            raise ValueError(f"t: expected a scalar, (B,) or (B, S) times with B = "
                             f"{self.path.shape[0]}, got shape {tuple(t.shape)}")
        duration = self.duration[:, None]
        tau = t / duration
        sigma, dsigma = minimum_jerk(tau)
        inside = ((tau > 0) & (tau < 1)).to(t.dtype)
        s = sigma * self.length[:, None]                                  # (B, S)
        w, p0, p1 = locate(self.path, self.cumulative, s)
        chord = p1 - p0
        states = p0 + w[..., None] * chord
        # velocity = unit tangent of the segment at s × ds/dt
        unit = chord / chord.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(t.dtype).tiny)
        speed = dsigma * self.length[:, None] / duration * inside
        return states, unit * speed[..., None]

    def sample(self, num_samples: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """States and velocities at evenly spaced times.

        Returns:
            ((B, S) times, (B, S, D) states, (B, S, D) velocities).
        """
        if not isinstance(num_samples, int) or num_samples < 2:
            raise ValueError(f"num_samples: expected an integer >= 2, got {num_samples!r}")
        frac = torch.linspace(0.0, 1.0, num_samples, dtype=self.path.dtype,
                              device=self.path.device)
        times = self.duration[:, None] * frac
        states, velocities = self.at(times)
        return times, states, velocities


def time_parameterise(path: torch.Tensor, duration) -> Trajectory:
    """Give each path a duration with a minimum-jerk timing law along its arc length.

    Args:
        path: (B, T, D) waypoints.
        duration: seconds, a positive scalar or (B,).

    Returns:
        A :class:`Trajectory`; ``traj.at(t)`` is the reference state and velocity at time t,
        starting and ending at rest.
    """
    path = check_path("path", path)
    duration = torch.as_tensor(duration, dtype=path.dtype, device=path.device)
    if duration.dim() == 0:
        duration = duration.expand(path.shape[0])
    if duration.shape != (path.shape[0],) or not bool((duration > 0).all()) \
            or not bool(torch.isfinite(duration).all()):
        raise ValueError(f"duration: expected a positive scalar or ({path.shape[0]},) positive "
                         f"seconds, got {duration.tolist()}")
    return Trajectory(path, duration.clone(), cumulative_length(path))


__all__ = ["Trajectory", "check_path", "cumulative_length", "minimum_jerk", "path_length",
           "resample_path", "segment_lengths", "time_parameterise"]
