"""Fit a planted sphere cap with the autograd solver on two CPU processes (DDP) and, on rank 0, write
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


def planted_cap(n: int, seed: int = 0):
    """(n, 3) points of the unit sphere's cap of polar angle < 60° and their unit normals (n, 3)
    (curved: its fit has one best Θ, which a plane's, with a flat valley of optima, lacks)."""
    import math

    g = torch.Generator().manual_seed(seed)
    c = 1 - torch.rand(n, generator=g, dtype=torch.float64) * (1 - math.cos(math.pi / 3))
    s = (1 - c ** 2).clamp_min(0).sqrt()
    phi = torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi
    x = torch.stack([s * phi.cos(), s * phi.sin(), c], 1)
    return x, x.clone()


#: the fit's arguments (the test fits the same on one process): full-batch L-BFGS, to a
#: stationarity of 1e-6 (the nearly symmetric cap converges slowly beyond it)
FIT = dict(solver="autograd", max_iter=80, seed=0, tol=1e-6)


def main(out: str, strategy: str = "ddp") -> None:
    torch.set_num_threads(1)
    from lightning.pytorch.utilities import rank_zero_only

    from torchmanifold.manifold import fit_manifold

    x, normal = planted_cap(100)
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
            sines = (normal[:, None, :] @ model.orthonormal_basis(x)).squeeze(1).norm(dim=-1)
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
