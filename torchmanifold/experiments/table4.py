"""Table IV (§VIII-D, Figs. 29–31): retargeting learnt demonstrations — the manifold against
GMM/GMR and a DMP, on the 30 LASA handwriting shapes and the pick_place set.

Protocol, per data set (set-up in :mod:`._lfd`): new starts on the grid {−1, 0, 1}^D around
demonstration 0's start — the 9 points of a square for LASA, the 27 points of a cube for
pick_place — at offsets of ±0.4 % (small) and ±2 % (large) of the data's extent (the paper's
±0.01 and ±0.05 on data ~2.5 across), with the goal kept; and the same offsets around the goal
with the start kept (goal changes). Every method runs on the same queries in the same process.
A motion succeeds when it ends within 1 % of the extent of its goal and its DTW distance to the
nearest demonstration is at most 5 % of the extent (:mod:`.similarity`); ``shape_score`` is the
mean of that DTW distance over the cell's motions, relative to the extent (lower: more like the
demonstrations).

Methods (:data:`._lfd.METHODS`), K per data set by :func:`._lfd.kernels_for` (5 on pick_place,
20 on LASA, the same for the manifold and gmr):

- ``manifold``: project the start (goal) onto the learnt manifold, then walk on the manifold
  along the learnt tangent field, oriented by the demonstrations' direction of motion and
  projected back from the nearest training state every step
  (:class:`~torchmanifold.planning.demonstration.DemonstrationPlanner`, method ``"walk"``);
- ``geodesic``: project, then ``tm.geodesic`` (Algorithm 1 + the solver's defaults), which cuts
  across winding shapes;
- ``graph``: **demonstration replay** — the shortest path through the training data's
  neighbourhood graph from the projected start; the learnt model only projects the start;
- ``graph_geodesic``: that path optimised as a geodesic of the learnt field;
- ``gmr`` (GMM/GMR at the same K; the goal change translates the model), ``gmr_k5`` (at K = 5),
  ``dmp``.

    python -m torchmanifold.experiments.table4 [--quick] [--datasets lasa:Angle pick_place ...]
        [--kernels K] [--out DIR] [--no-figures]

``--kernels 5`` runs every data set at the paper's K = 5 (the default keeps 20 on LASA, see
:func:`._lfd.kernels_for`).

Writes results/table4.json (rows: dataset, change, size, method, success, failure, shape_score,
end_error, trajectories, generation_time_s, d, settings) and figures table4_pick_place.png
(Figs. 29–31), table4_metric.png (Fig. 32, the manifold metric around pick_place) and
table4_lasa.png (every shape, large start changes) beside it.
"""
from __future__ import annotations

import argparse

import numpy as np

from ._common import report, results_dir, setup_threads, table
from ._lfd import (METHODS, SIZES, add_dataset_arguments, check_datasets, generate, prepare,
                   queries)
from .similarity import DTW_TOL, END_TOL, success

NAME = "table4"
QUICK = ["lasa:Angle", "pick_place"]
CELLS = [(c, s) for c in ("start", "goal") for s in ("small", "large")]
COLUMNS = ["dataset", "change", "size", "method", "success", "failure", "shape_score"]


def run_dataset(name: str, seed: int = 0, log=print, kernels: int | None = None
                ) -> tuple[list[dict], dict]:
    """Rows of one data set and the motions for the figures (K: ``kernels``, or
    :func:`._lfd.kernels_for` when None)."""
    prep = prepare(name, kernels=kernels, seed=seed)
    rows, motions = [], {}
    for change, size in CELLS:
        starts, goals = queries(prep, change, size)
        for method in METHODS:
            traj, seconds = generate(prep, method, change, starts, goals)
            test = success(traj, goals, prep.reference, prep.extent)
            ok = test["success"]
            rows.append({"dataset": name, "change": change, "size": size, "method": method,
                         "success": int(ok.sum()), "failure": int((~ok).sum()),
                         "shape_score": float(np.mean(np.minimum(test["dtw"], 1e3))),
                         "end_error": float(np.median(test["end_error"])),
                         "trajectories": len(ok), "generation_time_s": seconds,
                         "d": prep.model.d,
                         "settings": {"kernels": prep.model.num_kernels, "seed": seed,
                                      "offset": SIZES[size], "end_tol": END_TOL,
                                      "dtw_tol": DTW_TOL}})
            motions[(change, size, method)] = (starts, goals, traj, ok)
    done = {m: sum(r["success"] for r in rows if r["method"] == m) for m in METHODS}
    total = sum(r["trajectories"] for r in rows if r["method"] == "manifold")
    log(f"{name}: d={prep.model.d} " + " ".join(f"{m} {done[m]}/{total}" for m in METHODS))
    return rows, {"prep": prep, "motions": motions}


