"""LfD on the LASA handwriting set by the community's protocol (§VIII; SEDS, LPV-DS, SNDS):
the manifold planner against GMR (state- and time-indexed), a DMP and a ProMP.

Protocols, per shape (7 demonstrations of 1000 samples):

- ``heldout``: train on demonstrations 1–4, reproduce from the starts of 5–7 and compare with
  those held-out demonstrations;
- ``all``: train on all 7, reproduce from their 7 starts.

Per reproduction (:mod:`._lasa_metrics`): DTW distance and DTW per point, discrete Fréchet
distance, area between the curves, end-point error, velocity RMSE (every method's motion is
timed; the manifold planner's from the demonstrations' speed); per method and shape the fit and
generation wall times. Methods: :mod:`._lasa_methods`.

Arrival (on the ``all`` models): a motion *arrives* when it ends within 1 mm (:data:`ARRIVE`)
of the goal, and stays *bounded* when none of its points is farther from the training data than
its start was plus 10 % of the extent (:data:`BOUND`). Starts: the demonstrations' 7; 36
out-of-distribution starts on rings around the data's centre at 0.5, 0.75 and 1.0 × the extent
(12 angles each); 3 pushes per shape — from the starts of demonstrations 1–3, the motion's state
at 25, 50 and 75 % of its samples is displaced by 10 % of the extent in a random direction and the
motion is generated again from there.

    python -m torchmanifold.experiments.lasa_protocol [--quick] [--shapes Angle Snake ...]
        [--out DIR] [--no-figures]

Writes ``lasa_protocol.csv`` (one row per shape × method × protocol), ``lasa_protocol.json``
(the summary: per protocol and method the wins on DTW per point, medians, arrival rates) and
``lasa_protocol_<protocol>.png`` (every shape: demonstrations and every method's reproductions).
"""
from __future__ import annotations

import argparse
import csv
import time

import numpy as np

from ..skills.lasa import shapes as lasa_shapes
from ..skills.registry import load_skill
from . import _common
from ._common import results_dir, setup_threads, table, write_json
from ._lasa_methods import METHODS, fit_all
from ._lasa_metrics import distance_to_data, reproduction_metrics

NAME = "lasa_protocol"
QUICK = ["Angle", "Snake"]
PROTOCOLS = {"heldout": ([0, 1, 2, 3], [4, 5, 6]), "all": (list(range(7)), list(range(7)))}
METRICS = ("dtw", "dtw_per_point", "frechet", "area", "end_error", "velocity_rmse")
ARRIVE = 1.0            # mm
BOUND = 0.1             # of the extent, beyond the start's own distance to the data
RINGS, ANGLES = (0.5, 0.75, 1.0), 12
PUSH, PUSH_AT = 0.1, (0.25, 0.5, 0.75)
COLOURS = {"manifold": "tab:green", "manifold_blend": "tab:olive", "gmr": "tab:orange", "gmr_time": "tab:purple",
           "dmp": "tab:red", "promp": "tab:blue"}


def ood_starts(data: np.ndarray, extent: float) -> np.ndarray:
    """(36, 2) starts on rings around the centre of the data's bounding box."""
    centre = 0.5 * (data.min(0) + data.max(0))
    ang = np.linspace(0.0, 2 * np.pi, ANGLES, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], 1)
    return np.concatenate([centre + r * extent * ring for r in RINGS])


def pushed_starts(fitted, demos: np.ndarray, extent: float, seed: int) -> np.ndarray:
    """(3, 2) states of motions from demonstrations 1–3's starts at 25/50/75 % of their samples,
    each displaced by PUSH × extent in a random direction."""
    rng = np.random.default_rng(seed)
    rep = fitted.reproduce(demos[:3, 0])
    out = []
    for i, frac in enumerate(PUSH_AT):
        pos = rep.positions[i]
        ang = rng.uniform(0.0, 2 * np.pi)
        out.append(pos[int(frac * (len(pos) - 1))] + PUSH * extent * np.array([np.cos(ang),
                                                                               np.sin(ang)]))
    return np.stack(out)


