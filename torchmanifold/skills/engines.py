"""Where the chunks of a stream run (:func:`~.generate.run_stream`): this process, a pool of
forked worker processes, or Ray tasks — and processes that end with the one that started them:
a pool's workers by the kernel's parent-death signal, a local Ray's processes by a watcher
(:func:`_start_reaper`).
"""
from __future__ import annotations

from typing import Callable

import torch

ENGINES = ("local", "ray")

_WORK: Callable[[int], dict] | None = None


def _init_worker(fn, parent: int) -> None:
    """A worker process: one thread (the cores are the workers), the chunk function inherited,
    and its life tied to its parent's (:func:`_die_with_parent`)."""
    global _WORK
    _WORK = fn
    torch.set_num_threads(1)
    _die_with_parent(parent)


def _die_with_parent(parent: int) -> None:
    """End this process when ``parent`` dies, however it dies (SIGKILL included): on Linux the
    kernel's parent-death signal (``PR_SET_PDEATHSIG``), elsewhere a thread that watches the
    parent id; a parent already gone ends it at once."""
    import os
    import signal
    import sys
    import threading

    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)              # PR_SET_PDEATHSIG
    else:
        def watch():
            import time

            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)
        threading.Thread(target=watch, daemon=True, name="parent-watch").start()
    if os.getppid() != parent:                              # died before the signal was set
        os._exit(1)


def _call_worker(c: int) -> tuple[int, dict]:
    return c, _WORK(c)


def _ray_call(fn, c: int) -> tuple[int, dict]:
    """One chunk in a Ray worker (one thread: Ray gives each task one CPU)."""
    torch.set_num_threads(1)
    return c, fn(c)


class _Serial:
    """Chunks computed one by one in this process."""

    window = 1

    def __init__(self, solve_chunk):
        self.solve_chunk = solve_chunk

    def submit(self, c: int):
        from concurrent.futures import Future

        fut = Future()
        fut.set_result((c, self.solve_chunk(c)))
        return fut

    def close(self) -> None:
        pass


class _Pool:
    """A pool of ``workers`` forked processes, each started once with the chunk function (a
    closure over the skill: inherited by fork, never pickled; the robot's kinematic chain comes
    built) and one torch thread."""

    def __init__(self, solve_chunk, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        if "fork" not in mp.get_all_start_methods():
            raise ValueError("workers: parallel generation needs the 'fork' start method (Linux, "
                             "macOS); use workers=1 or engine='ray' here")
        # fork (not spawn/forkserver): a worker starts with torch, the skill and
        # its chain already in memory; spawn re-imports torch and re-pickles the skill
        self.window = workers
        import os

        self.pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"),
                                        initializer=_init_worker,
                                        initargs=(solve_chunk, os.getpid()))

    def submit(self, c: int):
        return self.pool.submit(_call_worker, c)

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


class _Ray:
    """Chunks as Ray tasks: on the Ray already initialised in this process (a local
    ``ray.init()`` or a cluster's), else on one started here — a local one, or the cluster at
    ``address``. The chunk function is put into Ray's object store once and shared by all tasks.
    ``workers`` > 1: that many chunks in flight; 1: as many as the cluster has CPUs."""

    def __init__(self, solve_chunk, workers: int, address: str | None):
        from .._extras import require

        ray = require("ray", "data generation on Ray (engine='ray')")
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False,
                     configure_logging=False)
            if address is None:          # a local Ray started here: it ends with this process
                _start_reaper()
        elif address is not None:
            current = ray.get_runtime_context().gcs_address
            if address not in ("auto", current) and not current.endswith(address):
                raise ValueError(f"ray_address: Ray is already connected to {current} in this "
                                 f"process, not {address!r}; call ray.shutdown() first")
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.window = workers if workers > 1 else max(1, cpus)
        self.fn = ray.put(solve_chunk)
        self.task = ray.remote(num_cpus=1)(_ray_call)
        self.ray = ray
        self.refs: list = []

    def submit(self, c: int):
        ref = self.task.remote(self.fn, c)
        self.refs.append(ref)
        return ref.future()

    def close(self) -> None:
        for ref in self.refs:            # chunks no longer needed (enough rows, or an error)
            try:
                self.ray.cancel(ref)
            except Exception:            # noqa: BLE001 - finished or gone: nothing to cancel
                pass


#: a watcher of a process (argv[1]): it keeps a list of the process's descendants and kills
#: those still alive when it dies (Linux's /proc; a process whose start time changed is another)
_REAPER = r"""
import os, signal, sys, time
parent = int(sys.argv[1])
def stat(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[1]), fields[19]                # parent id, start time
def tree():
    kids = {}
    for name in os.listdir("/proc"):
        if name.isdigit() and int(name) != os.getpid():
            try:
                ppid, start = stat(int(name))
            except (OSError, ValueError, IndexError):
                continue
            kids.setdefault(ppid, []).append((int(name), start))
    out, todo = [], [parent]
    while todo:
        for pid, start in kids.get(todo.pop(), []):
            out.append((pid, start))
            todo.append(pid)
    return out
seen = {}
while True:
    try:
        os.kill(parent, 0)
        if stat(parent)[0] == 0 or open(f"/proc/{parent}/status").read().find("State:\tZ") >= 0:
            break
    except (OSError, ValueError):
        break
    seen.update(tree())
    time.sleep(0.5)
for pid, start in seen.items():
    try:
        if stat(pid)[1] == start:
            os.kill(pid, signal.SIGKILL)
    except (OSError, ValueError, IndexError):
        pass
"""


def _start_reaper() -> None:
    """Start a watcher of this process (:data:`_REAPER`, in a session of its own, so that a
    Ctrl-C to the terminal's group does not end it first) that kills the processes this one
    started when it dies, however it dies: a local Ray's dashboard and runtime-environment
    processes outlive a killed driver otherwise. Linux only (elsewhere nothing is started)."""
    import os
    import subprocess
    import sys

    if not os.path.isdir("/proc/self"):
        return
    subprocess.Popen([sys.executable, "-c", _REAPER, str(os.getpid())], start_new_session=True,
                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, close_fds=True)


def engine_for(solve_chunk, workers: int, engine: str, address: str | None):
    """Where the chunks run: this process, a pool of forked workers, or Ray."""
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    if address is not None and (engine != "ray" or not isinstance(address, str) or not address):
        raise ValueError(f"ray_address: expected None, or a non-empty cluster address with "
                         f"engine='ray', got {address!r} with engine={engine!r}")
    if engine == "ray":
        return _Ray(solve_chunk, workers, address)
    return _Serial(solve_chunk) if workers == 1 else _Pool(solve_chunk, workers)


__all__ = ["ENGINES", "engine_for"]
