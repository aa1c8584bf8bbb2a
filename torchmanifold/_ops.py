"""Small batched linear-algebra operations shared by the model and the solvers.

On the CPU a reduction over a short last axis (2 … 11 entries here) runs slower as
``sum`` or ``norm`` than as a product with a vector of ones (its cached ones, :func:`ones`);
products of stacks of tiny matrices with vectors are batched matmuls rather than a broadcast
product reduced that way (``bench/bench_geodesic.py`` times the solvers that call these).
"""
from __future__ import annotations

from collections.abc import Callable

import torch

from ._device import branches_on_data


_ONES: dict = {}


def ones(n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """A cached (n,) vector of ones (read only): allocating it costs more than the product it
    serves on the solvers' short rows."""
    key = (n, dtype, device)
    v = _ONES.get(key)
    if v is None:
        if len(_ONES) > 256:
            _ONES.clear()
        with torch.inference_mode(False):    # a normal tensor, usable under autograd later
            v = _ONES[key] = torch.ones(n, dtype=dtype, device=device)
    return v


_EYES: dict = {}


def scaled_eye(k: int, value: float, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """A cached value × (k, k) identity (read only), like :func:`ones`."""
    key = (k, value, dtype, device)
    m = _EYES.get(key)
    if m is None:
        if len(_EYES) > 256:
            _EYES.clear()
        with torch.inference_mode(False):
            m = _EYES[key] = value * torch.eye(k, dtype=dtype, device=device)
    return m


def row_dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Σ_last a·b as a matmul: (..., n), (..., n) -> (...,) (broadcasting)."""
    prod = a * b
    return prod @ ones(prod.shape[-1], prod.dtype, prod.device)


def matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a @ b; by ``torch.bmm`` where both are 3-D stacks of one size, the solvers' usual case,
    for which matmul's own dispatch (broadcasting, folding) costs more than the products of
    their tiny matrices."""
    if a.dim() == 3 and b.dim() == 3 and a.shape[0] == b.shape[0]:
        return torch.bmm(a, b)
    return a @ b


def matvec(m: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """m v for stacks of small matrices: (..., p, q), (..., q) -> (..., p) (broadcasting).

    A batched matmul: with torch 2.13 it beats the broadcast product reduced by
    :func:`row_dot` at every batch size the solvers use (bench/bench_geodesic.py)."""
    return matmul(m, v.unsqueeze(-1)).squeeze(-1)


def rmatvec(m: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """mᵀ v: (..., p, q), (..., p) -> (..., q) (broadcasting)."""
    return matmul(v.unsqueeze(-2), m).squeeze(-2)


def argmin_reader(buffer: torch.Tensor) -> Callable[[], torch.Tensor]:
    """A reader of a reused (B, N) buffer: a function that returns the index of each row's
    least entry (the first of equals), (B,) int64 on the buffer's device, for the values the
    buffer holds when it is called.

    Where the host may read the buffer (the CPU, :func:`~._device.branches_on_data`), through
    numpy's argmin on a view of its memory made once: torch's CPU argmin reduces one entry at a
    time, numpy's in SIMD registers, which matters where the nearest of a few hundred training
    states is searched once per step of a loop (:mod:`~.planning.walk`).
    """
    if numpy_argmin(buffer):
        view = buffer.detach().numpy()
        return lambda: torch.from_numpy(view.argmin(1))
    return lambda: buffer.argmin(1)


def numpy_argmin(x: torch.Tensor) -> bool:
    """Whether row minima of x are found by numpy's argmin (:func:`argmin_reader`): a float
    tensor the host may read (:func:`~._device.branches_on_data`)."""
    return branches_on_data(x) and x.dtype in (torch.float64, torch.float32)


def squared_distances(x: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """||x − p||² for all pairs as ||x||² + ||p||² − 2 x·p: (B, D), (N, D) -> (B, N), >= 0."""
    part = torch.addmm(row_dot(points, points), x, points.T, alpha=-2.0)
    return (part + row_dot(x, x)[:, None]).clamp_min(0.0)


def nearest(x: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The nearest of ``points`` to each row of x: ((B,) distance, (B,) index).

    ||x||² is added after the minimum (it does not change which point is nearest), which saves
    one pass over the (B, N) table.
    """
    p_sq = row_dot(points, points)
    rows = max(1, NEAREST_CHUNK // max(1, points.shape[0]))
    if x.shape[0] <= rows:
        best, idx = _row_min(torch.addmm(p_sq, x, points.T, alpha=-2.0))          # (B, N) table
    else:                                # tables of ~NEAREST_CHUNK entries: they stay in cache
        parts = [_row_min(torch.addmm(p_sq, xc, points.T, alpha=-2.0)) for xc in x.split(rows)]
        best, idx = torch.cat([b for b, _ in parts]), torch.cat([i for _, i in parts])
    return (best + row_dot(x, x)).clamp_min(0.0).sqrt(), idx


#: entries from which a table's row minima are found by numpy's argmin (:func:`_row_min`):
#: below, its extra calls cost more than torch's reduction saves
NUMPY_ARGMIN_ENTRIES = 8192


def _row_min(table: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each row's least entry and its index (the first of equals): (B, N) -> ((B,), (B,)); on
    the CPU, for tables of NUMPY_ARGMIN_ENTRIES entries or more, the index by numpy's
    vectorised argmin (:func:`argmin_reader`), the value gathered."""
    if table.numel() < NUMPY_ARGMIN_ENTRIES or not numpy_argmin(table):
        return table.min(-1)
    idx = argmin_reader(table)()
    return table.gather(1, idx[:, None])[:, 0], idx


#: entries of the (rows, N) distance table :func:`nearest` builds at a time
NEAREST_CHUNK = 1 << 16
