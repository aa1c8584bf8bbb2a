"""The task-space targets of a skill config (``skill.targets``): random samplers (box, disc,
annulus) and fixed pools (grid, file). See :class:`.schema.TargetsConfig` for the keys."""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from ._values import integer as _int
from ._values import kind as _type
from ._values import keys as _keys
from ._values import mapping as _mapping
from ._values import number as _number
from ._values import vector as _vector

__all__ = ["build_targets", "TARGET_TYPES"]

TARGET_TYPES = ("box", "disc", "annulus", "grid", "file")
_TARGET_KEYS = {"box": ("type", "low", "high", "centre", "min_distance", "max_distance",
                        "oversample", "extra"),
                "disc": ("type", "centre", "radius", "angles"),
                "annulus": ("type", "centre", "inner", "outer", "angles"),
                "grid": ("type", "low", "high", "num"),
                "file": ("type", "path")}


def _box_sampler(node: dict, m: int):
    key = "skill.targets"
    what = f"a point of the m={m} task space"
    low = _vector(f"{key}.low", node.get("low"), m, what)
    high = _vector(f"{key}.high", node.get("high"), m, what)
    if bool((low >= high).any()):
        i = int((low >= high).nonzero()[0])
        raise ValueError(f"{key}: empty or degenerate box: low[{i}] = {float(low[i])} >= "
                         f"high[{i}] = {float(high[i])}; expected low < high on every axis")
    centre = _vector(f"{key}.centre", node.get("centre", [0.0] * m), m, what)
    rmin = node.get("min_distance")
    rmax = node.get("max_distance")
    rmin = None if rmin is None else _number(f"{key}.min_distance", rmin, minimum=0.0)
    rmax = None if rmax is None else _number(f"{key}.max_distance", rmax, positive=True)
    if rmin is not None and rmax is not None and rmin >= rmax:
        raise ValueError(f"{key}: min_distance = {rmin} >= max_distance = {rmax}: no target "
                         f"can be drawn")
    over = _int(f"{key}.oversample", node.get("oversample", 2), 1)
    extra = _int(f"{key}.extra", node.get("extra", 8), 0)
    # the box corners farthest from and nearest to the centre bound what the rejection can keep
    far = torch.maximum((low - centre).abs(), (high - centre).abs()).norm()
    near = (torch.clamp(low - centre, min=0) + torch.clamp(centre - high, min=0)).norm()
    if (rmin is not None and rmin >= far) or (rmax is not None and rmax <= near):
        raise ValueError(f"{key}: no point of the box [{low.tolist()}, {high.tolist()}] lies "
                         f"between min_distance and max_distance of centre {centre.tolist()}")

    def sample(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        out, count = [], 0
        while count < n:
            x = low + torch.rand(over * n + extra, m, generator=generator,
                                 dtype=torch.float64) * (high - low)
            if rmin is not None or rmax is not None:
                r = (x - centre).norm(dim=1)
                keep = torch.ones(len(x), dtype=torch.bool)
                if rmin is not None:
                    keep &= r >= rmin
                if rmax is not None:
                    keep &= r <= rmax
                x = x[keep]
            out.append(x)
            count += len(x)
        return torch.cat(out)[:n]
    return sample


def _ring_sampler(node: dict, kind: str, m: int):
    key = "skill.targets"
    if m != 2:
        raise ValueError(f"{key}.type: {kind} targets need a planar task (m = 2, e.g. task: "
                         f"{{type: position, axes: [x, y]}}); this task has m = {m}")
    centre = _vector(f"{key}.centre", node.get("centre", [0.0, 0.0]), 2, "a point (x, y)")
    if kind == "disc":
        inner, outer = 0.0, _number(f"{key}.radius", node.get("radius"), positive=True)
    else:
        inner = _number(f"{key}.inner", node.get("inner"), minimum=0.0)
        outer = _number(f"{key}.outer", node.get("outer"), positive=True)
        if inner >= outer:
            raise ValueError(f"{key}: empty annulus: inner = {inner} >= outer = {outer}")
    a0, a1 = 0.0, 2 * math.pi
    if node.get("angles") is not None:
        a0, a1 = _vector(f"{key}.angles", node["angles"], 2, "[from, to] in radians").tolist()
        if not a0 < a1:
            raise ValueError(f"{key}.angles: expected from < to, got {[a0, a1]}")

    def sample(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        u = torch.rand(n, 2, generator=generator, dtype=torch.float64)
        r = torch.sqrt(inner ** 2 + u[:, 0] * (outer ** 2 - inner ** 2))   # uniform by area
        phi = a0 + u[:, 1] * (a1 - a0)
        return centre + torch.stack([r * torch.cos(phi), r * torch.sin(phi)], dim=1)
    return sample


def _grid_pool(node: dict, m: int) -> torch.Tensor:
    key = "skill.targets"
    what = f"a point of the m={m} task space"
    low = _vector(f"{key}.low", node.get("low"), m, what)
    high = _vector(f"{key}.high", node.get("high"), m, what)
    num = node.get("num")
    if isinstance(num, (str, bytes)) or not isinstance(num, Sequence) or len(num) != m:
        raise ValueError(f"{key}.num: expected {m} integers >= 2 (points per axis), got {num!r}")
    num = [_int(f"{key}.num[{i}]", v, 2) for i, v in enumerate(num)]
    if bool((low >= high).any()):
        i = int((low >= high).nonzero()[0])
        raise ValueError(f"{key}: degenerate grid: low[{i}] = {float(low[i])} >= high[{i}] = "
                         f"{float(high[i])}")
    axes = [torch.linspace(float(lo), float(hi), k, dtype=torch.float64)
            for lo, hi, k in zip(low, high, num)]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, m)


def _file_pool(node: dict, m: int, base_dirs) -> torch.Tensor:
    key = "skill.targets.path"
    spec = node.get("path")
    if not isinstance(spec, (str, os.PathLike)) or not str(spec):
        raise ValueError(f"{key}: expected the path of an .npy or .csv file, got {spec!r}")
    p = Path(spec).expanduser()
    candidates = [p] if p.is_absolute() else [Path(b) / p for b in base_dirs] + [Path.cwd() / p]
    path = next((c for c in candidates if c.is_file()), None)
    if path is None:
        raise ValueError(f"{key}: target file {str(spec)!r} does not exist (looked for "
                         f"{', '.join(str(c) for c in candidates)})")
    try:
        if path.suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        elif path.suffix == ".csv":
            arr = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
        else:
            raise ValueError(f"{key}: {str(path)!r}: expected an .npy or .csv file")
    except ValueError as exc:
        if str(exc).startswith(key):
            raise
        raise ValueError(f"{key}: could not read {str(path)!r} as numbers ({exc})") from None
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim == 1 and m == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != m or arr.shape[0] < 1:
        raise ValueError(f"{key}: {str(path)!r} holds an array of shape {arr.shape}; expected "
                         f"(P, {m}) targets of the m={m} task space")
    if not np.isfinite(arr).all():
        raise ValueError(f"{key}: {str(path)!r} holds NaN or Inf")
    return torch.from_numpy(arr.copy())


def build_targets(spec: Mapping, m: int, base_dirs: Sequence = ()
                  ) -> tuple[Callable | None, torch.Tensor | None]:
    """The targets of ``skill.targets`` for an m-dimensional task.

    Returns:
        (sampler ``(n, generator) -> (n, m)``, None) for random targets, or (None, (P, m) pool)
        for a fixed set.

    Raises:
        ValueError: an unknown type or key, values of the wrong size, an empty box or ring.
    """
    node = _mapping("skill.targets", spec, f"{{type: {'|'.join(TARGET_TYPES)}, ...}}")
    kind = _type("skill.targets", node, TARGET_TYPES)
    _keys("skill.targets", node, _TARGET_KEYS[kind])
    if kind == "box":
        return _box_sampler(node, m), None
    if kind in ("disc", "annulus"):
        return _ring_sampler(node, kind, m), None
    if kind == "grid":
        return None, _grid_pool(node, m)
    return None, _file_pool(node, m, base_dirs)