def overall(rows: list[dict]) -> dict:
    """Per method: (successes, trajectories, %), over all rows."""
    out = {}
    for m in METHODS:
        sel = [r for r in rows if r["method"] == m]
        s, n = sum(r["success"] for r in sel), sum(r["trajectories"] for r in sel)
        out[m] = {"success": s, "trajectories": n, "percent": 100.0 * s / max(n, 1)}
    return out


def summary_rows(rows: list[dict]) -> list[dict]:
    """Rows summed over data sets, per change, size and method (the paper's table layout)."""
    out = []
    for change, size in CELLS:
        for m in METHODS:
            sel = [r for r in rows if (r["change"], r["size"], r["method"]) == (change, size, m)]
            out.append({"dataset": "all", "change": change, "size": size, "method": m,
                        "success": sum(r["success"] for r in sel),
                        "failure": sum(r["failure"] for r in sel),
                        "shape_score": float(np.mean([r["shape_score"] for r in sel]))})
    return out


def shape_table(rows: list[dict]) -> list[dict]:
    """Per data set: successes of each method over all its cells."""
    names = list(dict.fromkeys(r["dataset"] for r in rows))
    out = []
    for n in names:
        row = {"dataset": n}
        for m in METHODS:
            sel = [r for r in rows if r["dataset"] == n and r["method"] == m]
            row[m] = f"{sum(r['success'] for r in sel)}/{sum(r['trajectories'] for r in sel)}"
        out.append(row)
    return out


def pick_place_figure(result: dict):
    """Figs. 29–31: starts, motions, reached points and goal, per method (columns) for the
    large start change and the large goal change (rows)."""
    import matplotlib.pyplot as plt

    prep, motions = result["prep"], result["motions"]
    methods = ["manifold", "gmr", "dmp"]
    flat = prep.reference.reshape(-1, prep.reference.shape[-1])
    pad = 0.3 * (flat.max(0) - flat.min(0))
    lo, hi = flat.min(0) - pad, flat.max(0) + pad
    fig = plt.figure(figsize=(4.2 * len(methods), 8))
    for r, change in enumerate(("start", "goal")):
        for c, m in enumerate(methods):
            ax = fig.add_subplot(2, len(methods), r * len(methods) + c + 1, projection="3d")
            for demo in prep.reference:
                ax.plot(*demo.T, color="tab:blue", lw=0.8, alpha=0.6)
            starts, goals, traj, ok = motions[(change, "large", m)]
            for t, good in zip(traj, ok):
                ax.plot(*t.T, color="tab:green" if good else "tab:orange", lw=0.7)
            ax.scatter(*starts.T, color="red", s=6)
            ax.scatter(*traj[:, -1].T, color="red", marker="x", s=14)
            ax.scatter(*goals.T, color="red", marker="s", s=10)
            ax.set_title(f"{m}: {change} change (large), {int(ok.sum())}/{len(ok)}", fontsize=9)
            for k, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
                setter(lo[k], hi[k])        # diverging rollouts leave the view
    fig.tight_layout()
    return fig


