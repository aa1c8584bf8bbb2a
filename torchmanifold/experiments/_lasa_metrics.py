"""The LfD community's metrics of a reproduction against a demonstration (:mod:`.lasa_protocol`).

Shape metrics compare the two curves each resampled to :data:`RESAMPLE` points evenly spaced by
arc length (so the speed along them does not matter, only the path), with ``similaritymeasures``:

- ``dtw``: the dynamic-time-warping distance (the sum of the aligned points' Euclidean
  distances, ``similaritymeasures.dtw``), and ``dtw_per_point`` = dtw / :data:`RESAMPLE`;
- ``frechet``: the discrete Fréchet distance;
- ``area``: the area between the curves (``similaritymeasures.area_between_two_curves``).

``end_error`` is the distance of the reproduction's last state to the goal. ``velocity_rmse``
compares the timed curves: both are sampled every ``dt`` (the demonstration's period) up to the
longer duration (a finished motion rests at its end), velocities by central differences, and the
root mean square of the velocity difference's norm is taken over the samples.
"""
from __future__ import annotations

import numpy as np
import torch

from .._extras import require
from .._paths import resample_path

RESAMPLE = 100


def arc_resample(curve: np.ndarray, num: int = RESAMPLE) -> np.ndarray:
    """(T, D) -> (num, D) evenly spaced by arc length."""
    c = torch.as_tensor(np.ascontiguousarray(curve, dtype=np.float64))[None]
    return resample_path(c, num)[0].numpy()


def shape_metrics(curve: np.ndarray, reference: np.ndarray) -> dict:
    """DTW, DTW per point, discrete Fréchet distance and area between two (T, D), (N, D) curves
    (see the module docstring)."""
    sm = require("similaritymeasures", "the LASA protocol's metrics")
    a, b = arc_resample(curve), arc_resample(reference)
    dtw = float(sm.dtw(a, b)[0])
    return {"dtw": dtw, "dtw_per_point": dtw / RESAMPLE, "frechet": float(sm.frechet_dist(a, b)),
            "area": float(sm.area_between_two_curves(a, b))}


def on_grid(times: np.ndarray, positions: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(T,) times and (T, D) positions -> (G, D) positions at the grid's times (linear, held
    at the ends)."""
    return np.stack([np.interp(grid, times, positions[:, k]) for k in range(positions.shape[1])],
                    1)


def velocity_rmse(times: np.ndarray, positions: np.ndarray, reference: np.ndarray,
                  dt: float) -> float:
    """RMSE of the velocity of a timed reproduction against a demonstration sampled every dt
    (see the module docstring)."""
    duration = max(float(times[-1]), (len(reference) - 1) * dt)
    grid = np.arange(int(np.floor(duration / dt)) + 1) * dt
    a = on_grid(np.asarray(times, float), positions, grid)
    b = on_grid(np.arange(len(reference)) * dt, reference, grid)
    va, vb = np.gradient(a, dt, axis=0), np.gradient(b, dt, axis=0)
    return float(np.sqrt(np.mean(np.sum((va - vb) ** 2, -1))))


def reproduction_metrics(times, positions, reference, dt: float, goal) -> dict:
    """Every metric of one reproduction ((T,), (T, D)) against one demonstration (N, D)."""
    out = shape_metrics(positions, reference)
    out["end_error"] = float(np.linalg.norm(positions[-1] - goal))
    out["velocity_rmse"] = velocity_rmse(times, positions, reference, dt)
    return out


def distance_to_data(points: np.ndarray, data: np.ndarray) -> np.ndarray:
    """(..., D) points -> (...,) distance to the nearest of (N, D) data points."""
    p = torch.as_tensor(np.ascontiguousarray(points, dtype=np.float64))
    flat = p.reshape(-1, p.shape[-1])
    d = torch.cdist(flat, torch.as_tensor(data, dtype=torch.float64)).amin(-1)
    return d.reshape(p.shape[:-1]).numpy()


__all__ = ["RESAMPLE", "arc_resample", "distance_to_data", "on_grid", "reproduction_metrics",
           "shape_metrics", "velocity_rmse"]
