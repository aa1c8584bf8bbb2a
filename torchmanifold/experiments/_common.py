"""Shared plumbing of the experiment modules: one thread, results directory, tables, files."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import torch

from .._files import atomic_file, json_safe


def setup_threads() -> None:
    """One BLAS/torch thread: multi-threaded small linear algebra stalls on few-core machines."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    torch.set_num_threads(1)


def results_dir(path=None) -> Path:
    """``results/`` in the working directory (or ``path``), created."""
    out = Path(path or os.environ.get("TORCHMANIFOLD_RESULTS", "results"))
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_json(path: Path, obj) -> Path:
    """Write strict JSON (NaN -> null, see :func:`json_safe`) atomically."""
    with atomic_file(path, "w") as fh:
        json.dump(json_safe(obj), fh, indent=2)
    return Path(path)


def save_figure(fig, path: Path) -> Path:
    """Save a matplotlib figure atomically (format from the suffix) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        with atomic_file(path) as fh:
            fig.savefig(fh, format=path.suffix.lstrip(".") or "png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def table(rows: list[dict], cols: list[str]) -> str:
    """A plain-text table of the given columns."""
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3g}"
        return str(v)
    widths = [max(len(c), *(len(fmt(r.get(c, ""))) for r in rows)) for c in cols]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
    lines += ["  ".join(fmt(r.get(c, "")).ljust(w) for c, w in zip(cols, widths)) for r in rows]
    return "\n".join(lines)


def report(name: str, rows: list[dict], columns: list[str], out: Path, figures: dict | None = None,
           verdict: list[str] = (), log=print) -> None:
    """The end of every experiment: print the table and the verdict lines, write
    ``out/<name>.json`` and the figures (file name -> figure) beside it, say what was written."""
    figures = figures or {}
    log(table(rows, columns))
    for line in verdict:
        log(line)
    write_json(out / f"{name}.json", rows)
    for fname, fig in figures.items():
        save_figure(fig, out / fname)
    log(f"wrote {out / (name + '.json')}"
        + (f" and {', '.join(sorted(figures))}" if figures else ""))


class Timer:
    """``with Timer() as t: ...``; ``t.seconds`` afterwards."""

    def __enter__(self):
        self._start = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self._start
        return False