def metric_figure(prep, points: int = 12):
    """Fig. 32: the manifold metric (distance to the learnt manifold, :func:`tm.manifold_distance`)
    on a points³ grid over the data's bounding box (15 % margin) as a tunnel around the
    demonstrations; near states are drawn faint, three rotated views."""
    import matplotlib.pyplot as plt
    import torch

    from ..planning.projection import manifold_distance

    q = prep.data.q
    lo, hi = q.min(0).values, q.max(0).values
    pad = 0.15 * (hi - lo)
    axes = [torch.linspace(float(lo[i] - pad[i]), float(hi[i] + pad[i]), points,
                           dtype=torch.float64) for i in range(q.shape[1])]
    grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, q.shape[1])
    dist = manifold_distance(prep.model, grid).numpy()
    level = dist / dist.max()
    fig = plt.figure(figsize=(13, 4.4))
    for k, (elev, azim) in enumerate(((25, -60), (10, 20), (70, -120))):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        colours = plt.cm.jet(level)
        colours[:, 3] = 0.05 + 0.5 * level            # near states transparent
        ax.scatter(*grid.numpy().T, c=colours, s=10 + 30 * level, depthshade=False)
        for demo in prep.reference:
            ax.plot(*demo.T, color="blue", lw=1.2)
        ax.scatter(*prep.skill.starts.numpy().T, color="red", marker="x", s=20)
        ax.scatter(*prep.goal, color="red", marker="s", s=20)
        ax.view_init(elev, azim)
    fig.suptitle(f"{prep.name}: manifold metric (red far, blue near) around the demonstrations")
    fig.tight_layout()
    return fig


def lasa_figure(results: dict):
    """Every LASA shape: demonstrations (grey) and the manifold's (green) and gmr's (orange)
    motions from the large start square."""
    import matplotlib.pyplot as plt

    names = [n for n in results if n.startswith("lasa:")]
    cols = 6
    rows_ = max(1, int(np.ceil(len(names) / cols)))
    fig, axes = plt.subplots(rows_, cols, figsize=(2.6 * cols, 2.6 * rows_), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, n in zip(axes.ravel(), names):
        prep, motions = results[n]["prep"], results[n]["motions"]
        for demo in prep.reference:
            ax.plot(*demo.T, color="0.6", lw=0.8)
        for m, colour in (("gmr", "tab:orange"), ("manifold", "tab:green")):
            starts, _, traj, _ = motions[("start", "large", m)]
            for t in traj:
                ax.plot(*t.T, color=colour, lw=0.6)
        ax.scatter(*starts.T, color="red", s=3)
        ax.set_title(n[5:], fontsize=8)
        ax.set_aspect("equal", "datalim")
    fig.tight_layout()
    return fig


def main(quick: bool = False, datasets=None, seed: int = 0, out=None, figures: bool = True,
         log=print, kernels: int | None = None) -> list[dict]:
    setup_threads()
    names = check_datasets(datasets if datasets is not None else (QUICK if quick else None))
    if kernels is not None and (not isinstance(kernels, int) or kernels < 2):
        raise ValueError(f"kernels: expected None or an integer >= 2, got {kernels!r}")
    out = results_dir(out)
    rows, results = [], {}
    for n in names:
        r, res = run_dataset(n, seed, log, kernels)
        rows += r
        results[n] = res
        for row in r:
            row["settings"]["quick"] = quick
    figs = {}
    if figures:
        if "pick_place" in results:
            figs[f"{NAME}_pick_place.png"] = pick_place_figure(results["pick_place"])
            figs[f"{NAME}_metric.png"] = metric_figure(results["pick_place"]["prep"])
        if any(n.startswith("lasa:") for n in results):
            figs[f"{NAME}_lasa.png"] = lasa_figure(results)
    summary = [table(shape_table(rows), ["dataset", *METHODS]), table(summary_rows(rows), COLUMNS)]
    summary += [f"overall {m}: {v['success']}/{v['trajectories']} = {v['percent']:.1f} %"
                for m, v in overall(rows).items()]
    report(NAME, rows, COLUMNS, out, figs, summary, log)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_dataset_arguments(parser, QUICK)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="results directory (./results)")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--kernels", type=int, default=None,
                        help="K of the manifold and gmr on every data set (default: 5 on "
                             "pick_place, 20 on LASA)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.datasets, args.seed, args.out, not args.no_figures,
             kernels=args.kernels)

    run_guarded(parser.prog, work, {"--out": args.out})
