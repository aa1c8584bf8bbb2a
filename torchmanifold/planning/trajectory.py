"""Paths as trajectories: arc length, resampling, and a time parameterisation for a controller.

A path is a (B, T, D) batch of waypoint sequences. :func:`resample_path` places T' waypoints
evenly by arc length along the polyline; :func:`time_parameterise` gives it a duration with a
minimum-jerk timing law s(t) (zero velocity and acceleration at both ends), so that a controller
can ask for the reference state and velocity at any time; :func:`timed_path` gives every waypoint
its own time instead (piecewise-linear in time, e.g. timed from demonstrations' speed).
"""
from __future__ import annotations

import math

import bisect
from dataclasses import dataclass

import torch

from .._device import branches_on_data

from .._checks import check_finite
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

    With ``times`` None (:func:`time_parameterise`) the reference at time t is the point at arc-length fraction σ(t/duration) of the polyline
    (the minimum-jerk law), so per segment i it is a linear function of σ: q = a_i + σ b_i and
    q̇ = b_i dσ/dt. The coefficients (a_i, b_i) and the segments' ends in σ are computed once per
    trajectory (:meth:`_table`), so that evaluating the reference — every control period — is a
    search for the segment and one multiply-add. With ``times`` (:func:`timed_path`) waypoint i
    is reached at times[:, i] and the motion is linear in time on each segment: q = a_i + t b_i,
    q̇ = b_i (zero before 0 and from the duration on).

    Attributes:
        path: (B, T, D) waypoints.
        duration: (B,) seconds from the first waypoint to the last.
        cumulative: (B, T) arc length at each waypoint.
        host_duration: the duration as a Python float when it is the same for every path (then
            :meth:`state_at` of a Python float time computes the timing law on the host, with no
            tensor operation); None otherwise (and always with ``times``).
        times: (B, T) the time of every waypoint (0 at the first, non-decreasing, the duration
            at the last), or None for the minimum-jerk law.

    Made by :func:`time_parameterise` or :func:`timed_path`. :meth:`at` raises ``ValueError`` for times that are not
    a scalar, (B,) or (B, S); :meth:`sample` for ``num_samples`` < 2.
    """

    path: torch.Tensor
    duration: torch.Tensor
    cumulative: torch.Tensor
    host_duration: float | None = None
    times: torch.Tensor | None = None

    @property
    def length(self) -> torch.Tensor:
        """(B,) arc length."""
        return self.cumulative[:, -1]

    def _table(self):
        """Per-segment constants, computed once per trajectory: ((B, T−2) the inner waypoints'
        arc-length fractions σ_i (the segments' ends), (B, T−1, 2D) rows [a_i, b_i] with
        q = a_i + σ b_i on segment i, (5, 2) the timing law's monomial coefficients, (B, 1)
        1 / duration)."""
        table = self.__dict__.get("_at_table")
        if table is None and self.times is not None:
            path, times = self.path, self.times
            span = (times[:, 1:] - times[:, :-1]).clamp_min(torch.finfo(path.dtype).tiny)
            slope = (path[:, 1:] - path[:, :-1]) / span[..., None]                # dq/dt
            offset = path[:, :-1] - times[:, :-1, None] * slope
            table = (times[:, 1:-1].contiguous(), torch.cat([offset, slope], -1), None,
                     (1.0 / self.duration)[:, None])
            self.__dict__["_at_table"] = table
        elif table is None:
            path, cum = self.path, self.cumulative
            tiny = torch.finfo(path.dtype).tiny
            length = cum[:, -1:].clamp_min(tiny)                                 # (B, 1)
            seg = (cum[:, 1:] - cum[:, :-1]).clamp_min(tiny)                     # (B, T−1)
            # dq/dσ on each segment: its chord over its share of the arc (0 for a repeated point)
            slope = (path[:, 1:] - path[:, :-1]) * (length / seg)[..., None]
            frac = cum / length                                                  # σ_i (B, T)
            offset = path[:, :-1] - frac[:, :-1, None] * slope
            rows = torch.cat([offset, slope], -1)
            # σ = 10τ³ − 15τ⁴ + 6τ⁵ and dσ/dτ = 30τ² − 60τ³ + 30τ⁴ on the powers τ … τ⁵
            law = torch.tensor([[0.0, 0.0], [0.0, 30.0], [10.0, -60.0], [-15.0, 30.0],
                                [6.0, 0.0]], dtype=path.dtype, device=path.device)
            table = (frac[:, 1:-1].contiguous(), rows, law, (1.0 / self.duration)[:, None])
            self.__dict__["_at_table"] = table
        return table

    def _host_table(self) -> tuple[list[float], list[tuple[torch.Tensor, torch.Tensor]]]:
        """For a one-path trajectory on the CPU, which finds its segment by bisection on the
        host: (its inner σ_i as Python floats, per segment the (1, D) views (a_i, b_i));
        computed once."""
        host = self.__dict__.get("_host")
        if host is None:
            fractions, rows, _, _ = self._table()
            offset, slope = rows.chunk(2, -1)
            host = (fractions[0].tolist(),
                    [(offset[:, i], slope[:, i]) for i in range(rows.shape[1])])
            self.__dict__["_host"] = host
        return host

    def _evaluate(self, sigma: torch.Tensor, rate: torch.Tensor):
        """States and velocities at arc-length fractions sigma (B, S) moving at rate dσ/dt
        (B, S): ((B, S, D), (B, S, D))."""
        fractions, rows, _, _ = self._table()
        idx = torch.searchsorted(fractions, sigma, right=True)         # the segment at σ
        row = rows.gather(1, idx[..., None].expand(-1, -1, rows.shape[-1]))
        offset, slope = row.chunk(2, -1)
        return torch.addcmul(offset, sigma[..., None], slope), slope * rate[..., None]

    def at(self, t) -> tuple[torch.Tensor, torch.Tensor]:
        """Reference state and velocity at time t (held at the ends outside [0, duration]).

        Args:
            t: a scalar, (B,) or (B, S) times in seconds.

        Returns:
            ((B, S, D) states, (B, S, D) velocities); S = 1 for a scalar or (B,) t.
        """
        if isinstance(t, (int, float)) and not isinstance(t, bool) \
                and self.host_duration is not None:
            ref, vel = self.state_at(t)
            return ref[:, None], vel[:, None]
        t = torch.as_tensor(t, dtype=self.path.dtype, device=self.path.device)
        if t.dim() == 0:
            t = t.expand(self.path.shape[0])
        if t.dim() == 1:
            t = t[:, None]
        if t.dim() != 2 or t.shape[0] != self.path.shape[0]:
            raise ValueError(f"t: expected a scalar, (B,) or (B, S) times with B = "
                             f"{self.path.shape[0]}, got shape {tuple(t.shape)}")
        _, _, law, inv_duration = self._table()
        if self.times is not None:                      # piecewise linear in time
            inside = ((t > 0) & (t < self.duration[:, None]))[..., None]
            clamped = torch.minimum(t.clamp_min(0.0), self.duration[:, None]).contiguous()
            ref, vel = self._evaluate(clamped, torch.ones_like(clamped))
            return ref, torch.where(inside, vel, 0.0)
        tau = (t * inv_duration).clamp(0.0, 1.0)
        # (σ, dσ/dτ) for all times in one product (dσ/dτ = 0 at both ends)
        timing = tau[..., None].expand(*tau.shape, 5).cumprod(-1) @ law
        sigma, rate = timing.unbind(-1)                                  # (B, S) each
        return self._evaluate(sigma.contiguous(), rate * inv_duration)

    def state_at(self, t) -> tuple[torch.Tensor, torch.Tensor]:
        """Reference states and velocities of all paths at one time (a controller's period).

        Args:
            t: a Python float (the same time for every path), or (B,) times.

        Returns:
            ((B, D) states, (B, D) velocities).
        """
        duration = self.host_duration
        if duration is None or not isinstance(t, (int, float)) or isinstance(t, bool):
            ref, vel = self.at(t if isinstance(t, torch.Tensor) else float(t))
            return ref[:, 0], vel[:, 0]
        tau = min(max(t / duration, 0.0), 1.0)                 # the timing law on the host
        sigma = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        rate = 30.0 * tau * tau * (1.0 - tau) ** 2 / duration
        path = self.path
        if path.shape[0] == 1 and branches_on_data(path):     # one path: bisect on the host
            fractions, segments = self._host_table()
            offset, slope = segments[bisect.bisect_right(fractions, sigma)]
            return torch.add(offset, slope, alpha=sigma), slope * rate
        b = path.shape[0]
        ref, vel = self._evaluate(torch.full((b, 1), sigma, dtype=path.dtype, device=path.device),
                                  torch.full((b, 1), rate, dtype=path.dtype, device=path.device))
        return ref[:, 0], vel[:, 0]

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


def timed_path(path: torch.Tensor, times: torch.Tensor) -> Trajectory:
    """A path whose waypoints are reached at given times (linear in time between them).

    Args:
        path: (B, T, D) waypoints.
        times: (B, T) seconds, 0 at the first waypoint, non-decreasing, a positive last time.

    Returns:
        Trajectory with ``times`` set (in the path's dtype, on its device): ``at(t)`` is the
        waypoint state at its time, linear in between, held at the ends.

    Raises:
        ValueError: a bad ``path`` (as :func:`time_parameterise`) or ``times`` not finite of
            shape (B, T), not starting at 0, decreasing, or ending at 0.
    """
    path = check_path("path", path)
    times = torch.as_tensor(times, dtype=path.dtype, device=path.device)
    if times.shape != path.shape[:2]:
        raise ValueError(f"times: expected shape {tuple(path.shape[:2])}, got {tuple(times.shape)}")
    check_finite("times", times)
    if not (bool((times[:, 0] == 0).all()) and bool((times[:, 1:] >= times[:, :-1]).all())
            and bool((times[:, -1] > 0).all())):
        raise ValueError("times: expected non-decreasing seconds from 0 with a positive last time")
    return Trajectory(path, times[:, -1].clone(), cumulative_length(path), None, times.clone())


def time_parameterise(path: torch.Tensor, duration) -> Trajectory:
    """Give each path a duration with a minimum-jerk timing law along its arc length.

    Args:
        path: (B, T, D) waypoints.
        duration: seconds, a positive scalar or (B,).

    Returns:
        Trajectory: the timed paths, in the path's dtype, on its device; ``traj.at(t)`` is the
        reference state and velocity at time t: the first waypoint at t <= 0, the last at
        t >= duration, zero velocity at both ends, and states on the path's polyline between.

    Raises:
        ValueError: ``path`` not a finite float32/float64 (B, T, D) tensor with T >= 2, or
            ``duration`` not a positive finite scalar or (B,).
    """
    path = check_path("path", path)
    if isinstance(duration, (int, float)) and not isinstance(duration, bool):
        host = float(duration)       # checked on the host: no read of a tensor
        if not (math.isfinite(host) and host > 0):
            raise ValueError(f"duration: expected a positive scalar or ({path.shape[0]},) "
                             f"positive seconds, got {duration!r}")
        return Trajectory(path, torch.full((path.shape[0],), host, dtype=path.dtype,
                                           device=path.device), cumulative_length(path), host)
    duration = torch.as_tensor(duration, dtype=path.dtype, device=path.device)
    if duration.dim() == 0:
        duration = duration.expand(path.shape[0])
    if duration.shape != (path.shape[0],) or not bool((duration > 0).all()) \
            or not bool(torch.isfinite(duration).all()):
        raise ValueError(f"duration: expected a positive scalar or ({path.shape[0]},) positive "
                         f"seconds, got {duration.tolist()}")
    return Trajectory(path, duration.clone(), cumulative_length(path))


__all__ = ["Trajectory", "check_path", "cumulative_length", "minimum_jerk", "path_length",
           "resample_path", "segment_lengths", "time_parameterise", "timed_path"]
