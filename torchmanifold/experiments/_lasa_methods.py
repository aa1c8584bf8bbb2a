"""The methods of the LASA protocol study (:mod:`.lasa_protocol`), fitted on the same training
demonstrations and reproducing timed motions from the same starts.

Every method is fitted on the training demonstrations (S_train of the 7, each 1000 samples every
dt) and answers ``reproduce(starts)`` with a :class:`Reproduction`: per start the motion's sample
times and positions (the goal is the demonstrations' common end). Methods (:data:`METHODS`):

- ``manifold``: ``tm.fit_manifold`` on 100 points per demonstration evenly spaced by arc length
  (d = 1, K = 20, the temporal graph of :mod:`._lfd`), motions by
  :class:`~torchmanifold.planning.demonstration.DemonstrationPlanner` (its walk), timed from the
  demonstrations' speed at the training states (``speed=``).
- ``manifold_blend``: the same model and planner with ``blend`` = :data:`BLEND` (the unit: a
  width of one demonstrations' spread, not tuned on the held-out demonstrations): per
  training demonstration the walk from its state nearest the start along that demonstration,
  blended by the start's distance to each (:mod:`~torchmanifold.planning.blend`).
- ``gmr``: GMM/GMR on [x, ẋ] indexed by the state (K = 20, :class:`~..baselines.gmr.GMRBaseline`),
  Euler-integrated from the start.
- ``gmr_time``: GMM/GMR on [t, x] indexed by time (K = 10): the regressed mean x̄(t), moved to
  start at the start by an offset that fades linearly to 0 at the end (the goal is kept).
- ``dmp``: a DMP with 50 weights per dimension imitating the training demonstrations' mean (by
  sample index; they all have 1000 samples), run from each start to the goal.
- ``promp``: a ProMP with 20 weights per dimension from the training demonstrations, conditioned
  on the start at t = 0 and the goal at t = 1; its mean.

The baselines learn from the demonstrations subsampled in time to 100 samples (as in
:mod:`._lfd`); every method is run up to 2 × the demonstrations' duration where it integrates.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from .._extras import require
from ..baselines.dmp import DMPBaseline, DMPSettings
from ..baselines.gmr import GMRBaseline, GMRSettings
from ..manifold.fit import fit_manifold
from ..planning.demonstration import DemonstrationPlanner
from ..skills.demonstrations import DemonstrationSkill
from ._lfd import PER_DEMO, TIME_LIMIT, time_subsample

METHODS = ("manifold", "manifold_blend", "gmr", "gmr_time", "dmp", "promp")
KERNELS = {"manifold": 20, "gmr": 20, "gmr_time": 10}
BLEND = 1.0          # manifold_blend: the weights' width, in the demonstrations' spread
DMP_WEIGHTS = 50
PROMP_WEIGHTS = 20


@dataclass
class Reproduction:
    """Timed motions of one method from B starts.

    Attributes:
        times: (B, T) seconds (0 at the start, non-decreasing).
        positions: (B, T, D).
        seconds: wall time of the whole batch.
        reason: per start why the motion stopped (the manifold planner's ``reason``), or None.
    """

    times: np.ndarray
    positions: np.ndarray
    seconds: float
    reason: list | None = None


class Fitted:
    """One method fitted on training demonstrations.

    Args:
        method: a name from :data:`METHODS`.
        demos: (S, N, D) training demonstrations sampled every ``dt``.
        dt: their sampling period; extent: the data's extent (GMR's stop tolerance).
        seed: EM and kernel initialisation.
        quick: fewer EM iterations (the fast-tier test).
    """

    def __init__(self, method: str, demos: np.ndarray, dt: float, extent: float, seed: int = 0,
                 quick: bool = False):
        if method not in METHODS:
            raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
        self.method, self.dt, self.seed = method, float(dt), seed
        self.goal = demos[:, -1].mean(0)
        self.duration = (demos.shape[1] - 1) * dt
        sub = time_subsample(demos, PER_DEMO)
        self.sub_dt = self.duration / (PER_DEMO - 1)
        t0 = time.perf_counter()
        getattr(self, f"_fit_{method}")(demos, sub, extent, 30 if quick else 100)
        self.fit_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ fits
    def _fit_manifold(self, demos, sub, extent, n_iter, blend: float = 0.0):
        skill = DemonstrationSkill(demos, name="train", dt=self.dt)
        data = skill.dataset(per_demo=PER_DEMO)
        self.model = fit_manifold(data, d=1, num_kernels=KERNELS["manifold"], seed=self.seed,
                                  radius=1e-6 * extent)
        self.planner = DemonstrationPlanner(self.model, data, speed=skill.speeds(PER_DEMO),
                                            blend=blend)

    def _fit_manifold_blend(self, demos, sub, extent, n_iter):
        self._fit_manifold(demos, sub, extent, n_iter, blend=BLEND)

    def _fit_gmr(self, demos, sub, extent, n_iter):
        self.gmr = GMRBaseline(sub, self.sub_dt, GMRSettings(
            num_components=KERNELS["gmr"], time_limit=TIME_LIMIT, stop_tol=0.005 * extent,
            n_iter=n_iter, seed=self.seed))

    def _fit_gmr_time(self, demos, sub, extent, n_iter):
        GMM = require("gmr", "the time-indexed GMR baseline").GMM
        t = np.broadcast_to(np.arange(PER_DEMO) * self.sub_dt, sub.shape[:2])[..., None]
        samples = np.concatenate([t, sub], -1).reshape(-1, 1 + sub.shape[-1])
        self.gmm = GMM(n_components=KERNELS["gmr_time"],
                       random_state=np.random.RandomState(self.seed))
        self.gmm.from_samples(samples, n_iter=n_iter)
        self.t_grid = np.arange(PER_DEMO) * self.sub_dt
        self.mean = self.gmm.predict(np.array([0]), self.t_grid[:, None])       # (T, D)

    def _fit_dmp(self, demos, sub, extent, n_iter):
        self.dmp = DMPBaseline(sub.mean(0), self.sub_dt,
                               DMPSettings(n_weights_per_dim=DMP_WEIGHTS, time_limit=1.0))

    def _fit_promp(self, demos, sub, extent, n_iter):
        ProMP = require("movement_primitives.promp", "the ProMP baseline").ProMP
        self.t_grid = np.linspace(0.0, 1.0, PER_DEMO)
        self.promp = ProMP(n_dims=sub.shape[-1], n_weights_per_dim=PROMP_WEIGHTS)
        self.promp.imitate(np.tile(self.t_grid, (len(sub), 1)), sub.copy())

    # ------------------------------------------------------------------ reproductions
    def reproduce(self, starts: np.ndarray) -> Reproduction:
        """Timed motions from (B, D) starts to the goal."""
        t0 = time.perf_counter()
        times, pos, reason = getattr(self, f"_run_{self.method}")(np.asarray(starts, float))
        return Reproduction(times, pos, time.perf_counter() - t0, reason)

    def _run_manifold(self, starts):
        gen = self.planner.from_start(torch.as_tensor(starts), torch.as_tensor(self.goal))
        timed = gen.timed
        return timed.times.numpy(), timed.path.numpy(), list(gen.reason)

    _run_manifold_blend = _run_manifold

    def _run_gmr(self, starts):
        pos = self.gmr.rollout(starts, self.goal).trajectory
        return np.broadcast_to(np.arange(pos.shape[1]) * self.sub_dt, pos.shape[:2]), pos, None

    def _run_gmr_time(self, starts):
        fade = (1.0 - self.t_grid / self.t_grid[-1])[None, :, None]
        pos = self.mean[None] + fade * (starts - self.mean[0])[:, None]
        return np.broadcast_to(self.t_grid, pos.shape[:2]), pos, None

    def _run_dmp(self, starts):
        pos = self.dmp.rollout(starts, self.goal).trajectory
        return np.broadcast_to(np.arange(pos.shape[1]) * self.sub_dt, pos.shape[:2]), pos, None

    def _run_promp(self, starts):
        out = []
        for s in starts:
            p = self.promp.condition_position(s, y_cov=np.eye(len(s)) * 1e-6, t=0.0)
            p = p.condition_position(self.goal, y_cov=np.eye(len(s)) * 1e-6, t=1.0)
            out.append(p.mean_trajectory(self.t_grid))
        pos = np.stack(out)
        return np.broadcast_to(self.t_grid * self.duration, pos.shape[:2]), pos, None


def fit_all(demos: np.ndarray, dt: float, extent: float, methods=METHODS, seed: int = 0,
            quick: bool = False) -> dict:
    """method -> :class:`Fitted`, each on the same training demonstrations."""
    return {m: Fitted(m, demos, dt, extent, seed, quick) for m in methods}


__all__ = ["BLEND", "DMP_WEIGHTS", "Fitted", "KERNELS", "METHODS", "PROMP_WEIGHTS", "Reproduction",
           "fit_all"]