def arrival(fitted, starts: np.ndarray, data: np.ndarray, extent: float) -> dict:
    """Arrived and bounded counts of one method's motions from (B, 2) starts."""
    rep = fitted.reproduce(starts)
    end = np.linalg.norm(rep.positions[:, -1] - fitted.goal, axis=-1)
    far = distance_to_data(rep.positions, data).max(1)
    bound = distance_to_data(starts, data) + BOUND * extent
    out = {"n": len(starts), "arrived": int((end <= ARRIVE).sum()),
           "bounded": int((far <= bound).sum()), "worst_end": float(end.max()),
           "worst_excursion": float((far - bound).max())}
    if rep.reason is not None:
        out["reasons"] = {r: rep.reason.count(r) for r in sorted(set(rep.reason))}
    return out


def run_shape(shape: str, methods=METHODS, seed: int = 0, quick: bool = False):
    """Rows of one shape (both protocols, every method), its arrival counts and the motions."""
    skill = load_skill(f"lasa:{shape}")
    demos, dt, extent = skill.demonstrations.numpy(), skill.dt, skill.extent
    rows, arrivals, motions = [], {}, {}
    for protocol, (train, test) in PROTOCOLS.items():
        fitted = fit_all(demos[train], dt, extent, methods, seed, quick)
        for m, f in fitted.items():
            rep = f.reproduce(demos[test, 0])
            per = [reproduction_metrics(rep.times[i], rep.positions[i], demos[j], dt, f.goal)
                   for i, j in enumerate(test)]
            row = {"shape": shape, "method": m, "protocol": protocol,
                   **{k: float(np.mean([p[k] for p in per])) for k in METRICS},
                   "arrived": float(np.mean([p["end_error"] <= ARRIVE for p in per])),
                   "fit_s": f.fit_seconds, "generation_s": rep.seconds,
                   "reproductions": len(test)}
            rows.append(row)
            motions[(protocol, m)] = rep.positions
            if protocol == "all":
                data = demos[train].reshape(-1, demos.shape[-1])
                arrivals[m] = {
                    "demo": arrival(f, demos[:, 0], data, extent),
                    "ood": arrival(f, ood_starts(data, extent), data, extent),
                    "push": arrival(f, pushed_starts(f, demos, extent, seed), data, extent)}
    return rows, arrivals, {"demos": demos, "motions": motions}


def summary(rows: list[dict], arrivals: dict, methods, seconds: float) -> dict:
    """Per protocol and method: wins on DTW per point (the lowest of every method on a shape;
    for a manifold variant also ``wins_vs_baselines``: the lowest of it and the baselines),
    median DTW per point, Fréchet and velocity RMSE; per method the arrival rates (``all``)."""
    out = {"seconds": seconds, "shapes": len(arrivals), "protocols": {}, "arrival": {}}
    for protocol in PROTOCOLS:
        sel = [r for r in rows if r["protocol"] == protocol]
        wins = {m: 0 for m in methods}
        for shape in dict.fromkeys(r["shape"] for r in sel):
            best = min((r for r in sel if r["shape"] == shape), key=lambda r: r["dtw_per_point"])
            wins[best["method"]] += 1
        out["protocols"][protocol] = {m: {
            "wins_dtw_per_point": wins[m],
            **{f"median_{k}": float(np.median([r[k] for r in sel if r["method"] == m]))
               for k in ("dtw_per_point", "frechet", "area", "velocity_rmse", "end_error")},
            "arrived": float(np.mean([r["arrived"] for r in sel if r["method"] == m]))}
            for m in methods}
        baselines = [m for m in methods if not m.startswith("manifold")]
        for m in methods:
            if m.startswith("manifold") and baselines:   # shapes it beats every baseline on
                out["protocols"][protocol][m]["wins_vs_baselines"] = sum(
                    min((r for r in sel if r["shape"] == shape and r["method"] in (m, *baselines)),
                        key=lambda r: r["dtw_per_point"])["method"] == m
                    for shape in dict.fromkeys(r["shape"] for r in sel))
    for m in methods:
        entry = {}
        for kind in ("demo", "ood", "push"):
            cells = [a[m][kind] for a in arrivals.values()]
            n = sum(c["n"] for c in cells)
            entry[kind] = {"n": n, "arrived": sum(c["arrived"] for c in cells) / n,
                           "bounded": sum(c["bounded"] for c in cells) / n}
            reasons = [c.get("reasons", {}) for c in cells]
            if any(reasons):
                entry[kind]["reasons"] = {r: sum(x.get(r, 0) for x in reasons)
                                          for r in sorted({k for x in reasons for k in x})}
        out["arrival"][m] = entry
    return out


