"""Shared helpers of the benchmarks: one thread, timing, and the JSON result with its machine.

Every benchmark writes ``bench/results/<name>.json`` through :func:`write`, in one form::

    {"benchmark": "<name>", "script": "bench/bench_<x>.py",
     "title": "<the script docstring's first sentence>",
     "meta": {machine, versions, device, date, git commit, command line, settings},
     "sections": [{"name", "columns", "ratio_columns", "note", "rows": [{...}, ...]}, ...],
     "extra": {...}}

``meta`` (see :func:`metadata`; its keys are ``render.META_KEYS``) names what the numbers were
measured on; ``bench/render.py`` renders the Benchmarks page from these files alone.
"""
from __future__ import annotations

import datetime
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# the state of the machine when the benchmark started (this module is imported first)
_START_LOAD = os.getloadavg() if hasattr(os, "getloadavg") else None
_START_DATE = datetime.datetime.now(datetime.timezone.utc)
_START_CLOCK = time.perf_counter()

import torch  # noqa: E402

torch.set_num_threads(1)

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
RESULTS = BENCH / "results"


def timed(fn, repeat: int = 1):
    """(result of the last call, best wall time in seconds over ``repeat`` calls)."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo`` on Linux, else what platform reports)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def git_state(repo: Path = REPO) -> tuple[str | None, bool | None]:
    """(commit of ``repo``'s HEAD, whether its tree differs from it) — bench/results itself
    is left out of the comparison, since the benchmarks write there; (None, None) outside git."""
    try:
        commit = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True).stdout.strip()
        status = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--", ".",
                                 ":(exclude)bench/results"], check=True, capture_output=True,
                                text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None, None
    return commit, bool(status.strip())


def _plain(value):
    """``value`` as standard JSON can hold it: paths, dtypes and devices become strings,
    tuples lists, NaN and infinities None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if getattr(value, "ndim", None) == 0 and hasattr(value, "item"):
        value = value.item()                         # a numpy scalar or a 0-d tensor
    if isinstance(value, float) and not math.isfinite(value):
        return None                                  # standard JSON has no NaN or infinity
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def metadata(settings: dict, device: str = "cpu") -> dict:
    """What a result was measured on: the machine (cpu model, cores, torch threads, the 1-, 5-
    and 15-minute load averages when the benchmark started and when it wrote its result), the
    torch and Python versions, ``device`` (what the benchmark timed on: ``"cpu"``, or e.g.
    ``"cpu, cuda"``) with the CUDA device's name (None without one), the start date (ISO 8601,
    UTC), ``duration_s`` (seconds from the script's start, when this module was imported, to
    now: a script that writes two results gives both its start), the git commit and whether
    the tree was dirty, the command line and the ``settings`` (the parsed arguments)."""
    commit, dirty = git_state()
    try:
        available = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        available = os.cpu_count()
    end = os.getloadavg() if hasattr(os, "getloadavg") else None
    script = Path(sys.argv[0]).resolve() if sys.argv and sys.argv[0] else None
    if script is not None and script.is_relative_to(REPO):
        script = script.relative_to(REPO)
    return {
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "cores_available": available,
        "torch_threads": torch.get_num_threads(),
        "load_average_start": [round(v, 2) for v in _START_LOAD] if _START_LOAD else None,
        "load_average_end": [round(v, 2) for v in end] if end else None,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "device": device,
        "cuda_device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "date": _START_DATE.isoformat(timespec="seconds"),
        "duration_s": round(time.perf_counter() - _START_CLOCK, 1),
        "commit": commit,
        "dirty": dirty,
        "command": " ".join(["python", str(script or ""), *sys.argv[1:]]).strip(),
        "settings": _plain(settings),
    }


def section(name: str, rows: list[dict], columns: list[str] | None = None,
            ratio_columns: list[str] | None = None, note: str | None = None) -> dict:
    """One table of a result: its ``rows``, the ``columns`` to show (None: every scalar key),
    the columns that hold ratios (None: those named ``*ratio*``, ``*speedup*`` or ``*_over_*``)
    and a one-line ``note`` on how to read it."""
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise TypeError(f"section {name!r}: rows must be a list of dicts, got {type(rows)}")
    return {"name": name, "columns": columns, "ratio_columns": ratio_columns, "note": note,
            "rows": rows}


def write(name: str, sections: list[dict], settings: dict, *, device: str = "cpu",
          extra: dict | None = None, title: str | None = None) -> Path:
    """Write ``bench/results/<name>.json``: the ``sections`` (from :func:`section`), the
    :func:`metadata` of this run and ``extra`` (data that is no table). The script's file and
    the ``title`` (by default its docstring's first sentence) are recorded too. Returns the
    path written."""
    if not isinstance(sections, list) or not all(isinstance(s, dict) and "rows" in s
                                                 for s in sections):
        raise TypeError("sections must be a list of section(...) dicts")
    main = sys.modules.get("__main__")
    if title is None:
        paragraph = " ".join((getattr(main, "__doc__", None) or "").strip()
                             .split("\n\n")[0].split())
        title = re.split(r"\.\s+(?=[A-Z])", paragraph)[0].rstrip(".")
    script = Path(getattr(main, "__file__", "") or sys.argv[0]).resolve()
    out = {"benchmark": name,
           "script": (str(script.relative_to(REPO)) if script.is_relative_to(REPO)
                      else script.name),
           "title": title or name,
           "meta": metadata(settings, device),
           "sections": _plain(sections),
           "extra": _plain(extra or {})}
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(out, indent=1, allow_nan=False) + "\n")
    return path


def table(rows: list[dict], cols: list[str]) -> str:
    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)
    widths = [max(len(c), *(len(fmt(r.get(c, ""))) for r in rows)) for c in cols]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
    lines += ["  ".join(fmt(r.get(c, "")).ljust(w) for c, w in zip(cols, widths)) for r in rows]
    return "\n".join(lines)
