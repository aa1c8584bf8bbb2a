"""Dynamic movement primitives with ``movement-primitives`` (DMP; Ijspeert et al. 2013): the
imitation baseline that retargets by construction — a new start and a new goal are parameters.

One DMP (10 weights per dimension) imitates one demonstration — the one whose start the new
starts are placed around — and is run open loop from each new start to each goal over the
demonstration's duration.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .._checks import as_float_tensor, check_finite, check_states
from .._extras import require


@dataclass(frozen=True)
class DMPSettings:
    """Settings of :class:`DMPBaseline`.

    Attributes:
        n_weights_per_dim: basis functions of the forcing term per dimension.
        time_limit: run for this many times the demonstration's duration (the DMP's own
            duration is the demonstration's; beyond it the transformation system settles).
    """

    n_weights_per_dim: int = 10
    time_limit: float = 2.0


@dataclass
class DMPRollout:
    """trajectory: (B, T, D); seconds: wall time of the rollouts."""

    trajectory: np.ndarray
    seconds: float


class DMPBaseline:
    """A DMP imitating one demonstration.

    Args:
        demonstration: (N, D) positions sampled every dt.
        dt: sampling period.
        settings: :class:`DMPSettings`.
    """

    def __init__(self, demonstration, dt: float, settings: DMPSettings = DMPSettings()):
        DMP = require("movement_primitives.dmp", "the DMP baseline").DMP

        demo = check_finite("demonstration", as_float_tensor("demonstration", demonstration)
                            ).double().numpy()
        if demo.ndim != 2 or demo.shape[0] < 3:
            raise ValueError(f"demonstration: expected shape (N, D) with N >= 3, got {demo.shape}")
        if not dt > 0:
            raise ValueError(f"dt: expected a positive sampling period, got {dt!r}")
        self.settings = settings
        self.dim = demo.shape[1]
        self.dt = float(dt)
        self.duration = (demo.shape[0] - 1) * self.dt
        self.start, self.goal = demo[0].copy(), demo[-1].copy()
        t = np.arange(demo.shape[0]) * self.dt
        started = time.perf_counter()
        self.dmp = DMP(n_dims=self.dim, execution_time=self.duration,
                       dt=self.dt, n_weights_per_dim=settings.n_weights_per_dim)
        self.dmp.imitate(t, demo)
        self.train_seconds = time.perf_counter() - started

    def rollout(self, start=None, goal=None) -> DMPRollout:
        """Run the DMP from each start to each goal.

        Args:
            start: (B, D) starts (None: the demonstration's); goal: (B, D) or (D,) goals (None:
                the demonstration's). At least one is (B, D).

        Returns:
            :class:`DMPRollout`.
        """
        s = self._states("start", start)
        g = self._states("goal", goal)
        b = max(len(s), len(g))
        s, g = np.broadcast_to(s, (b, self.dim)), np.broadcast_to(g, (b, self.dim))
        started = time.perf_counter()
        paths = []
        for i in range(b):       # the library runs one DMP at a time
            self.dmp.configure(start_y=s[i], goal_y=g[i])
            paths.append(self.dmp.open_loop(run_t=self.duration * self.settings.time_limit)[1])
        n = min(len(p) for p in paths)
        return DMPRollout(np.stack([p[:n] for p in paths]), time.perf_counter() - started)

    def _states(self, name: str, x) -> np.ndarray:
        if x is None:
            return (self.start if name == "start" else self.goal)[None]
        return check_states(name, as_float_tensor(name, x).double(), self.dim).numpy()


__all__ = ["DMPBaseline", "DMPRollout", "DMPSettings"]
