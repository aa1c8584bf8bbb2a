"""Fit a planted plane with the autograd solver on two CPU processes (DDP) and, on rank 0, write
the result as JSON to the path given on the command line.

Usage: ``python ddp_fit_script.py OUT.json [strategy]`` (strategy ``ddp`` by default, or
``ddp_spawn``). With ``ddp`` the second process writes its Θ to ``OUT.json.rank1``. Run by
``test_autograd_solver.py``; Lightning's ``ddp`` strategy re-launches this script for rank 1,
hence the ``__main__`` guard.
"""
from __future__ import annotations

import json
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402


def planted_plane(n: int, seed: int = 0):
    """(n, 3) points on z = 0.3x − 0.2y and the plane's unit normal (3,)."""
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(n, 2, generator=g, dtype=torch.float64) * 2 - 1
    x = torch.cat([xy, (0.3 * xy[:, 0] - 0.2 * xy[:, 1])[:, None]], 1)
    normal = torch.tensor([0.3, -0.2, -1.0], dtype=torch.float64)
    return x, normal / normal.norm()


#: the fit's arguments (the test fits the same on one process): full-batch L-BFGS
FIT = dict(solver="autograd", max_iter=80, seed=0)


def main(out: str, strategy: str = "ddp") -> None:
    torch.set_num_threads(1)
    from lightning.pytorch.utilities import rank_zero_only

    from torchmanifold.manifold import fit_manifold

    x, normal = planted_plane(100)
    model = fit_manifold(x, d=2, num_kernels=6, **FIT,
                         trainer_kwargs={"accelerator": "cpu", "devices": 2,
                                         "strategy": strategy})
    theta = model.theta.detach()
    if rank_zero_only.rank != 0:
        # the other rank only reports its Θ, to check that every rank holds the same one
        out = f"{out}.rank{rank_zero_only.rank}"
        result = {"theta_norm": float(theta.norm()), "theta": theta.flatten().tolist()}
    else:
        with torch.no_grad():
            sines = (normal @ model.orthonormal_basis(x)).norm(dim=-1)
        fit = model.meta["fit"]
        result = {"median_sine": float(sines.median()), "max_sine": float(sines.max()),
                  "theta_norm": float(theta.norm()), "theta": theta.flatten().tolist(),
                  "epochs": fit["iterations"], "best": fit["best"], "error": fit["error"],
                  "converged": fit["converged"], "stationarity": fit["stationarity"],
                  "final_objective": [row[-1] for row in fit["objective"]],
                  "strategy": strategy}
    tmp = out + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(result, fh)
    os.replace(tmp, out)


if __name__ == "__main__":
    main(*sys.argv[1:])
