"""Paths as trajectories: arc length, resampling, and a time parameterisation for a controller.

A path is a (B, T, D) batch of waypoint sequences. :func:`resample_path` places T' waypoints
evenly by arc length along the polyline; :func:`time_parameterise` gives it a duration with a
minimum-jerk timing law s(t) (zero velocity and acceleration at both ends), so that a controller
can ask for the reference state and velocity at any time.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .._paths import (check_path, cumulative_length, path_length, resample_path,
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

    def _table(self):
        """Per-segment constants of :meth:`at`, computed once per trajectory (a controller asks
        for the reference every control period): ((B, T−2) inner arc lengths, (B, T−1, 3D+2)
        rows [start point, chord, unit chord, start arc length, length], (5, 2) the timing
        law's monomial coefficients, (B, 2) [arc length, arc length / duration])."""
        table = self.__dict__.get("_at_table")
        if table is None:
            path, cum = self.path, self.cumulative
            p0, chord = path[:, :-1], path[:, 1:] - path[:, :-1]
            seg = (cum[:, 1:] - cum[:, :-1]).clamp_min(torch.finfo(path.dtype).tiny)
            unit = chord / chord.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(path.dtype).tiny)
            rows = torch.cat([p0, chord, unit, cum[:, :-1, None], seg[..., None]], -1)
            # σ = 10τ³ − 15τ⁴ + 6τ⁵ and dσ/dτ = 30τ² − 60τ³ + 30τ⁴ on the powers τ … τ⁵
            law = torch.tensor([[0.0, 0.0], [0.0, 30.0], [10.0, -60.0], [-15.0, 30.0],
                                [6.0, 0.0]], dtype=path.dtype, device=path.device)
            scale = torch.stack([self.length, self.length / self.duration], -1)
            table = (cum[:, 1:-1].contiguous(), rows, law, scale, 1.0 / self.duration)
            self.__dict__["_at_table"] = table
        return table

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
        inner, rows, law, scale, inv_duration = self._table()
        tau = (t * inv_duration[:, None]).clamp(0.0, 1.0)
        # (σ L, dσ/dτ L / duration) for all times in one product (dσ/dτ = 0 at both ends)
        timing = (tau[..., None].expand(*tau.shape, 5).cumprod(-1) @ law) * scale[:, None]
        s, speed = timing.unbind(-1)                                    # (B, S) each
        idx = torch.searchsorted(inner, s.contiguous(), right=True)      # the segment at s
        dim = self.path.shape[-1]
        row = rows.gather(1, idx[..., None].expand(-1, -1, 3 * dim + 2))  # (B, S, 3D+2)
        p0, chord, unit, start, seg = row.split([dim, dim, dim, 1, 1], -1)
        w = ((s[..., None] - start) / seg).clamp(0.0, 1.0)
        return p0 + w * chord, unit * speed[..., None]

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
