"""This checkout's solvers against another checkout's (the baseline, e.g. main before a change),
in one process, on the same inputs, in interleaved rounds.

The baseline's package is copied to a temporary folder under the name ``torchmanifold_base``
(its internal references renamed), so that both import side by side. Each round times, for
both packages: ``tm.geodesic`` on B = 1024 arm3_min_norm queries (T = 20) and a loop of single
calls on the first ``--singles`` of them (their per-query time, scaled to 1024: the batching
ratio), ``tm.projection`` of 10 000 perturbed states (per state; the largest difference
between the two packages' projections is printed), and one ``ManifoldController.step`` for
one robot (median of 300 steps) on arm3_min_norm (d = 2) and kuka_tray (500 states, d = 3 and
4). Each number is the median over the rounds (interleaved, so that a change of load hits
both), and the before/after ratios are medians of the rounds' ratios. ``--quick``: 1 round,
16 single queries, 2 000 projected states. Prints a table, writes
bench/results/before_after.json.

With ``--demonstrations`` it times instead ``DemonstrationPlanner.from_start`` (walk and graph
replay) on bench_lfd's workloads — Table IV's 18 start changes of a LASA shape (Angle, Snake), the
54 of pick_place — fitted in each package alike (best of ``--repeat`` calls per round), prints
the largest difference between the two packages' motions, and writes
bench/results/before_after_demonstrations.json.

With ``--latency`` it times single calls instead, on a kuka_tray model (shipped data, n = 500,
d = 3, K = 20): the median of 60 calls of ``tm.geodesic`` (T = 20) and of ``tm.project`` for one
query, and one B = 1024 geodesic call per query; writes bench/results/before_after_latency.json.

With ``--oracle`` it times instead the oracle's datasets (bench/before_after_oracle.py: the
7-DoF user case of examples/ and kuka_tray, the audit, the cost differences) and writes
bench/results/before_after_oracle.json.

Usage: python bench/bench_before_after.py --baseline /path/to/other/checkout [--rounds 3] [--quick]
       [--demonstrations [--repeat 20] | --latency | --oracle] [--baseline-commit REV]
       [--record NAME]
"""
from __future__ import annotations

import argparse
import importlib
import re
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from common import git_state, section, table, write


def baseline_package(checkout: Path, into: Path):
    """Copy checkout/torchmanifold to into/torchmanifold_base, renamed, and import it (its
    shipped datasets are read from the checkout's data/shipped)."""
    import os
    os.environ.setdefault("TORCHMANIFOLD_SHIPPED", str(checkout / "data" / "shipped"))
    dst = into / "torchmanifold_base"
    shutil.copytree(checkout / "torchmanifold", dst,
                    ignore=shutil.ignore_patterns("__pycache__"))
    for f in dst.rglob("*.py"):
        # the package's name, not the text of the chunk seeds ("torchmanifold-chunk/..."):
        # the baseline draws the same targets and starts
        f.write_text(re.sub(r"\btorchmanifold\b(?!-)", "torchmanifold_base", f.read_text()))
    sys.path.insert(0, str(into))
    return importlib.import_module("torchmanifold_base")


