"""Runs of one stream at once (an inter-process lock per stream) and worker processes that end
with their parent: two processes generating the same stream solve each chunk once and get the
same rows; a run killed while holding the lock leaves it free and its finished chunks are reused;
forked workers die with a parent killed by SIGKILL."""
import json
import multiprocessing as mp
import os
import signal
import time
from pathlib import Path

import pytest
import torch

from tests.processes import alive, descendants
from torchmanifold.skills.cache import StreamFiles
from torchmanifold.skills.generate import run_stream

KEY = {"what": "test stream", "version": 1}


def _solver(log: Path, delay: float):
    def solve_chunk(c: int) -> dict:
        with open(log, "a") as f:                 # one line per chunk solved, by any process
            f.write(f"{c} {os.getpid()}\n")
        time.sleep(delay)
        g = torch.Generator().manual_seed(c)
        return {"x": torch.rand(4, generator=g), "ok": torch.ones(4, dtype=torch.bool)}
    return solve_chunk


def _run(cache: str, log: str, delay: float, out: str | None = None, workers: int = 1) -> None:
    rows, _ = run_stream(_solver(Path(log), delay),
                         files=StreamFiles("toy_random_seed0", KEY, cache_dir=cache, shipped=False),
                         need=24, workers=workers)
    if out is not None:
        torch.save(rows, out)


def _solved(log: Path) -> list[int]:
    return sorted(int(line.split()[0]) for line in log.read_text().splitlines())


@pytest.fixture
def fork():
    if "fork" not in mp.get_all_start_methods():
        pytest.skip("needs the fork start method")
    return mp.get_context("fork")


def test_two_runs_at_once_solve_each_chunk_once(tmp_path, fork):
    log = tmp_path / "log"
    runs = [fork.Process(target=_run, args=(str(tmp_path / "cache"), str(log), 0.05,
                                            str(tmp_path / f"out{i}.pt"))) for i in range(2)]
    for p in runs:
        p.start()
    for p in runs:
        p.join(60)
        assert p.exitcode == 0
    assert _solved(log) == list(range(6))                   # 6 chunks of 4 rows, once each
    a, b = (torch.load(tmp_path / f"out{i}.pt") for i in range(2))
    assert torch.equal(a["x"], b["x"]) and len(a["x"]) == 24


def test_a_killed_runs_lock_is_free_and_its_chunks_are_reused(tmp_path, fork):
    cache, log = tmp_path / "cache", tmp_path / "log"
    first = fork.Process(target=_run, args=(str(cache), str(log), 0.3))
    first.start()
    parts = cache / "toy_random_seed0.parts"
    deadline = time.time() + 30
    while not (parts.is_dir() and len(list(parts.glob("*.pt"))) >= 2) and time.time() < deadline:
        time.sleep(0.02)
    os.kill(first.pid, signal.SIGKILL)
    first.join()
    done_before = len(list(parts.glob("*.pt")))
    assert done_before >= 2
    t0 = time.time()
    _run(str(cache), str(log), 0.0, str(tmp_path / "out.pt"))  # would hang on a stale lock
    assert time.time() - t0 < 30
    solved = _solved(log)
    assert solved.count(0) == 1 and solved.count(1) == 1    # the killed run's chunks: not again
    assert set(solved) == set(range(6))
    whole = tmp_path / "whole"
    _run(str(whole), str(tmp_path / "log2"), 0.0, str(tmp_path / "ref.pt"))
    assert torch.equal(torch.load(tmp_path / "out.pt")["x"], torch.load(tmp_path / "ref.pt")["x"])


def _parent(cache: str, log: str) -> None:
    _run(cache, log, 5.0, workers=2)                        # long chunks: killed meanwhile


@pytest.mark.integration
def test_workers_die_with_a_killed_parent(tmp_path, fork):
    log = tmp_path / "log"
    parent = fork.Process(target=_parent, args=(str(tmp_path / "cache"), str(log)))
    parent.start()
    deadline = time.time() + 30
    while not (log.is_file() and len(log.read_text().splitlines()) >= 2) and time.time() < deadline:
        time.sleep(0.05)
    workers = {int(line.split()[1]) for line in log.read_text().splitlines()}
    assert len(workers) == 2 and parent.pid not in workers
    os.kill(parent.pid, signal.SIGKILL)
    parent.join()
    deadline = time.time() + 10
    while time.time() < deadline and any(alive(w) for w in workers):
        time.sleep(0.1)
    assert not any(alive(w) for w in workers), json.dumps(sorted(workers))


def _run_ray(cache: str, log: str) -> None:
    run_stream(_solver(Path(log), 30.0),
               files=StreamFiles("toy_random_seed0", KEY, cache_dir=cache, shipped=False),
               need=24, workers=2, engine="ray")


@pytest.mark.integration
@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs Linux's /proc")
def test_a_local_ray_ends_with_a_killed_parent(tmp_path):
    pytest.importorskip("ray")
    import subprocess
    import sys
    log = tmp_path / "log"
    code = (f"import sys; sys.path[:0] = [{str(Path(__file__).parent)!r}, "
            f"{str(Path(__file__).parents[2])!r}]; "
            f"import test_stream_runs as t; t._run_ray({str(tmp_path / 'cache')!r}, {str(log)!r})")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 120
    while not (log.is_file() and len(log.read_text().splitlines()) >= 2) and time.time() < deadline:
        time.sleep(0.2)
    assert log.is_file(), "no Ray task started"
    started = descendants(parent.pid)                     # Ray's processes, its tasks
    assert len(started) >= 4, started
    parent.kill()
    parent.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(alive(p) for p in started):
        time.sleep(0.2)
    assert not any(alive(p) for p in started), sorted(p for p in started if alive(p))
