"""Fit a planted surface with the ALS solver on two CPU processes (DDP, each holding half of the
edges) and write every rank's Θ and history as JSON: rank 0 to the path given on the command
line, rank r > 0 to ``OUT.json.rank<r>``.

Usage: ``python ddp_als_script.py OUT.json`` (run by ``test_shard.py``; Lightning's ``ddp``
strategy re-launches this script for rank 1, hence the ``__main__`` guard).
"""
from __future__ import annotations

import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402


def saddle(n: int, seed: int = 0) -> torch.Tensor:
    """(n, 3) float64 points on z = x² − y²/2 over [−1, 1]²."""
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(n, 2, generator=g, dtype=torch.float64) * 2 - 1
    return torch.cat([xy, (xy[:, :1] ** 2 - 0.5 * xy[:, 1:] ** 2)], 1)


SETTINGS = dict(d=2, num_kernels=8, seed=0, restarts=3)


def main(out: str) -> None:
    torch.set_num_threads(1)
    from lightning.pytorch.utilities import rank_zero_only

    from torchmanifold.manifold import fit_manifold, shard

    # count the all-reduces of the sums over edges (they run only when the edges are sharded)
    calls = []
    plain = shard.all_reduce_sum
    shard.all_reduce_sum = lambda t, group=None: calls.append(t.numel()) or plain(t, group)
    model = fit_manifold(saddle(150), **SETTINGS,
                         trainer_kwargs={"accelerator": "cpu", "devices": 2, "strategy": "ddp"})
    rank = rank_zero_only.rank
    fit = model.meta["fit"]
    result = {"rank": rank, "theta": model.theta.detach().flatten().tolist(),
              "objective": fit["objective"], "iterations": fit["iterations"],
              "best": fit["best"], "converged": fit["converged"], "reductions": len(calls)}
    path = out if rank == 0 else f"{out}.rank{rank}"
    with open(path + ".tmp", "w") as fh:
        json.dump(result, fh)
    os.replace(path + ".tmp", path)


if __name__ == "__main__":
    main(*sys.argv[1:])
