"""Table III (§VIII-C): training and generation times of the manifold model, GMM/GMR and a DMP
at the same kernel count (K = 5 on pick_place as in the paper, 20 on the LASA shapes:
:func:`._lfd.kernels_for`), per data set.

Set-up as in :mod:`._lfd` (the manifold's fit with its neighbourhood graph at the d that
cross-validation chose — the cross-validation itself is timed apart as ``cv_time_s``; the
gmr package's EM; the DMP's imitation). Generation: the motions from all new starts of the
large start change (9 for a LASA shape, 27 for pick_place) — the manifold in one batched call
(projection + the walk along the learnt tangent field, :mod:`~torchmanifold.planning.demonstration`),
gmr's Euler rollout and the DMP's open loop — timed as a batch
(``batch_time_s``, the best of ``repeat``) and per motion (``generation_time_s`` = batch / B).

    python -m torchmanifold.experiments.table3 [--quick] [--datasets ...] [--repeat R] [--out DIR]

Writes results/table3.json (rows: dataset, method, kernels, train_time_s, generation_time_s,
batch_time_s, trajectories, cv_time_s for the manifold, settings).
"""
from __future__ import annotations

import argparse

from ._common import report, results_dir, setup_threads, table
from ._lfd import add_dataset_arguments, check_datasets, generate, prepare, queries

NAME = "table3"
QUICK = ["pick_place", "lasa:Angle"]
METHODS = ("manifold", "gmr", "dmp")
COLUMNS = ["dataset", "method", "kernels", "train_time_s", "generation_time_s", "batch_time_s"]


def run_dataset(name: str, repeat: int = 3, seed: int = 0) -> list[dict]:
    prep = prepare(name, seed=seed)
    starts, goals = queries(prep, "start", "large")
    rows = []
    for method in METHODS:
        best = min(generate(prep, method, "start", starts, goals)[1] for _ in range(repeat))
        kernels = (prep.dmp.settings.n_weights_per_dim if method == "dmp"     # per dimension
                   else prep.model.num_kernels)
        row = {"dataset": name, "method": method, "kernels": kernels,
               "train_time_s": prep.train_seconds[method],
               "generation_time_s": best / len(starts), "batch_time_s": best,
               "trajectories": len(starts), "settings": {"repeat": repeat, "seed": seed}}
        if method == "manifold":
            row["cv_time_s"] = prep.train_seconds["manifold_cv"]
            row["d"] = prep.model.d
        rows.append(row)
    return rows


def means(rows: list[dict]) -> list[dict]:
    """Per method, the mean over data sets."""
    out = []
    for m in METHODS:
        sel = [r for r in rows if r["method"] == m]
        kernels = sorted({r["kernels"] for r in sel})
        out.append({"dataset": f"mean of {len(sel)}", "method": m,
                    "kernels": "/".join(map(str, kernels)),
                    **{k: sum(r[k] for r in sel) / len(sel)
                       for k in ("train_time_s", "generation_time_s", "batch_time_s")}})
    return out


def main(quick: bool = False, datasets=None, repeat: int = 3, seed: int = 0, out=None,
         log=print) -> list[dict]:
    setup_threads()
    names = check_datasets(datasets if datasets is not None else (QUICK if quick else None))
    if not isinstance(repeat, int) or repeat < 1:
        raise ValueError(f"repeat: expected a positive integer, got {repeat!r}")
    out = results_dir(out)
    rows = []
    for n in names:
        rows += run_dataset(n, repeat, seed)
        log(table(rows[-3:], COLUMNS))
    for r in rows:
        r["settings"]["quick"] = quick
    report(NAME, rows, COLUMNS, out, verdict=[
        table(means(rows), COLUMNS),
        "paper (iCub, K = 5): manifold train 1.38 s, generation 0.0817 s; "
        "GMM/GMR train 2.35 s, generation 0.0853 s"], log=log)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_dataset_arguments(parser, QUICK)
    parser.add_argument("--repeat", type=int, default=3, help="generation timings, best kept")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="results directory (./results)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.datasets, args.repeat, args.seed, args.out)

    run_guarded(parser.prog, work, {"--out": args.out})