def grid_figure(results: dict, protocol: str, methods):
    """Every shape: demonstrations (grey; held out dashed) and each method's reproductions."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    names = list(results)
    cols = min(6, len(names))
    nrows = int(np.ceil(len(names) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(2.6 * cols, 2.6 * nrows + 0.6), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    train, test = PROTOCOLS[protocol]
    for ax, n in zip(axes.ravel(), names):
        demos = results[n]["demos"]
        for i, d in enumerate(demos):
            ax.plot(*d.T, color="0.6", lw=0.9, ls="-" if i in train else "--")
        for m in methods:
            for p in results[n]["motions"][(protocol, m)]:
                ax.plot(*p.T, color=COLOURS[m], lw=0.6)
        ax.set_title(n, fontsize=8)
        lo, hi = demos.reshape(-1, 2).min(0), demos.reshape(-1, 2).max(0)
        pad = 0.25 * (hi - lo).max()
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", "box")
    handles = [Line2D([], [], color="0.6", label="training demonstrations"),
               Line2D([], [], color="0.6", ls="--", label="held-out demonstrations")]
    handles += [Line2D([], [], color=COLOURS[m], label=m) for m in methods]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.suptitle(f"LASA, protocol {protocol!r}", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    return fig


def write_csv(path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def main(quick: bool = False, shapes=None, seed: int = 0, out=None, figures: bool = True,
         methods=METHODS, log=print) -> dict:
    setup_threads()
    known = lasa_shapes()
    names = list(shapes) if shapes is not None else (QUICK if quick else list(known))
    for n in names:
        if n not in known:
            raise ValueError(f"shapes: unknown LASA shape {n!r}; known: {', '.join(known)}")
    out = results_dir(out)
    t0 = time.perf_counter()
    rows, arrivals, results = [], {}, {}
    for n in names:
        r, arrivals[n], results[n] = run_shape(n, methods, seed, quick)
        rows += r
        best = min((x for x in r if x["protocol"] == "heldout"), key=lambda x: x["dtw_per_point"])
        log(f"{n}: best heldout {best['method']} "
            + " ".join(f"{x['method']} {x['dtw_per_point']:.2f}" for x in r
                       if x["protocol"] == "heldout"))
    result = summary(rows, arrivals, methods, time.perf_counter() - t0)
    result["settings"] = {"seed": seed, "quick": quick, "shapes": names, "arrive_mm": ARRIVE,
                          "bound": BOUND, "rings": RINGS, "angles": ANGLES, "push": PUSH}
    result["per_shape_arrival"] = arrivals
    write_csv(out / f"{NAME}.csv", rows)
    write_json(out / f"{NAME}.json", result)
    if figures:
        for protocol in PROTOCOLS:
            _common.save_figure(grid_figure(results, protocol, methods), out / f"{NAME}_{protocol}.png")
    for protocol, per in result["protocols"].items():
        log(f"protocol {protocol}:")
        log(table([{"method": m, **v} for m, v in per.items()],
                  ["method", "wins_dtw_per_point", "wins_vs_baselines", "median_dtw_per_point", "median_frechet",
                   "median_velocity_rmse", "arrived"]))
    for m, a in result["arrival"].items():
        log(f"arrival {m}: " + ", ".join(f"{k} {v['arrived']:.1%} (bounded {v['bounded']:.1%})"
                                         for k, v in a.items()))
    log(f"{len(names)} shapes in {result['seconds']:.0f} s; wrote {out / NAME}.csv/.json")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    parser.add_argument("--shapes", nargs="+", default=None, help="LASA shape names")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="results directory (./results)")
    parser.add_argument("--no-figures", action="store_true")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.shapes, args.seed, args.out, not args.no_figures)

    run_guarded(parser.prog, work, {"--out": args.out})
