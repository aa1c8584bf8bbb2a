"""Where the oracle's chunks run (skills/generate.py): one process, forked workers, or Ray — the
same rows to the bit, taken in chunk order whatever order the chunks finish in, written through
the same resumable cache."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from torchmanifold.skills.cache import StreamFiles
from torchmanifold.skills.generate import chunk_generator, run_stream

from .test_cache import reach, same

REPO = Path(__file__).resolve().parents[2]


def synthetic(c: int) -> dict:
    """Chunk c of a synthetic stream: 8 rows drawn from (seed 5, c), about 3 in 4 solved. The
    early chunks take longest, so that parallel workers finish them out of order."""
    time.sleep(0.05 * max(0, 4 - c))
    g = chunk_generator(5, c)
    x = torch.rand(8, 2, generator=g, dtype=torch.float64)
    return {"x": x, "c": torch.full((8,), c), "ok": torch.rand(8, generator=g) < 0.75}


@pytest.mark.parametrize("workers", [2, 3])
def test_workers_take_chunks_in_order_and_equal_one_process(workers):
    one, made_one = run_stream(synthetic, files=None, need=30)
    many, made_many = run_stream(synthetic, files=None, need=30, workers=workers)
    n = int(one["ok"].shape[0])
    for k in one:                      # the same rows (any extra chunks come after them)
        assert torch.equal(many[k][:n], one[k]), k
    assert torch.equal(many["c"], torch.arange(len(many["c"]) // 8).repeat_interleave(8))
    assert made_many >= made_one and int(one["ok"].sum()) >= 30
    closed_one, _ = run_stream(synthetic, files=None, num_chunks=7)
    closed_many, made = run_stream(synthetic, files=None, num_chunks=7, workers=workers)
    assert made == 7
    for k in closed_one:
        assert torch.equal(closed_many[k], closed_one[k]), k


def test_workers_resume_from_the_parts_of_an_interrupted_run(tmp_path):
    files = StreamFiles("synthetic", {"what": "synthetic"}, tmp_path, shipped=False)
    for c in (0, 2):                   # an interrupted run finished chunks 0 and 2
        files.save_part(c, synthetic(c))
    rows, made = run_stream(synthetic, files=files, num_chunks=5, workers=2)
    assert made == 3                   # 1, 3, 4 computed; 0 and 2 read
    whole, _ = run_stream(synthetic, files=None, num_chunks=5)
    for k in whole:
        assert torch.equal(rows[k], whole[k]), k
    assert not files.parts.exists() and files.path.is_file()


def test_bad_engine_arguments():
    with pytest.raises(ValueError, match="engine"):
        run_stream(synthetic, files=None, need=4, engine="dask")
    with pytest.raises(ValueError, match="ray_address"):
        run_stream(synthetic, files=None, need=4, ray_address="127.0.0.1:6379")
    with pytest.raises(ValueError, match="workers"):
        run_stream(synthetic, files=None, need=4, workers=True)


@pytest.mark.integration
def test_ray_local_and_cluster_address_equal_one_process(tmp_path):
    ray = pytest.importorskip("ray")
    one = reach().dataset(40, seed=4, cache_dir=False, progress=False)
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
    try:
        # a local Ray initialised by the caller, written through the cache
        on_ray = reach().dataset(40, seed=4, cache_dir=tmp_path, progress=False, engine="ray")
        for f in ("q", "x", "cost"):
            same(getattr(on_ray, f), getattr(one, f))
        assert (tmp_path / "custom_random_seed4.pt").is_file()
        assert not (tmp_path / "custom_random_seed4.parts").exists()
        # another driver connecting to this running cluster by its address (data.ray_address)
        address = ray.get_runtime_context().gcs_address
        out = tmp_path / "driver.json"
        code = ("import json, sys, torch; sys.path.insert(0, sys.argv[3]); "
                "from tests.skills.test_cache import reach; "
                "d = reach().dataset(40, seed=4, cache_dir=False, progress=False, engine='ray', "
                "ray_address=sys.argv[1]); "
                "json.dump({'q': d.q.tolist(), 'x': d.x.tolist()}, open(sys.argv[2], 'w'))")
        env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
        proc = subprocess.run([sys.executable, "-c", code, address, str(out), str(REPO)],
                              timeout=300, env=env, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        driver = json.loads(out.read_text())
        assert torch.equal(torch.tensor(driver["q"], dtype=one.q.dtype), one.q)
        assert torch.equal(torch.tensor(driver["x"], dtype=one.x.dtype), one.x)
        with pytest.raises(ValueError, match="ray_address"):
            reach().dataset(4, cache_dir=False, progress=False, engine="ray",
                            ray_address="10.0.0.1:1")
    finally:
        if started:
            ray.shutdown()
