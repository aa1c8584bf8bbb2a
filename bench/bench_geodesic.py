"""Planning time of ``tm.geodesic``.

1. Batching: one call for B = 1, 16, 256, 1024 arm3_min_norm queries (T = 20) against a loop of
   B single-query calls on the same queries, in interleaved rounds (medians of the times and of
   the rounds' ratios, with their range; the ratios in wall time and in this process's CPU
   time, which leaves out the waits for a core that other processes cause).
2. Planning against the oracle (the paper's comparison, §V-B4 and Table II): the time of one
   geodesic of T = 20 waypoints, planned alone, against the oracle's time to solve the same
   T waypoints (their task points, in one batched call) — for arm3_min_norm, arm3_weighted and
   kuka_tray (d = 3, its solution set's dimension, and d = 4, the paper's setting).

``--quick``: B up to 256, 3 rounds each, 2 paths per skill. Prints tables, writes
bench/results/geodesic.json (with ``--batching``, the batching table alone:
bench/results/geodesic_batching.json). Usage:
python bench/bench_geodesic.py [--quick] [--batching [--rounds N]]
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch
from common import section, table, timed, write

import torchmanifold as tm

MODELS = {"arm3_min_norm": (100, 2, 10), "arm3_weighted": (100, 2, 10), "kuka_tray": (500, 4, 20)}


def on_manifold_queries(data, n: int, seed: int):
    """n (start, goal) pairs of distinct training states: ((n, D), (n, D))."""
    g = torch.Generator().manual_seed(seed)
    i = torch.randint(0, len(data), (n,), generator=g)
    j = (i + 1 + torch.randint(0, len(data) - 1, (n,), generator=g)) % len(data)
    return data.q[i], data.q[j]


def fitted(skill_name: str, d: int | None = None):
    n, default_d, k = MODELS[skill_name]
    skill = tm.load_skill(skill_name)
    if skill.pool is not None and skill_name == "arm3_min_norm":
        data = skill.dataset(n, seed=0)
        pool = skill.pool_dataset()
    else:
        data = skill.dataset(n, seed=0)
        pool = data
    return skill, pool, tm.fit_manifold(data, d=d or default_d, num_kernels=k, seed=0)


def cpu_timed(fn):
    """(result, wall seconds, CPU seconds of this process): the CPU time does not count the
    time the process waits for a core."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def batching(quick: bool, rounds_large: int = 3):
    """Per B: rounds of (one batched call, a loop of B single calls) on the same queries,
    interleaved so that both see the same load; the median of the rounds' times and of their
    ratios, in wall time and in the process's CPU time (which leaves out the waits for a core
    that other processes cause)."""
    skill, pool, model = fitted("arm3_min_norm")
    sizes = [1, 16, 256] if quick else [1, 16, 256, 1024]
    start, goal = on_manifold_queries(pool, max(sizes), seed=0)
    tm.geodesic(model, start[:4], goal[:4])                               # warm up
    rows = []
    for b in sizes:
        rounds = 3 if quick else (rounds_large if b >= 256 else 5)
        t_batch, t_loop, ratios, cpu_ratios = [], [], [], []
        for _ in range(rounds):
            res, tb, cb = cpu_timed(lambda: tm.geodesic(model, start[:b], goal[:b]))

            def loop(b=b):
                for i in range(b):
                    tm.geodesic(model, start[i:i + 1], goal[i:i + 1])
            _, tl, cl = cpu_timed(loop)
            t_batch.append(tb)
            t_loop.append(tl)
            ratios.append(tl / tb)
            cpu_ratios.append(cl / cb)
        tb, tl = statistics.median(t_batch), statistics.median(t_loop)
        rows.append({"B": b, "rounds": rounds, "batched_s": tb, "loop_s": tl,
                     "per_query_batched_ms": 1e3 * tb / b, "per_query_loop_ms": 1e3 * tl / b,
                     "speedup": statistics.median(ratios),
                     "speedup_min": min(ratios), "speedup_max": max(ratios),
                     "speedup_cpu": statistics.median(cpu_ratios),
                     "speedup_cpu_min": min(cpu_ratios), "speedup_cpu_max": max(cpu_ratios),
                     "converged": float(res.converged.float().mean()),
                     "mean_iterations": float(res.iterations.float().mean())})
        print(table(rows[-1:], list(rows[-1])), flush=True)
    return rows


def against_oracle(quick: bool):
    rows = []
    cases = [("arm3_min_norm", None), ("arm3_weighted", None), ("kuka_tray", 3), ("kuka_tray", 4)]
    for name, d in cases:
        skill, pool, model = fitted(name, d)
        paths = 2 if quick else (4 if name == "kuka_tray" else 8)
        start, goal = on_manifold_queries(pool, paths, seed=1)
        tm.geodesic(model, start[:1], goal[:1])                          # warm up
        plan_times, oracle_times = [], []
        for i in range(paths):
            res, t = timed(lambda i=i: tm.geodesic(model, start[i:i + 1], goal[i:i + 1],
                                                   num_points=20), repeat=3)
            plan_times.append(t)
            targets = skill.task(res.path[0])                            # (T, m)
            sol, t_oracle = timed(lambda: skill.solve(targets))
            oracle_times.append(t_oracle)
        plan, oracle = statistics.mean(plan_times), statistics.mean(oracle_times)
        rows.append({"skill": name, "d": model.d, "paths": paths, "T": 20,
                     "geodesic_ms": 1e3 * plan, "oracle_s": oracle, "speedup": oracle / plan})
    return rows


BATCHING_NOTE = ("speedup = loop of B single calls / one batched call, median of the rounds' "
                 "ratios (with their range), in wall time and in this process's CPU time")
ORACLE_NOTE = "speedup = the oracle's time for the T waypoints / one geodesic's time"


def main(quick: bool = False, only_batching: bool = False, rounds: int = 3):
    settings = {"quick": quick, "batching": only_batching, "rounds": rounds}
    rows_b = batching(quick, rounds)
    if only_batching:
        print("saved", write("geodesic_batching",
                             [section("batching", rows_b, note=BATCHING_NOTE)], settings))
        return
    print(table(rows_b, list(rows_b[0])))
    rows_o = against_oracle(quick)
    print(table(rows_o, list(rows_o[0])))
    print("saved", write("geodesic", [section("batching", rows_b, note=BATCHING_NOTE),
                                      section("oracle", rows_o, note=ORACLE_NOTE)], settings))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="B up to 256, 3 rounds, 2 paths per skill")
    parser.add_argument("--batching", action="store_true",
                        help="only the batching table (bench/results/geodesic_batching.json)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds for B >= 256")
    args = parser.parse_args()
    main(args.quick, args.batching, args.rounds)
