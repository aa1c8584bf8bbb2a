"""Fault injection into ``train.py`` and ``plan.py`` as a user runs them: a small user robot
(planar4 / reach4 from YAML outside the repository) in a temporary directory, each fault
injected into a real subprocess — Ctrl-C and SIGKILL in the middle of data generation (a rerun
resumes with data bit-identical to an uninterrupted run's), a read-only or file-instead-of-
directory cache, run or checkpoint location, a file-size limit, a damaged cache file and
checkpoint, a YAML syntax error, bad values, a parent killed while its worker processes run,
two runs on one cache at once. Each case asserts the exit status (2 for a user
error, 130 for Ctrl-C), the message (a few lines, the setting in the CLI's spelling, the next
step, no traceback) and what is on disk afterwards."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.processes import alive, children

from .conftest import REPO
from .test_own_robot import FAST, SKILL_YAML, _cfg, _user_dir

pytestmark = pytest.mark.integration

ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
#: points of the interrupted runs: several chunks of 64 targets
N = 400
STEM = "reach4_random_seed0"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg",
       "PYTHONPATH": str(REPO)}
ENV.pop("HYDRA_FULL_ERROR", None)


def _args(script: str, user: Path, *overrides) -> list[str]:
    return [sys.executable, str(REPO / f"{script}.py"), "--config-dir", str(user),
            "robot=planar4", "skill=reach4", *FAST, *overrides]


def _default_sigint():
    """The child handles Ctrl-C as in a terminal (a background pytest may ignore SIGINT)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run(args, tmp_path, preexec_fn=None) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=tmp_path, env=ENV, capture_output=True, text=True,
                          timeout=300, preexec_fn=preexec_fn)


def _user_error(proc, *contains) -> str:
    """Exit status 2, a message of a few lines naming what ``contains`` says, no traceback."""
    err = proc.stderr
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("[")]  # log records
    assert proc.returncode == 2, err[-3000:]
    assert "Traceback" not in err and len(lines) <= 3, err
    message = lines[-1]
    for text in contains:
        assert text in message, message
    return message


def _rows(path: Path) -> dict:
    return torch.load(path, weights_only=True)


def _same_data(a: Path, b: Path) -> None:
    x, y = _rows(a), _rows(b)
    assert x["key"] == y["key"] and x["chunks"] == y["chunks"]
    assert x["rows"].keys() == y["rows"].keys()
    for k in x["rows"]:
        assert torch.equal(x["rows"][k], y["rows"][k]), k


@pytest.fixture(scope="module")
def user(tmp_path_factory) -> Path:
    return _user_dir(tmp_path_factory.mktemp("faults") / "my_configs")


@pytest.fixture(scope="module")
def reference(user, tmp_path_factory) -> Path:
    """The cache file of an uninterrupted run of the same stream (N points, seed 0)."""
    from torchmanifold.pipeline.config import resolve

    root = tmp_path_factory.mktemp("reference")
    skill = resolve(_cfg("train", user, root / "out"), check_reach=False).skill
    skill.dataset(n=N, seed=0, cache_dir=root / "data", progress=False)
    return root / "data" / f"{STEM}.pt"


