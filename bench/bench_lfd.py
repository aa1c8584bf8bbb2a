"""Generation time from demonstrations (§VIII, Table III): the manifold against gmr and a DMP.

Per data set, every new start of Table IV's start changes (small and large: 18 for a LASA
shape, 54 for pick_place): the manifold generates all their motions in **one batched call**
(projection onto the manifold + the walk along the learnt tangent field,
``DemonstrationPlanner.from_start``), gmr integrates all of them together (one ``GMM.predict``
on every start per Euler step, up to the time limit) at the manifold's K (``gmr``; K = 20 on
LASA, 5 on pick_place) and at K = 5 (``gmr_k5``), and the DMP runs one open loop per start (the
library runs one DMP at a time); ``graph`` (demonstration replay through the neighbourhood
graph) for reference. Same process, same starts; best of 3. Ratios are baseline time / manifold
time.

``--quick``: three data sets (pick_place, lasa:Angle, lasa:Sshape) instead of all.

Prints a table, writes bench/results/lfd.json. Usage: python bench/bench_lfd.py [--quick]
"""
from __future__ import annotations

import argparse
import statistics

import numpy as np
from common import section, table, timed, write

from torchmanifold.experiments._lfd import all_datasets, generate, prepare, queries

QUICK = ["pick_place", "lasa:Angle", "lasa:Sshape"]


def bench_dataset(name: str, repeat: int = 3) -> dict:
    prep = prepare(name)
    starts, goals = zip(*(queries(prep, "start", size) for size in ("small", "large")))
    starts, goals = np.concatenate(starts), np.concatenate(goals)
    times = {}
    for method in ("manifold", "graph", "gmr", "gmr_k5", "dmp"):
        generate(prep, method, "start", starts[:2], goals[:2])              # warm up
        _, times[method] = timed(lambda m=method: generate(prep, m, "start", starts, goals),
                                 repeat=repeat)
    row = {"dataset": name, "B": len(starts), "d": prep.model.d, "K": prep.model.num_kernels}
    row.update({f"{m}_s": t for m, t in times.items()})
    row.update({f"{m}_over_manifold": times[m] / times["manifold"]
                for m in ("gmr", "gmr_k5", "dmp", "graph")})
    return row


def main(quick: bool = False):
    names = QUICK if quick else all_datasets()
    rows = []
    for n in names:
        rows.append(bench_dataset(n))
        print(table(rows[-1:], list(rows[-1])), flush=True)
    ratios = ("gmr_over_manifold", "gmr_k5_over_manifold", "dmp_over_manifold",
              "graph_over_manifold")
    summary = {k: statistics.median(r[k] for r in rows) for k in ratios}
    for m in ("gmr", "gmr_k5"):
        summary[f"min_{m}_over_manifold"] = min(r[f"{m}_over_manifold"] for r in rows)
        summary[f"{m}_at_least_10x"] = (f"{sum(r[f'{m}_over_manifold'] >= 10 for r in rows)}"
                                        f"/{len(rows)}")
        # every start of every data set: total rollout time / total batched generation time
        summary[f"total_{m}_over_manifold"] = (sum(r[f"{m}_s"] for r in rows)
                                               / sum(r["manifold_s"] for r in rows))
    print(table(rows, list(rows[0])))
    print("ratios:", {k: round(v, 2) if isinstance(v, float) else v for k, v in summary.items()})
    note = "ratios = baseline time / the manifold's time (best of 3, same starts)"
    print("saved", write("lfd", [section("datasets", rows, note=note),
                                 section("summary", [summary], note="medians over the data "
                                         "sets; total_*: total time of every start")],
                         {"quick": quick, "datasets": names}))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="three data sets: " + ", ".join(QUICK))
    main(parser.parse_args().quick)
