"""Peak memory of large batches: ``tm.projection`` of 10⁶ states of an arm3_min_norm model and
10⁵ states of a kuka_tray model (D = 7, d = 3, K = 20), solved in chunks (the library's
default) and as one batch (chunks disabled), each case in a fresh process.

The figure of a case is the rise of the process's peak resident set (VmHWM) over its value
after the model was fitted and the states drawn; the chunked results are compared with the
whole batch's where both ran (largest difference of the projections).

Usage: python bench/bench_memory.py [--quick] (--quick: a tenth of the states)
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from common import REPO, section, table, write

CASES = {"arm3": 1_000_000, "kuka": 100_000}

CHILD = r"""
import json, sys, time, torch
torch.set_num_threads(1)
import torchmanifold as tm
from torchmanifold.planning import batch
which, n, chunked, out = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4]
if not chunked:
    batch.CHUNK_QUERIES = 1 << 62
if which == "kuka":
    skill = tm.load_skill("kuka_tray"); data = skill.dataset(500, seed=0, progress=False)
    model = tm.fit_manifold(data, d=3, num_kernels=20, seed=0)
else:
    skill = tm.load_skill("arm3_min_norm"); data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
g = torch.Generator().manual_seed(0)
q = data.q[torch.randint(0, len(data.q), (n,), generator=g)]
q = q + 0.05 * torch.randn(q.shape, generator=g, dtype=q.dtype)
tm.projection(model, q[:8])
def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) * 1024
base = hwm()
t0 = time.perf_counter()
proj = tm.projection(model, q).q
seconds = time.perf_counter() - t0
torch.save(proj[:: max(1, n // 1000)].clone(), out + ".pt")
json.dump({"base_mb": base / 2**20, "peak_above_mb": (hwm() - base) / 2**20,
           "seconds": seconds}, open(out, "w"))
"""


def run_case(which: str, n: int, chunked: bool, tmp: Path) -> dict:
    out = tmp / f"{which}_{int(chunked)}.json"
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    subprocess.run([sys.executable, "-c", CHILD, which, str(n), "1" if chunked else "0",
                    str(out)], check=True, env=env)
    return json.loads(out.read_text())


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a tenth of the states")
    args = parser.parse_args()
    import torch
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for which, n in CASES.items():
            n = n // 10 if args.quick else n
            got = {c: run_case(which, n, c, tmp) for c in (True, False)}
            diff = float((torch.load(tmp / f"{which}_1.json.pt")
                          - torch.load(tmp / f"{which}_0.json.pt")).abs().max())
            rows.append({"model": which, "states": n,
                         "chunked_peak_mb": got[True]["peak_above_mb"],
                         "whole_peak_mb": got[False]["peak_above_mb"],
                         "whole / chunked": got[False]["peak_above_mb"]
                         / max(got[True]["peak_above_mb"], 1e-9),
                         "chunked_s": got[True]["seconds"], "whole_s": got[False]["seconds"],
                         "max_difference": diff})
    cols = list(rows[0])
    print(table(rows, cols))
    print("saved", write("memory", [section(
        "tm.projection: peak memory above the loaded model (MB), chunked and whole", rows, cols,
        ratio_columns=["whole / chunked"],
        note="VmHWM of a fresh process per case; max_difference: the projections' largest "
             "difference (every 1000th state)")], vars(args),
        title="Peak memory of large batches"))


if __name__ == "__main__":
    main()