def _interrupt(args, tmp_path, parts: Path, sig) -> subprocess.CompletedProcess:
    """Start ``args``, wait for two finished chunks in ``parts``, send ``sig``."""
    proc = subprocess.Popen(args, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    deadline = time.monotonic() + 120
    while len(list(parts.glob("chunk_*.pt"))) < 2 and proc.poll() is None:
        assert time.monotonic() < deadline, "no chunk was written"
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it was interrupted"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(args, proc.returncode, out, err)


# ------------------------------------------------------------------ interrupted generation
def test_ctrl_c_mid_generation_says_what_was_kept_and_resumes(user, reference, tmp_path):
    cache = tmp_path / "data"
    args = _args("train", user, f"data.n={N}", f"data.cache_dir={cache}",
                 f"hydra.run.dir={tmp_path / 'run'}")
    proc = _interrupt(args, tmp_path, cache / f"{STEM}.parts", signal.SIGINT)
    assert proc.returncode == 130, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    kept = len(list((cache / f"{STEM}.parts").glob("chunk_*.pt")))
    assert kept >= 2 and not (cache / f"{STEM}.pt").exists()
    assert line.startswith(f"train.py: interrupted; {kept} of about ")
    assert f"chunks of oracle work cached in {cache / (STEM + '.parts')} (" in line
    assert f"of the {N} points); resume with: python " in line
    resume = line.split("resume with: python ", 1)[1]
    assert resume.endswith(" ".join(args[1:]))
    assert not (tmp_path / "run" / "checkpoints").exists()
    # the command it names resumes; the data are the uninterrupted run's, to the bit
    proc = _run(args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _same_data(cache / f"{STEM}.pt", reference)
    assert not (cache / f"{STEM}.parts").exists()
    assert (tmp_path / "run" / "checkpoints" / "model.pt").is_file()


def test_sigkill_mid_generation_resumes_bit_identical(user, reference, tmp_path):
    cache = tmp_path / "data"
    args = _args("train", user, f"data.n={N}", f"data.cache_dir={cache}",
                 f"hydra.run.dir={tmp_path / 'run'}")
    proc = _interrupt(args, tmp_path, cache / f"{STEM}.parts", signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    parts = list((cache / f"{STEM}.parts").iterdir())
    assert len(parts) >= 2 and all(p.name.startswith("chunk_") for p in parts)  # no temp file
    proc = _run(args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _same_data(cache / f"{STEM}.pt", reference)


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs Linux's /proc")
def test_a_killed_parent_leaves_no_worker_and_resumes(user, reference, tmp_path):
    cache = tmp_path / "data"
    args = _args("train", user, f"data.n={N}", f"data.cache_dir={cache}", "data.workers=2",
                 f"hydra.run.dir={tmp_path / 'run'}")
    proc = subprocess.Popen(args, cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    parts = cache / f"{STEM}.parts"
    deadline = time.monotonic() + 120
    while len(list(parts.glob("chunk_*.pt"))) < 1 and proc.poll() is None:
        assert time.monotonic() < deadline, "no chunk was written"
        time.sleep(0.05)
    workers = children(proc.pid)
    assert len(workers) >= 2, workers                     # the pool's two workers
    proc.kill()
    proc.communicate(timeout=60)
    deadline = time.monotonic() + 10
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(w) for w in workers), "a worker outlived its parent"
    proc = _run(args, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _same_data(cache / f"{STEM}.pt", reference)


def test_two_runs_on_one_cache_at_once_share_the_data(user, reference, tmp_path):
    cache = tmp_path / "data"
    runs = []
    for i in range(2):
        args = _args("train", user, f"data.n={N}", f"data.cache_dir={cache}",
                     f"hydra.run.dir={tmp_path / f'run{i}'}")
        runs.append(subprocess.Popen(args, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True))     # the log too
    errs = [p.communicate(timeout=300)[0] for p in runs]
    assert [p.returncode for p in runs] == [0, 0], errs
    # one run solved the stream; the other waited for it, then read its chunks
    assert sum("another run is generating this stream" in e for e in errs) == 1, errs
    _same_data(cache / f"{STEM}.pt", reference)
    for i in range(2):
        assert (tmp_path / f"run{i}" / "checkpoints" / "model.pt").is_file()


# ------------------------------------------------------------------ unusable locations
def _train(user, tmp_path, *overrides):
    return _run(_args("train", user, "data.n=40", *overrides), tmp_path)


def test_cache_dir_that_is_a_file(user, tmp_path):
    (tmp_path / "data").write_text("a file")
    proc = _train(user, tmp_path, f"data.cache_dir={tmp_path / 'data'}",
                  f"hydra.run.dir={tmp_path / 'run'}")
    _user_error(proc, f"data.cache_dir={tmp_path / 'data'}: ", "is a file, not a directory",
                "data.cache_dir=DIR")
    assert (tmp_path / "data").read_text() == "a file"
    assert not (tmp_path / "run" / "checkpoints").exists()


@pytest.mark.skipif(ROOT, reason="root writes into read-only directories (see the /proc case)")
def test_read_only_cache_dir(user, tmp_path):
    cache = tmp_path / "data"
    cache.mkdir()
    cache.chmod(0o555)
    try:
        proc = _train(user, tmp_path, f"data.cache_dir={cache}", f"hydra.run.dir={tmp_path / 'run'}")
        _user_error(proc, f"data.cache_dir={cache}: {cache} is not writable")
        assert list(cache.iterdir()) == []
    finally:
        cache.chmod(0o755)


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_unwritable_cache_dir(user, tmp_path):
    """/proc refuses new files even to root: the read-only case wherever the tests run."""
    proc = _train(user, tmp_path, "data.cache_dir=/proc/torchmanifold-cache",
                  f"hydra.run.dir={tmp_path / 'run'}")
    _user_error(proc, "data.cache_dir=/proc/torchmanifold-cache: ", "cannot be created",
                "give a writable directory with data.cache_dir=DIR")
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_run_dir_that_is_a_file(user, tmp_path):
    (tmp_path / "run").write_text("a file")
    proc = _train(user, tmp_path, f"data.cache_dir={tmp_path / 'data'}",
                  f"hydra.run.dir={tmp_path / 'run'}")
    _user_error(proc, f"hydra.run.dir={tmp_path / 'run'}: ", "is a file, not a directory")
    assert (tmp_path / "run").read_text() == "a file" and not (tmp_path / "data").exists()


def test_checkpoints_path_that_is_a_file_fails_before_any_data(user, tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "checkpoints").write_text("a file")
    proc = _train(user, tmp_path, f"data.cache_dir={tmp_path / 'data'}",
                  f"hydra.run.dir={tmp_path / 'run'}")
    _user_error(proc, f"paths.checkpoint={tmp_path / 'run' / 'checkpoints' / 'model.pt'}: ",
                f"its folder {tmp_path / 'run' / 'checkpoints'} is a file",
                "paths.checkpoint=FILE")
    assert not (tmp_path / "data").exists()              # nothing generated


def test_plan_run_dir_that_is_a_file(tmp_path, user):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "sub").write_text("a file")
    proc = _run(_args("plan", user, f"hydra.run.dir={tmp_path / 'run' / 'sub' / 'x'}"), tmp_path)
    _user_error(proc, "hydra.run.dir=", "is a file, not a directory")


def test_file_size_limit(user, tmp_path):
    resource = pytest.importorskip("resource")

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (7000, 7000))   # Hydra's files fit, a chunk not

    cache = tmp_path / "data"
    proc = _run(_args("train", user, "data.n=40", f"data.cache_dir={cache}",
                      f"hydra.run.dir={tmp_path / 'run'}"), tmp_path, preexec_fn=limit)
    _user_error(proc, f"data.cache_dir={cache}: ", "exceeds the file-size limit (ulimit -f)")
    written = [p.name for p in cache.rglob("*") if p.is_file() and p.suffix != ".lock"]
    assert written == []                        # no half-written file (the stream's lock only)


# ------------------------------------------------------------------ damaged files
def test_damaged_cache_file_says_data_refresh(user, tmp_path):
    cache = tmp_path / "data"
    cache.mkdir()
    (cache / f"{STEM}.pt").write_bytes(b"\x00garbage" * 100)
    args = _args("train", user, "data.n=40", f"data.cache_dir={cache}",
                 f"hydra.run.dir={tmp_path / 'run'}")
    message = _user_error(_run(args, tmp_path), f"data.cache_dir={cache}: the cache file "
                          f"{cache / (STEM + '.pt')} is unusable", "data.refresh=true")
    assert "weights_only" not in message and "refresh=True" not in message
    assert (cache / f"{STEM}.pt").read_bytes() == b"\x00garbage" * 100     # left as it was
    proc = _run(args + ["data.refresh=true"], tmp_path)                     # the advice works
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _rows(cache / f"{STEM}.pt")["rows"]["ok"].sum() >= 40


def test_damaged_checkpoint_for_plan(user, tmp_path):
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"PK\x03\x04 truncated")
    proc = _run(_args("plan", user, f"checkpoint={ckpt}", f"hydra.run.dir={tmp_path / 'run'}"),
                tmp_path)
    message = _user_error(proc, f"checkpoint={ckpt}: ", "checkpoint=null")
    assert "weights_only" not in message and "torch.load" not in message
    assert not (tmp_path / "run" / "paths.npz").exists()


# ------------------------------------------------------------------ config mistakes
def test_yaml_syntax_error_names_file_and_line(user, tmp_path):
    bad = tmp_path / "cfgs"
    _user_dir(bad, skill=SKILL_YAML + "targets: {type: box, low: [\n")
    proc = _run(_args("train", bad, f"hydra.run.dir={tmp_path / 'run'}"), tmp_path)
    _user_error(proc, str(bad / "skill" / "reach4.yaml"), "line 7")
    # the robot's default skill (read by the pipeline, not by Hydra's composition)
    robot = bad / "robot" / "planar4.yaml"
    robot.write_text(robot.read_text() + "skill: reach4\n")
    proc = _run([sys.executable, str(REPO / "train.py"), "--config-dir", str(bad),
                 "robot=planar4", *FAST, f"hydra.run.dir={tmp_path / 'run2'}"], tmp_path)
    _user_error(proc, f"YAML syntax error in {bad / 'skill' / 'reach4.yaml'}, line 7")


@pytest.mark.parametrize("overrides, contains", [
    (["data.n=-3"], ["data.n: expected a positive integer, got -3"]),
    (["data.n=3"], ["data.n=3 with model.num_kernels=10", "give data.n >= 10"]),
    (["model.num_kernels=ten"], ["model.num_kernels"]),
    (["data.workers=0"], ["data.workers: expected a positive integer"]),
])
def test_bad_values(user, tmp_path, overrides, contains):
    proc = _run(_args("train", user, f"data.cache_dir={tmp_path / 'data'}",
                      f"hydra.run.dir={tmp_path / 'run'}", *overrides), tmp_path)
    _user_error(proc, *contains)
    assert not (tmp_path / "data").exists() and not (tmp_path / "run" / "checkpoints").exists()
