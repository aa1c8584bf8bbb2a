"""Regenerate the shipped datasets in data/shipped/ with the oracle (read-only data the cache
recognises by key; see torchmanifold/skills/cache.py).

Usage: python data/ship.py [NAME ...]       (default: all; about 15 minutes on one core)

The sizes are the largest that the tests, the experiments' --quick runs and train.py's default
configs ask for; smaller requests are prefixes of the same streams.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)

import torchmanifold as tm  # noqa: E402
from torchmanifold.skills.cache import shipped_data_dir  # noqa: E402

#: name -> how its stream is made (the sizes the tests, --quick runs and configs use)
SHIPPED = {
    "arm3_min_norm": lambda s, d: s.pool_dataset(cache_dir=d),                 # the 651 grid
    "arm3_weighted": lambda s, d: s.dataset(100, seed=0, cache_dir=d),
    "kuka_tray": lambda s, d: s.dataset(500, seed=0, cache_dir=d),
    "nao_walk_left": lambda s, d: s.steps(25, seed=0, cache_dir=d, progress=True),
    "nao_walk_right": lambda s, d: s.steps(25, seed=0, cache_dir=d, progress=True),
    "nao_balance": lambda s, d: s.dataset(500, seed=0, cache_dir=d),
    # the joint-limits study's two KUKA skills (experiments/joint_limits.py)
    "kuka_min_norm_wide": lambda s, d: s.dataset(300, seed=0, cache_dir=d),
    "kuka_min_norm_far": lambda s, d: s.dataset(300, seed=0, cache_dir=d),
}


def load(name: str):
    """The skill of a shipped stream: the registry's, or the joint-limits study's."""
    if name.startswith("kuka_min_norm_"):
        from torchmanifold.experiments.joint_limits import min_norm_skill

        return min_norm_skill(far=name.endswith("_far"))
    return tm.load_skill(name)


def main(names) -> None:
    out = shipped_data_dir()
    for name in names or SHIPPED:
        if name not in SHIPPED:
            raise SystemExit(f"unknown shipped dataset {name!r}; known: {', '.join(SHIPPED)}")
        skill = load(name)
        t0 = time.perf_counter()
        SHIPPED[name](skill, out)
        print(f"{name}: {time.perf_counter() - t0:.1f} s", flush=True)
    for path in sorted(Path(out).glob("*.pt")):
        print(f"{path.name}: {path.stat().st_size / 1024:.1f} KiB")


if __name__ == "__main__":
    main(sys.argv[1:])