def setup(tm, n_proj: int):
    skill = tm.load_skill("arm3_min_norm")
    data = skill.dataset(100, seed=0, progress=False)
    pool = skill.pool_dataset(progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    g = torch.Generator().manual_seed(0)
    i = torch.randint(0, len(pool), (1024,), generator=g)
    j = (i + 1 + torch.randint(0, len(pool) - 1, (1024,), generator=g)) % len(pool)
    idx = torch.randint(0, len(pool), (n_proj,), generator=g)
    q = pool.q[idx] + 0.2 * torch.randn(n_proj, 3, generator=g, dtype=torch.float64)
    tm.geodesic(model, pool.q[i[:4]], pool.q[j[:4]])                     # warm up
    return {"tm": tm, "model": model, "start": pool.q[i], "goal": pool.q[j], "q": q,
            "controllers": controllers(tm, model, skill, data)}


def controllers(tm, arm3_model, arm3_skill, arm3_data) -> list:
    """[(label, ManifoldController reset to a plan)] for arm3_min_norm (d = 2) and kuka_tray
    (500 states, K = 20, d = 3 and 4)."""
    from importlib import import_module
    control = import_module(tm.__name__ + ".control")

    def reset(model, skill, data):
        ctl = control.ManifoldController(model, skill=skill)
        ctl.reset(data.q[:1], data.q[1:2])
        return ctl
    out = [("arm3_d2", reset(arm3_model, arm3_skill, arm3_data))]
    kuka = tm.load_skill("kuka_tray")
    data = kuka.dataset(500, seed=0, progress=False)
    for d in (3, 4):
        out.append((f"kuka_d{d}", reset(tm.fit_manifold(data, d=d, num_kernels=20, seed=0),
                                        kuka, data)))
    return out


def clock(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def one_round(s, singles: int) -> dict:
    tm, model, start, goal = s["tm"], s["model"], s["start"], s["goal"]
    batched = clock(lambda: tm.geodesic(model, start, goal))

    def loop():
        for k in range(singles):
            tm.geodesic(model, start[k:k + 1], goal[k:k + 1])
    single = clock(loop) / singles
    t0 = time.perf_counter()
    s["last_projection"] = tm.projection(model, s["q"]).q
    out = {"batched_1024_s": batched, "single_ms": 1e3 * single,
           "batching_ratio": 1024 * single / batched,
           "projection_us_per_state": 1e6 * (time.perf_counter() - t0) / len(s["q"])}
    steps = 300
    for label, ctl in s["controllers"]:
        refs = [ctl.reference(k / steps)[0] for k in range(steps)]
        per = []
        for k, r in enumerate(refs):
            t0 = time.perf_counter()
            ctl.step(r, k / steps, 1.0 / steps)
            per.append(time.perf_counter() - t0)
        out[f"step_us_{label}"] = 1e6 * statistics.median(per)
    return out


def median_rows(rounds: dict) -> tuple[list[str], list[dict]]:
    """(the timed keys, rows): each checkout's median over the rounds, then the median of the
    rounds' baseline / this ratios (interleaved rounds: a change of load hits both)."""
    keys = list(rounds["this"][0])
    rows = [{"code": name, **{k: statistics.median(x[k] for x in rounds[name]) for k in keys}}
            for name in ("baseline", "this")]
    rows.append({"code": "baseline / this", **{k: statistics.median(
        b[k] / t[k] for b, t in zip(rounds["baseline"], rounds["this"])) for k in keys}})
    return keys, rows


DEMONSTRATION_SETS = ("lasa:Angle", "lasa:Snake", "pick_place")


def demonstration_setup(tm) -> list:
    """[(label, planner, starts, goals)]: bench_lfd's queries (every start change of Table IV)
    for the walk and the graph replay on each of DEMONSTRATION_SETS."""
    import numpy as np
    lfd = importlib.import_module(tm.__name__ + ".experiments._lfd")
    out = []
    for name in DEMONSTRATION_SETS:
        skill = tm.load_skill(name)
        data = skill.dataset(per_demo=lfd.PER_DEMO)
        model = tm.fit_manifold(data, d=1, num_kernels=lfd.kernels_for(name), seed=0,
                                radius=1e-6 * skill.extent)
        off = np.concatenate([lfd.offsets(skill.dim) * lfd.SIZES[size] * skill.extent
                              for size in ("small", "large")])
        starts = torch.as_tensor(skill.starts[0].numpy() + off)
        goals = skill.goal.expand(len(starts), -1).contiguous()
        for method in ("walk", "graph"):
            planner = tm.DemonstrationPlanner(model, data, method=method)
            planner.from_start(starts[:2], goals[:2])                      # warm up
            out.append((f"{name}:{method}", planner, starts, goals))
    return out


def demonstration_round(rows: list, repeat: int) -> dict:
    """{label_ms: best of ``repeat`` from_start calls} and the motions of the last calls."""
    out, motions = {}, {}
    for label, planner, starts, goals in rows:
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            gen = planner.from_start(starts, goals)
            best = min(best, time.perf_counter() - t0)
        out[f"{label}_ms"] = 1e3 * best
        motions[label] = gen.trajectory
    return out, motions


def demonstrations(args, tm_new) -> None:
    """The ``--demonstrations`` mode (see the module docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        tm_base = baseline_package(args.baseline.resolve(), Path(tmp))
        both = {"baseline": demonstration_setup(tm_base), "this": demonstration_setup(tm_new)}
        rounds, motions = {"baseline": [], "this": []}, {}
        for r in range(args.rounds):
            for name in (("baseline", "this") if r % 2 == 0 else ("this", "baseline")):
                times, motions[name] = demonstration_round(both[name], args.repeat)
                rounds[name].append(times)
    diff = max(float((motions["baseline"][k] - motions["this"][k]).abs().max())
               for k in motions["this"])
    keys, rows = median_rows(rounds)
    cols = ["code", *keys]
    print(table([{c: r[c] for c in cols} for r in rows], cols))
    print(f"motions: largest difference between the two checkouts {diff:.2e}")
    sections = [section("DemonstrationPlanner.from_start (ms, best of --repeat calls)", rows[:2],
                        cols),
                section("baseline / this", rows[2:], cols, ratio_columns=keys,
                        note="the median of the rounds' ratios (> 1: this checkout is faster); "
                             f"motions' largest difference {diff:.2e}")]
    print("saved", write(args.record or "before_after_demonstrations", sections, vars(args),
                         extra={"rounds": rounds, "motion_max_difference": diff,
                                "baseline_commit": baseline_commit(args)},
                         title="DemonstrationPlanner against another checkout"))


LATENCY_CALLS = 60


def baseline_commit(args) -> str | None:
    """The baseline's commit: its git state, else ``--baseline-commit`` (an export)."""
    return git_state(args.baseline.resolve())[0] or args.baseline_commit


def latency_setup(tm) -> dict:
    """The single-call workload: a kuka_tray model (shipped data, n = 500, d = 3, K = 20), 20
    pairs of its training states, 20 perturbed states and a B = 1024 batch of pairs."""
    skill = tm.load_skill("kuka_tray")
    data = skill.dataset(500, seed=0, progress=False)
    model = tm.fit_manifold(data, d=3, num_kernels=20, seed=0)
    g = torch.Generator().manual_seed(0)
    ij = torch.randint(0, len(data.q), (1024, 2), generator=g)
    noise = 0.05 * torch.randn(20, data.q.shape[1], generator=g, dtype=torch.float64)
    return {"tm": tm, "model": model, "start": data.q[ij[:, 0]], "goal": data.q[ij[:, 1]],
            "perturbed": data.q[ij[:20, 0]] + noise}


def latency_round(s) -> dict:
    """Medians of LATENCY_CALLS single calls (after warm-up) and the per-query time of one
    batched call."""
    tm, model, start, goal, q = s["tm"], s["model"], s["start"], s["goal"], s["perturbed"]
    calls = {"geodesic_ms": lambda k: tm.geodesic(model, start[k:k + 1], goal[k:k + 1],
                                                  num_points=20),
             "project_ms": lambda k: tm.project(model, q[k:k + 1])}
    out = {}
    for name, call in calls.items():
        for k in range(3):
            call(k)
        per = []
        for k in range(LATENCY_CALLS):
            t0 = time.perf_counter()
            call(k % 20)
            per.append(time.perf_counter() - t0)
        out[name] = 1e3 * statistics.median(per)
    t0 = time.perf_counter()
    tm.geodesic(model, start, goal, num_points=20)
    out["batched_1024_us_per_query"] = 1e6 * (time.perf_counter() - t0) / len(start)
    return out


def latency(args, tm_new) -> None:
    """The ``--latency`` mode (see the module docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        tm_base = baseline_package(args.baseline.resolve(), Path(tmp))
        both = {"baseline": latency_setup(tm_base), "this": latency_setup(tm_new)}
        rounds = {"baseline": [], "this": []}
        for r in range(args.rounds):
            for name in (("baseline", "this") if r % 2 == 0 else ("this", "baseline")):
                rounds[name].append(latency_round(both[name]))
    keys, rows = median_rows(rounds)
    cols = ["code", *keys]
    print(table(rows, cols))
    sections = [section("Single calls on kuka_tray (D = 7, d = 3, K = 20; T = 20): median ms of "
                        f"{LATENCY_CALLS} calls; one B = 1024 geodesic call per query", rows[:2],
                        cols),
                section("baseline / this", rows[2:], cols, ratio_columns=keys,
                        note="the median of the rounds' ratios (> 1: this checkout is faster)")]
    print("saved", write(args.record or "before_after_latency", sections, vars(args),
                         extra={"rounds": rounds,
                                "baseline_commit": baseline_commit(args)},
                         title="Single-call latency against another checkout"))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, type=Path,
                        help="a checkout whose torchmanifold/ is the baseline")
    parser.add_argument("--baseline-commit", default=None,
                        help="the baseline's commit, recorded where --baseline is an export "
                             "rather than a git checkout")
    parser.add_argument("--record", default=None,
                        help="the results file's name (default: before_after, "
                             "before_after_demonstrations or before_after_latency), so that a "
                             "comparison does not replace another one's record")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--singles", type=int, default=128)
    parser.add_argument("--projection-states", type=int, default=10_000)
    parser.add_argument("--quick", action="store_true",
                        help="1 round, 16 single queries, 2 000 projected states")
    parser.add_argument("--demonstrations", action="store_true",
                        help="time DemonstrationPlanner.from_start instead")
    parser.add_argument("--repeat", type=int, default=20,
                        help="--demonstrations: calls per round (the best counts)")
    parser.add_argument("--latency", action="store_true",
                        help="time single calls on a kuka_tray model instead")
    parser.add_argument("--oracle", action="store_true",
                        help="time the oracle's datasets instead (before_after_oracle.py)")
    args = parser.parse_args()
    if args.oracle:
        from before_after_oracle import oracle
        return oracle(args, baseline_package)
    if args.quick:
        args.rounds, args.singles, args.projection_states = 1, 16, 2000
    import torchmanifold as tm_new
    if args.demonstrations:
        return demonstrations(args, tm_new)
    if args.latency:
        return latency(args, tm_new)
    with tempfile.TemporaryDirectory() as tmp:
        tm_base = baseline_package(args.baseline.resolve(), Path(tmp))
        both = {"baseline": setup(tm_base, args.projection_states),
                "this": setup(tm_new, args.projection_states)}
        rounds = {"baseline": [], "this": []}
        for r in range(args.rounds):
            for name in (("baseline", "this") if r % 2 == 0 else ("this", "baseline")):
                rounds[name].append(one_round(both[name], args.singles))
        diff = float((both["baseline"]["last_projection"]
                      - both["this"]["last_projection"]).abs().max())
    keys, rows = median_rows(rounds)
    print(table(rows, ["code", *keys]))
    print(f"projections: largest difference between the two checkouts {diff:.2e}")
    sections = [
        section("medians", rows[:2], ["code", *keys],
                note=f"median over {args.rounds} interleaved rounds; baseline: {args.baseline}"),
        section("ratios", rows[2:], ["code", *keys], ratio_columns=keys,
                note="baseline / this, the median of the rounds' ratios (of a time, > 1: this "
                     "checkout is faster); "
                     f"projections' largest difference {diff:.2e}")]
    print("saved", write(args.record or "before_after", sections, vars(args),
                         extra={"rounds": rounds, "projection_max_difference": diff,
                                "baseline_commit": baseline_commit(args)}))


if __name__ == "__main__":
    main()
