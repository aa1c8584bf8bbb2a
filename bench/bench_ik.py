"""Manifold inverse kinematics (tm.manifold_ik): latency, batched cost per solution and accuracy
against the oracle, for this checkout and a baseline checkout side by side.

The model is kuka_tray's (D = 7, d = 3, K = 20, fitted on the shipped n = 500 dataset, seed 0),
float64, one thread. Per interleaved round, for each package: the latency of one call on one
target (the median of ``--singles`` calls, each on another target) and the time per solution of
one call on B = ``--batch`` targets (the best of 3 calls). Held-out targets (sampled from the
skill's target box with another seed than the training data's) are solved once by each package
and by the skill's oracle (``skill.solve``); accuracy: the share of targets reached
(residual <= tol), residual quantiles, the manifold distance of the states
(``tm.manifold_distance`` of this checkout, for both; also from the IK's start, the training
state whose task point is nearest the target), and the task cost of the states against
the oracle's optimum of the same target (ratio J(q) / J(q*) and excess J(q) − J(q*)), over the
targets the oracle solved. Targets the oracle cannot reach (the manifold's reach) are counted
in the share reached.

The baseline's IK is ``torchmanifold_base.planning.ik.manifold_ik`` (its ``ok`` is not used: the
share reached is residual <= tol for both).

Usage: python bench/bench_ik.py --baseline /path/to/other/checkout [--rounds 5] [--singles 60]
       [--batch 1000] [--held-out 100] [--quick]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from common import git_state, section, table, write

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_before_after import baseline_package, median_rows  # noqa: E402

TOL = 1e-6


def setup(tm, targets_seed: int, batch: int, singles: int):
    skill = tm.load_skill("kuka_tray")
    data = skill.dataset(500, seed=0, progress=False)
    model = tm.fit_manifold(data, d=3, num_kernels=20, seed=0)
    ik = __import__(tm.__name__ + ".planning.ik", fromlist=["manifold_ik"]).manifold_ik
    g = torch.Generator().manual_seed(targets_seed)
    x = skill.sample(batch, g)
    ik(model, skill.task, x[:4], tol=TOL)                                # warm up
    for i in range(5):
        ik(model, skill.task, x[i:i + 1], tol=TOL)
    return {"skill": skill, "model": model, "ik": ik, "x": x, "singles": x[:singles]}


def one_round(s) -> dict:
    ik, model, task = s["ik"], s["model"], s["skill"].task
    times = []
    for i in range(len(s["singles"])):
        xi = s["singles"][i:i + 1]
        t0 = time.perf_counter()
        ik(model, task, xi, tol=TOL)
        times.append(time.perf_counter() - t0)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        ik(model, task, s["x"], tol=TOL)
        best = min(best, time.perf_counter() - t0)
    return {"single_ms": 1e3 * statistics.median(times),
            "batch_ms_per_solution": 1e3 * best / len(s["x"])}


def quantiles(v: torch.Tensor, prefix: str) -> dict:
    v = v.double()
    if len(v) == 0:
        return {}
    return {f"{prefix}_median": float(v.median()), f"{prefix}_p95": float(v.quantile(0.95)),
            f"{prefix}_max": float(v.max())}


def accuracy(tm_new, model, s, held: torch.Tensor, oracle) -> dict:
    """Accuracy of one package's IK on the held-out targets (see the module docstring);
    ``model``: this checkout's, for the manifold distance."""
    res = s["ik"](s["model"], s["skill"].task, held, tol=TOL)
    q = res.q
    resid = (s["skill"].task(q) - held).norm(dim=-1)
    dist = tm_new.manifold_distance(model, q)
    # the manifold through the IK's own start (the training state whose task point is nearest
    # the target, in both packages): the learnt field is not exactly integrable, so the
    # default start (q's nearest training state) may lie on a neighbouring leaf
    start = model.anchors[torch.cdist(held, s["skill"].task(model.anchors)).argmin(-1)]
    dist_start = tm_new.manifold_distance(model, q, start=start)
    ok = oracle.ok
    cost, best = s["skill"].cost(q[ok]), oracle.cost[ok]
    out = {"targets": len(held), "reached": float((resid <= TOL).double().mean()),
           **quantiles(resid, "residual"), **quantiles(dist, "manifold_distance"),
           **quantiles(dist_start, "distance_from_start"),
           "oracle_solved": int(ok.sum())}
    both = ok & (resid <= TOL)
    out.update(quantiles(cost / best, "cost_ratio"))
    out.update(quantiles(cost - best, "excess_cost"))
    out["cost_ratio_reached_median"] = float((s["skill"].cost(q[both]) / oracle.cost[both])
                                             .median()) if bool(both.any()) else float("nan")
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, type=Path,
                        help="a checkout whose torchmanifold/ is the baseline")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--singles", type=int, default=60)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--held-out", type=int, default=100)
    parser.add_argument("--quick", action="store_true",
                        help="2 rounds, 50 single calls, B = 200, 24 held-out targets")
    args = parser.parse_args()
    if args.quick:
        args.rounds, args.singles, args.batch, args.held_out = 2, 50, 200, 24
    import torchmanifold as tm_new
    with tempfile.TemporaryDirectory() as tmp:
        tm_base = baseline_package(args.baseline.resolve(), Path(tmp))
        both = {"baseline": setup(tm_base, 1, args.batch, args.singles),
                "this": setup(tm_new, 1, args.batch, args.singles)}
        rounds = {"baseline": [], "this": []}
        for r in range(args.rounds):
            for name in (("baseline", "this") if r % 2 == 0 else ("this", "baseline")):
                rounds[name].append(one_round(both[name]))
        skill = both["this"]["skill"]
        held = skill.sample(args.held_out, torch.Generator().manual_seed(7))
        t0 = time.perf_counter()
        oracle = skill.solve(held, generator=torch.Generator().manual_seed(0), warn_ties=False)
        oracle_s = time.perf_counter() - t0
        acc = {name: accuracy(tm_new, both["this"]["model"], both[name], held, oracle)
               for name in both}
    keys, rows = median_rows(rounds)
    rows, ratio = rows[:2], rows[2]
    print(table(rows + [ratio], ["code", *keys]))
    acc_rows = [{"code": name, **acc[name]} for name in ("baseline", "this")]
    acc_cols = ["code", "targets", "reached", "residual_median", "residual_p95", "residual_max",
                "manifold_distance_median", "manifold_distance_p95", "manifold_distance_max",
                "distance_from_start_median", "distance_from_start_p95",
                "distance_from_start_max",
                "oracle_solved", "cost_ratio_median", "cost_ratio_p95", "cost_ratio_max",
                "excess_cost_median", "excess_cost_p95", "excess_cost_max"]
    print(table(acc_rows, acc_cols))
    sections = [
        section("timing (ms)", rows, ["code", *keys],
                note=f"median over {args.rounds} interleaved rounds: single_ms the median of "
                     f"{args.singles} one-target calls, batch_ms_per_solution the best of 3 "
                     f"calls on B = {args.batch} targets / B; baseline: {args.baseline}"),
        section("baseline / this", [ratio], ["code", *keys], ratio_columns=keys,
                note="the median of the rounds' ratios (> 1: this checkout is faster)"),
        section("accuracy on held-out targets", acc_rows, acc_cols,
                note=f"{args.held_out} targets from the skill's box (seed 7, not training "
                     f"data); reached: residual <= {TOL:g} m; cost against the oracle's optimum "
                     f"of the same target, over the targets the oracle solved")]
    print("saved", write("ik", sections, vars(args),
                         extra={"rounds": rounds, "oracle_seconds": oracle_s,
                                "baseline_commit": git_state(args.baseline.resolve())[0]}))


if __name__ == "__main__":
    main()
