"""GMM/GMR on [x, ẋ] (§VIII-A, Gribovskaya et al. 2010) with the ``gmr`` package: the paper's
imitation-learning baseline.

A Gaussian mixture of K = 5 components (the paper's) is fitted to the joint samples [x, ẋ] of the
demonstrations; Gaussian mixture regression E[ẋ | x] is the learnt dynamics. A motion is generated
by integrating it from the start (explicit Euler with the demonstrations' sampling period) until
every query has come within a tolerance of the goal or the time limit has passed. All queries
step together: each step is one ``GMM.predict`` call on the (B, D) current states.

A new goal is not part of the model (its attractor is where the demonstrations ended). As the
paper suggests, the model is translated with the goal: ẋ = f(x − (g' − g)) — the start stays
where it was and is then off the translated model by the goal offset.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .._checks import as_float_tensor, check_finite, check_states
from .._extras import require


@dataclass(frozen=True)
class GMRSettings:
    """Settings of :class:`GMRBaseline`.

    Attributes:
        num_components: K Gaussians (5 in the paper).
        time_limit: integrate at most this many times the demonstrations' duration.
        stop_tol: a query stops when within stop_tol of its goal (data units; None: never early).
        n_iter: EM iterations at most.
        seed: EM's random initialisation.
    """

    num_components: int = 5
    time_limit: float = 2.0
    stop_tol: float | None = None
    n_iter: int = 100
    seed: int = 0


@dataclass
class GMRRollout:
    """Integrated motions.

    Attributes:
        trajectory: (B, T, D) states, T = steps + 1 (a query that stopped early repeats its last
            state).
        steps: (B,) steps taken before stopping (the time limit for queries that never stopped).
        reached: (B,) bool, came within stop_tol of the goal.
        seconds: wall time of the rollout.
    """

    trajectory: np.ndarray
    steps: np.ndarray
    reached: np.ndarray
    seconds: float


class GMRBaseline:
    """GMM/GMR dynamics learnt from demonstrations.

    Args:
        demonstrations: (S, N, D) positions sampled every dt.
        dt: sampling period.
        settings: :class:`GMRSettings`.
    """

    def __init__(self, demonstrations, dt: float, settings: GMRSettings = GMRSettings()):
        GMM = require("gmr", "the GMM/GMR baseline").GMM

        demos = check_finite("demonstrations", as_float_tensor("demonstrations", demonstrations,
                                                               dtype=None)).double().numpy()
        if demos.ndim != 3 or demos.shape[1] < 3:
            raise ValueError(f"demonstrations: expected shape (S, N, D) with N >= 3, "
                             f"got {demos.shape}")
        if not dt > 0:
            raise ValueError(f"dt: expected a positive sampling period, got {dt!r}")
        if not isinstance(settings.num_components, int) or settings.num_components < 1:
            raise ValueError(f"num_components: expected a positive integer, "
                             f"got {settings.num_components!r}")
        self.settings = settings
        self.dt = float(dt)
        self.dim = demos.shape[-1]
        self.duration = (demos.shape[1] - 1) * self.dt
        self.goal = demos[:, -1].mean(0)
        vel = np.gradient(demos, self.dt, axis=1)                        # (S, N, D)
        samples = np.concatenate([demos, vel], -1).reshape(-1, 2 * self.dim)
        started = time.perf_counter()
        self.gmm = GMM(n_components=settings.num_components,
                       random_state=np.random.RandomState(settings.seed))
        self.gmm.from_samples(samples, n_iter=settings.n_iter)
        self.train_seconds = time.perf_counter() - started
        self._inputs = np.arange(self.dim)

    def velocity(self, x: np.ndarray) -> np.ndarray:
        """E[ẋ | x]: (B, D) -> (B, D)."""
        return self.gmm.predict(self._inputs, x)

    def rollout(self, start, goal=None) -> GMRRollout:
        """Integrate from the starts.

        Args:
            start: (B, D) starts; goal: (B, D) or (D,) goals, None for the demonstrations' goal
                (a different goal translates the model, see the module docstring).

        Returns:
            :class:`GMRRollout`.
        """
        x = self._states("start", start)
        g = self.goal if goal is None else self._states("goal", goal, rows=len(x))
        shift = np.broadcast_to(g - self.goal, x.shape)
        steps_max = int(np.ceil(self.settings.time_limit * self.duration / self.dt))
        tol = self.settings.stop_tol
        started = time.perf_counter()
        out = [x]
        active = np.ones(len(x), dtype=bool)
        steps = np.full(len(x), steps_max)
        for k in range(steps_max):
            nxt = x.copy()
            nxt[active] = x[active] + self.dt * self.velocity(x[active] - shift[active])
            x = nxt
            out.append(x)
            if tol is not None:
                done = active & (np.linalg.norm(x - g, axis=-1) <= tol)
                steps[done] = k + 1
                active &= ~done
                if not active.any():
                    break
        traj = np.stack(out, 1)
        reached = np.linalg.norm(traj[:, -1] - g, axis=-1) <= (tol if tol is not None else 0.0)
        return GMRRollout(traj, steps, reached, time.perf_counter() - started)

    def _states(self, name: str, x, rows: int | None = None) -> np.ndarray:
        t = check_states(name, as_float_tensor(name, x).double(), self.dim).numpy()
        if rows is not None:
            if len(t) == 1:
                t = np.repeat(t, rows, 0)
            elif len(t) != rows:
                raise ValueError(f"{name}: expected {rows} rows like start, got {len(t)}")
        return t


__all__ = ["GMRBaseline", "GMRRollout", "GMRSettings"]
