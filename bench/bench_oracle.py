"""The oracle's time per target for each skill, batched, against scipy's SLSQP solving the same
targets one by one from the same number of random starts (a conventional per-target optimiser);
and dataset generation with 2 worker processes against 1 (same chunks, bit-identical data).

``--quick``: a quarter of the targets and smaller datasets for the worker ratio.

Prints tables and writes bench/results/oracle.json and oracle_workers.json (``--workers-only``:
oracle_workers.json alone, oracle.json is kept).
Usage: python bench/bench_oracle.py [--quick] [--workers-only] [--workers N] [--ray]
(the 1- vs 2-worker ratio alone: python bench/bench_oracle.py --workers-only; with --ray also
engine=ray on a local Ray)
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch
from common import section, table, timed, write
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
    note = ("speedup = SLSQP time per target / the batched oracle's time per target (same "
            "starts); slsqp_cost_minus_ours_max > 0: SLSQP ended at a worse optimum somewhere")
    print("wrote", write("oracle", [section("targets", rows, note=note)], {"quick": quick},
                         title="The oracle's time per target, batched, against scipy's SLSQP "
                               "one target at a time"))


def _cpu_seconds() -> float:
    """CPU seconds used so far by this process and its finished children."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _warm() -> int:
    """A Ray task that loads torchmanifold in its worker (and holds it a moment, so that each
    warm-up task lands on its own worker)."""
    import torchmanifold  # noqa: F401

    time.sleep(0.5)
    return 0


def bench_workers(quick: bool = False, workers: int = 2, ray: bool = False):
    """One uncached dataset generated with 1 worker and with ``workers`` worker processes (and,
    with ``ray``, as Ray tasks on a local Ray of ``workers`` CPUs), on the same chunks: wall
    times, their ratio, and the CPU seconds each used (equal CPU and a ratio below the worker
    count mean the cores were shared with other load, not that the workers did extra work)."""
    import os

    cases = [("arm3_weighted", 256, 64), ("kuka_tray", 96, 32)]    # about 4 chunks each
    if quick:
        cases = [("arm3_weighted", 64, 16), ("kuka_tray", 32, 8)]
    engines = [("local", workers)]
    if ray:
        import ray as ray_module

        t0 = time.perf_counter()
        ray_module.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                        configure_logging=False)
        # start its worker processes (each imports torch) before timing: a cluster's are warm
        ray_module.get([ray_module.remote(num_cpus=1)(_warm).remote() for _ in range(workers)])
        print(f"ray.init (local, {workers} CPUs) and worker start: "
              f"{time.perf_counter() - t0:.1f} s (not counted)")
        engines.append(("ray", workers))
    rows = []
    load0 = os.getloadavg()[0]
    for name, n, chunk in cases:
        skill = tm.load_skill(name)
        skill.chunk_size = chunk
        skill.chunk_rows("random", 0, 0)          # warm caches, as a worker inherits them
        c0 = _cpu_seconds()
        one, t_one = timed(lambda: skill.dataset(n, seed=0, cache_dir=False, progress=False))
        cpu_one = _cpu_seconds() - c0
        for engine, w in engines:
            c0 = _cpu_seconds()
            many, t_many = timed(lambda: skill.dataset(n, seed=0, cache_dir=False,
                                                       progress=False, workers=w,
                                                       engine=engine))
            rows.append({"skill": name, "points": n, "chunk": chunk,
                         "chunks": -(-round(n / one.meta["success_rate"]) // chunk),
                         "engine": engine, "workers": w, "one_worker_s": t_one,
                         "workers_s": t_many, "speedup": t_one / t_many,
                         "cpu_one_s": cpu_one,
                         "cpu_workers_s": (_cpu_seconds() - c0) if engine == "local" else None,
                         "bit_identical": bool(torch.equal(one.q, many.q)
                                               and torch.equal(one.x, many.x)
                                               and torch.equal(one.cost, many.cost))})
    load1 = os.getloadavg()[0]
    print(table(rows, list(rows[0])))
    print(f"speedup = wall time with 1 worker / with {workers} (os.cpu_count() = "
          f"{os.cpu_count()}; 1-min load average {load0:.1f} before, {load1:.1f} after: a load "
          f"above 0 means other processes shared the cores). cpu_*_s: CPU seconds of this "
          f"process and its workers (ray's workers are not counted).")
    for r in rows:
        r.update(load_before=load0, load_after=load1, cpu_count=os.cpu_count())
    note = (f"speedup = wall time with 1 worker / with {workers}; cpu_*_s: CPU seconds of this "
            "process and its workers (Ray's workers are not counted)")
    print("wrote", write("oracle_workers", [section("workers", rows, note=note)],
                         {"quick": quick, "workers": workers, "ray": ray},
                         title=f"Dataset generation with {workers} worker processes against 1"))
    if ray:
        ray_module.shutdown()


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="a quarter of the targets, smaller datasets for the worker ratio")
    p.add_argument("--workers-only", action="store_true")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ray", action="store_true", help="also time engine=ray on a local Ray")
    args = p.parse_args()
    if not args.workers_only:
        main(args.quick)
    bench_workers(args.quick, args.workers, args.ray)
