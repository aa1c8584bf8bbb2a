"""The oracle's time per target for each skill, batched, against scipy's SLSQP solving the same
targets one by one from the same number of random starts (a conventional per-target optimiser);
and dataset generation with 2 worker processes against 1 (same chunks, bit-identical data).

Prints tables and writes bench/results/oracle.json and oracle_workers.json.
Usage: python bench/bench_oracle.py [--quick] [--workers-only]
"""
from __future__ import annotations

import argparse
import math

import numpy as np
import torch
from common import table, timed, write
from scipy.optimize import minimize

import torchmanifold as tm


def slsqp(skill, x: torch.Tensor, starts: int, seed: int = 0):
    """Per-target SLSQP with autograd gradients; best of ``starts`` random starts."""
    lo, hi = skill.robot.lower.numpy(), skill.robot.upper.numpy()
    rng = np.random.default_rng(seed)

    def fun(v):
        q = torch.tensor(v[None], dtype=torch.float64, requires_grad=True)
        j = skill.cost(q).sum()
        (g,) = torch.autograd.grad(j, q)
        return float(j.detach()), g[0].numpy()

    costs, oks = [], []
    for target in x:
        tgt = target.numpy()

        def con(v):
            return skill.task(torch.tensor(v[None], dtype=torch.float64))[0].numpy() - tgt

        def con_jac(v):
            q = torch.tensor(v[None], dtype=torch.float64)
            return torch.autograd.functional.jacobian(lambda z: skill.task(z)[0], q)[:, 0].numpy()

        best = math.inf
        for _ in range(starts):
            v0 = lo + rng.random(len(lo)) * (hi - lo)
            res = minimize(fun, v0, jac=True, method="SLSQP", bounds=list(zip(lo, hi)),
                           constraints=[{"type": "eq", "fun": con, "jac": con_jac}],
                           options={"maxiter": 200, "ftol": 1e-12})
            if res.success and np.linalg.norm(con(res.x)) <= 1e-6:
                best = min(best, float(res.fun))
        costs.append(best)
        oks.append(math.isfinite(best))
    return np.array(costs), np.array(oks)


def main(quick: bool = False):
    rows = []
    for name, n_batch, n_base in [("arm3_min_norm", 64, 16), ("arm3_weighted", 64, 16),
                                  ("kuka_tray", 32, 4)]:
        if quick:
            n_batch, n_base = n_batch // 4, max(2, n_base // 4)
        skill = tm.load_skill(name)
        x = skill.sample(n_batch, torch.Generator().manual_seed(0))
        sol, t_ours = timed(lambda: skill.solve(x, generator=torch.Generator().manual_seed(1),
                                                warn_ties=False))
        (base_cost, base_ok), t_base = timed(lambda: slsqp(skill, x[:n_base], skill.oracle.starts))
        ours_cost = sol.cost[:n_base].numpy()
        both = base_ok & sol.ok[:n_base].numpy()
        rows.append({
            "skill": name, "targets": n_batch, "starts": skill.oracle.starts,
            "ours_s_per_target": t_ours / n_batch, "slsqp_s_per_target": t_base / n_base,
            "speedup": (t_base / n_base) / (t_ours / n_batch),
            "ours_success": float(sol.ok.double().mean()), "slsqp_success": float(base_ok.mean()),
            "max_residual": float(sol.residual[sol.ok].max()),
            "slsqp_cost_minus_ours_max": float((base_cost[both] - ours_cost[both]).max()) if both.any() else float("nan"),
        })
    print(table(rows, list(rows[0])))
    print("speedup = SLSQP time per target / batched oracle time per target (same starts); "
          "slsqp_cost_minus_ours_max > 0 means SLSQP ended at a worse optimum somewhere")
    print("wrote", write("oracle", rows))


def bench_workers(quick: bool = False, workers: int = 2):
    """One uncached dataset generated with 1 worker and with ``workers`` worker processes."""
    rows = []
    for name, n in [("arm3_weighted", 128), ("kuka_tray", 64)]:
        skill = tm.load_skill(name)
        skill.chunk_size = 16 if quick else 32            # several chunks per dataset either way
        n = n // 4 if quick else n
        one, t_one = timed(lambda: skill.dataset(n, seed=0, cache_dir=False, progress=False))
        many, t_many = timed(lambda: skill.dataset(n, seed=0, cache_dir=False, progress=False,
                                                   workers=workers))
        rows.append({"skill": name, "points": n, "chunk": skill.chunk_size,
                     "chunks": -(-n // skill.chunk_size), "workers": workers,
                     "one_worker_s": t_one, "workers_s": t_many, "speedup": t_one / t_many,
                     "bit_identical": bool(torch.equal(one.q, many.q)
                                           and torch.equal(one.x, many.x))})
    print(table(rows, list(rows[0])))
    print(f"speedup = time with 1 worker / time with {workers} worker processes "
          f"(os.cpu_count() = {__import__('os').cpu_count()})")
    print("wrote", write("oracle_workers", rows))


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true")
    p.add_argument("--workers-only", action="store_true")
    args = p.parse_args()
    if not args.workers_only:
        main(args.quick)
    bench_workers(args.quick)
