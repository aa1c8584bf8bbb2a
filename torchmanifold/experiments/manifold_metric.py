"""§IV-C, Fig. 7 and §V-C, Fig. 12: the manifold metric against the naive metric, and projections.

Protocol (arm3_min_norm: 100 of the 21 × 31 grid's oracle solutions train the model, d = 2, K = 10):

- **Fig. 7(a)/(b), volumetric metrics.** A regular 3-D grid of joint states (``grid`` points per
  axis) fills the box around the training states padded by ``pad`` rad. On it, the naive metric
  (:func:`torchmanifold.centre_distance`, distance to the nearest RBF centre, Fig. 7(a)) and the
  manifold metric (:func:`torchmanifold.manifold_distance`, distance to the projection onto the
  learnt surface, Fig. 7(b)) are evaluated, each in one batched call (timed). Both are compared with
  the *true* distance to the oracle's solution manifold: the 651 grid solutions, bicubically
  interpolated over the task grid ``upsample`` times finer (~0.02 rad spacing in joint space), the
  nearest dense point found, and — where it lies inside the patch — the distance taken along the
  patch's normal there (a point-to-tangent-plane distance, second order in the spacing). Rows report
  Pearson and Spearman correlations of each metric with the true distance over all grid states and
  over the *interior* ones (whose closest true point is not on the patch's border; beyond the border
  the true patch ends while the learnt surface goes on), the mean error, the bias near the manifold
  (true distance < ``near`` rad, where the paper says the naive metric "breaks down"), and each
  metric's values at the training states.
- **Fig. 12, projections.** ``states`` random states around the manifold (seeded): random grid
  solutions plus isotropic Gaussian joint noise of ``noise`` rad. Each is projected with
  :func:`torchmanifold.projection` (one batched call, timed), starting from the nearest training
  state; the on-manifold paths from those starts (``res.path``) are drawn. Each projection's task
  point is solved by the oracle and the RMSE (rad, over states and joints) between projection and
  oracle solution measures whether it landed on the true solution manifold — over all states, and
  over those not flagged as extrapolation. The projection distance is also compared with the true
  distance of the state to the solution manifold.

    python -m torchmanifold.experiments.manifold_metric [--quick] [--out DIR]

Writes results/manifold_metric.json — rows ``{"metric": "centre" | "manifold", "grid_points",
"time_s", "corr_with_true_distance", "spearman_with_true_distance", "corr_interior", ...}`` and
``{"case": "projection", "states", "rmse_vs_oracle", "median_error", "flagged_extrapolation",
"time_s", ...}`` — and the figures manifold_metric_volume.png and manifold_metric_projections.png.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass

import torch

from ._common import Timer, results_dir, save_figure, setup_threads, table, write_json
from ._true_distance import GRID_SHAPE, pearson, spearman, true_distance, true_surface

NAME = "manifold_metric"
SKILL = "arm3_min_norm"
METRICS = ("centre", "manifold")
TASK_BOX = ((0.1, 0.1), (0.6, 0.7))   # the grid's task region: where the data samples the skill


@dataclass(frozen=True)
class Settings:
    """Sizes of one run."""

    train_points: int = 100
    d: int = 2
    kernels: int = 10
    seed: int = 0
    grid: int = 24             # joint-space grid points per axis
    pad: float = 0.3           # rad around the training states' bounding box
    upsample: int = 6          # true surface: the task grid this many times finer
    near: float = 0.1          # rad: "near the manifold" for the bias statistic
    states: int = 200          # random states projected (Fig. 12)
    noise: float = 0.2         # rad, std of their offset from the grid solutions
    paths_drawn: int = 40


QUICK = Settings(grid=14, upsample=4, states=60)


# ---------------------------------------------------------------------------- experiment
def joint_grid(lo: torch.Tensor, hi: torch.Tensor, n: int):
    """n³ states on a regular grid of the box [lo, hi]: ((n, n, n, D) grid, list of D (n,) axes)."""
    axes = [torch.linspace(float(a), float(b), n, dtype=torch.float64) for a, b in zip(lo, hi)]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), -1), axes


def setup(s: Settings):
    import torchmanifold as tm

    skill = tm.load_skill(SKILL)
    pool = skill.pool_dataset(progress=False)
    data = skill.dataset(s.train_points, seed=s.seed, progress=False)
    model = tm.fit_manifold(data, d=s.d, num_kernels=s.kernels, seed=0)
    return skill, pool, data, model


def metric_volume(model, data, surface, s: Settings):
    """Both metrics on the joint grid: (rows, arrays for the figure)."""
    import torchmanifold as tm

    lo = data.q.min(0).values - s.pad
    hi = data.q.max(0).values + s.pad
    grid, axes = joint_grid(lo, hi, s.grid)
    states = grid.reshape(-1, grid.shape[-1])
    truth, interior, _ = true_distance(states, surface)
    tm.projection(model, states[:8])                                   # warm up
    values = {}
    with Timer() as t_centre:
        values["centre"] = tm.centre_distance(model, states)
    with Timer() as t_manifold:
        res = tm.projection(model, states)
    values["manifold"] = res.distance
    times = {"centre": t_centre.seconds, "manifold": t_manifold.seconds}
    at_train = {"centre": tm.centre_distance(model, data.q),
                "manifold": tm.manifold_distance(model, data.q)}
    band = interior & (truth < s.near)
    rows = []
    for m in METRICS:
        v = values[m]
        rows.append({
            "skill": SKILL, "metric": m, "grid_points": len(states),
            "grid_per_axis": s.grid, "time_s": times[m],
            "time_per_state_s": times[m] / len(states),
            "corr_with_true_distance": pearson(v[interior], truth[interior]),
            "spearman_with_true_distance": spearman(v[interior], truth[interior]),
            "corr_near_manifold": pearson(v[band], truth[band]),
            "spearman_near_manifold": spearman(v[band], truth[band]),
            "corr_all_states": pearson(v, truth),
            "spearman_all_states": spearman(v, truth),
            "interior_fraction": float(interior.double().mean()),
            "mean_abs_error": float((v - truth)[interior].abs().mean()),
            "rel_error_near_manifold": float(((v - truth).abs() / truth.clamp_min(1e-3))[band]
                                             .median()),
            "bias_near_manifold": float((v - truth)[band].mean()),
            "near_points": int(band.sum()),
            "at_training_mean": float(at_train[m].mean()),
            "at_training_max": float(at_train[m].max()),
            "converged": float(res.converged.double().mean()) if m == "manifold" else math.nan,
            "flagged_extrapolation": (float(res.extrapolation.double().mean()) if m == "manifold"
                                      else math.nan),
        })
    extra = dict(axes=axes, shape=grid.shape[:-1], truth=truth.reshape(grid.shape[:-1]),
                 **{m: values[m].reshape(grid.shape[:-1]) for m in METRICS}, states=states)
    return rows, extra


def random_states(pool_q: torch.Tensor, n: int, noise: float, seed: int) -> torch.Tensor:
    """n states around the solution manifold: random grid solutions + N(0, noise²) per joint."""
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(len(pool_q), (n,), generator=g)
    return pool_q[idx] + noise * torch.randn(n, pool_q.shape[1], generator=g, dtype=pool_q.dtype)


def projection_case(skill, model, pool, surface, s: Settings):
    """Fig. 12: project random states, score against the oracle: (row, arrays for the figure)."""
    import torchmanifold as tm

    states = random_states(pool.q, s.states, s.noise, s.seed + 1)
    tm.projection(model, states[:4])                                   # warm up
    with Timer() as t_proj:
        res = tm.projection(model, states)
    g = torch.Generator().manual_seed(s.seed + 2)
    with Timer() as t_oracle:
        sol = skill.solve_many(skill.task(res.q), generator=g)
    x = skill.task(res.q)
    lo, hi = TASK_BOX
    region = ((x >= torch.tensor(lo, dtype=x.dtype)) & (x <= torch.tensor(hi, dtype=x.dtype))).all(-1)
    good = sol.ok & ~sol.tie
    err = (res.q - sol.q).norm(dim=-1)                                 # (B,) per projection
    sq = (res.q - sol.q).pow(2).mean(-1)
    flagged = res.extrapolation
    inside = good & ~flagged & region
    truth, interior, foot = true_distance(states, surface)
    dist_err = (res.distance - truth)[inside & interior]
    foot_err = (res.q - foot).norm(dim=-1)[inside & interior]

    def rmse(mask):
        return float(sq[mask].mean().sqrt()) if bool(mask.any()) else math.nan

    row = {
        "skill": SKILL, "case": "projection", "states": len(states), "noise": s.noise,
        "rmse_vs_oracle": rmse(good & region), "rmse_in_support": rmse(inside),
        "rmse_all_states": rmse(good), "rmse_outside_task_region": rmse(good & ~region),
        "rmse_flagged": rmse(good & flagged),
        "median_error": float(err[good].median()), "max_error_in_support":
            float(err[inside].max()) if bool(inside.any()) else math.nan,
        "in_task_region": int(region.sum()), "outside_task_region": int((~region).sum()),
        "outside_task_region_unflagged": int((~region & ~flagged).sum()),
        "flagged_extrapolation": int(flagged.sum()), "oracle_failures": int((~good).sum()),
        "converged": float(res.converged.double().mean()),
        "iterations_mean": float(res.iterations.double().mean()),
        "mean_offset": float(res.distance.mean()),
        "distance_rmse_vs_true": (float(dist_err.pow(2).mean().sqrt()) if len(dist_err)
                                  else math.nan),
        "closest_point_error_median": (float(foot_err.median()) if len(foot_err) else math.nan),
        "time_s": t_proj.seconds, "time_per_state_s": t_proj.seconds / len(states),
        "oracle_time_per_state_s": t_oracle.seconds / len(states),
    }
    return row, {"states": states, "res": res, "err": err, "good": good, "region": region}


# ---------------------------------------------------------------------------- figures
JOINTS = ("q1", "q2", "q3")


def volume_figure(vol, data, model, surface, s: Settings):
    """Fig. 7: per metric (and the true distance, for reference) three orthogonal slices through
    the data's centre, and a 3-D view of the grid states where the metric is below ``s.near``."""
    import matplotlib.pyplot as plt
    import numpy as np

    axes_t = vol["axes"]
    centre = data.q.mean(0)
    mid = [int(torch.argmin((a - c).abs())) for a, c in zip(axes_t, centre)]
    half = [float(a[1] - a[0]) for a in axes_t]
    dense = surface[0]
    panels = (("centre", "(a) naive metric:\ndistance to nearest RBF centre"),
              ("manifold", "(b) manifold metric:\ndistance to its projection"),
              ("truth", "reference: true distance\nto the oracle's solutions"))
    vmax = max(float(vol[k].max()) for k in ("centre", "truth"))
    levels = vmax * np.linspace(0.0, 1.0, 21) ** 2           # finer near zero
    lines = [0.025, 0.05, 0.1, 0.2, 0.4]
    fig = plt.figure(figsize=(15, 19))
    gs = fig.add_gridspec(4, 3, height_ratios=(1, 1, 1, 1.25), hspace=0.32, wspace=0.28)
    for r, (key, title) in enumerate(panels):
        for k in range(3):                     # slice normal to joint k
            ax = fig.add_subplot(gs[r, k])
            cf = _slice_panel(ax, vol, key, k, mid, half, dense, data, model, levels, lines)
            if k == 0:
                ax.text(-0.3, 0.5, title, transform=ax.transAxes, rotation=90,
                        va="center", ha="center", fontsize=11)
            if r == 0 and k == 0:
                ax.legend(fontsize=7, loc="lower right", framealpha=0.85)
    cax = fig.add_axes([0.92, 0.45, 0.01, 0.35])
    fig.colorbar(cf, cax=cax, label="distance [rad] (white: true solution patch in the slice)",
                 ticks=[0, 0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2])
    # 3-D: the low-valued grid states, the line of sight at 45° between the data plane's
    # second principal axis and its normal (thinness and extent both visible), equal scales
    _, _, vt = torch.linalg.svd(data.q - data.q.mean(0), full_matrices=False)
    sight = vt[1] + vt[2]
    sight = sight / sight.norm()
    elev = math.degrees(math.asin(float(sight[2])))
    azim = math.degrees(math.atan2(float(sight[1]), float(sight[0])))
    lo, hi = vol["states"].min(0).values.tolist(), vol["states"].max(0).values.tolist()
    for c, (key, title) in enumerate(panels):
        ax3 = fig.add_subplot(gs[3, c], projection="3d", proj_type="ortho")
        sc = _near_panel(ax3, vol, key, title, data, model, s, elev, azim, lo, hi)
    cax3 = fig.add_axes([0.92, 0.14, 0.01, 0.12])
    fig.colorbar(sc, cax=cax3, label="value [rad]")
    fig.suptitle(f"{SKILL} (Fig. 7): the naive and the manifold metric on a {s.grid}³ "
                 f"joint-space grid around the training states", fontsize=13, y=0.91)
    return fig


def _slice_panel(ax, vol, key: str, k: int, mid, half, dense, data, model, levels, lines):
    """One slice of the metric ``vol[key]`` normal to joint k through the grid index ``mid[k]``:
    filled contours and labelled level lines, the true solution patch in the slab (white), the
    training states near the slice and, for the naive metric, the RBF centres. Returns the
    filled contour set (for the colour bar)."""
    axes_t = vol["axes"]
    i, j = [a for a in range(3) if a != k]
    sl = [slice(None)] * 3
    sl[k] = mid[k]
    img = vol[key][tuple(sl)].numpy()      # (n, n) indexed [axis i, axis j]
    xi, xj = axes_t[i].numpy(), axes_t[j].numpy()
    cf = ax.contourf(xi, xj, img.T, levels=levels, cmap="jet")
    cs = ax.contour(xi, xj, img.T, levels=lines, colors="k", linewidths=0.6)
    ax.clabel(cs, fontsize=6, fmt="%.3g")
    slab = (dense[:, k] - axes_t[k][mid[k]]).abs() < 0.5 * half[k]
    ax.scatter(dense[slab, i], dense[slab, j], s=1, color="w", alpha=0.6, lw=0)
    near = (data.q[:, k] - axes_t[k][mid[k]]).abs() < 1.5 * half[k]
    ax.scatter(data.q[near, i], data.q[near, j], s=16, facecolor="w",
               edgecolor="k", lw=0.6, label="training states near the slice")
    if key == "centre":
        ax.scatter(model.centres[:, i], model.centres[:, j], s=40, marker="x",
                   color="k", lw=1.5, label="RBF centres (all, projected)")
    ax.set_xlabel(f"{JOINTS[i]} [rad]")
    ax.set_ylabel(f"{JOINTS[j]} [rad]")
    ax.set_title(f"slice {JOINTS[k]} = {float(axes_t[k][mid[k]]):.2f} rad", fontsize=9)
    return cf


def _near_panel(ax3, vol, key: str, title: str, data, model, s: Settings, elev: float,
                azim: float, lo, hi):
    """The grid states where ``vol[key]`` is below ``s.near``, in 3-D with equal scales over
    the grid's bounds lo, hi, with the training states (and, for the naive metric, the RBF
    centres). Returns the scatter (for the colour bar)."""
    v = vol[key].reshape(-1)
    keep = v < s.near
    pts = vol["states"][keep]
    sc = ax3.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=v[keep], cmap="jet", vmin=0,
                     vmax=s.near, s=9, alpha=0.8, lw=0)
    ax3.scatter(data.q[:, 0], data.q[:, 1], data.q[:, 2], s=4, color="k")
    if key == "centre":
        ax3.scatter(model.centres[:, 0], model.centres[:, 1], model.centres[:, 2], s=50,
                    marker="x", color="k", lw=1.5)
    ax3.set_xlim(lo[0], hi[0])
    ax3.set_ylim(lo[1], hi[1])
    ax3.set_zlim(lo[2], hi[2])
    ax3.set_box_aspect([b - a for a, b in zip(lo, hi)])
    ax3.set_xlabel("q1")
    ax3.set_ylabel("q2")
    ax3.set_zlabel("q3")
    ax3.tick_params(labelsize=7)
    ax3.view_init(elev=elev, azim=azim)
    ax3.set_title(f"{title.splitlines()[0]} < {s.near} rad: {int(keep.sum())} of {len(v)} "
                  f"grid states\n(seen at 45° to the data's plane; black: training states)",
                  fontsize=9, pad=26)
    return sc


def projections_figure(proj, pool, data, row, s: Settings):
    """Fig. 12: random states (red), projections (green), on-manifold paths from the nearest
    training state (blue), over the grid solutions (grey); two perspectives and a histogram."""
    import matplotlib.pyplot as plt
    import matplotlib.tri as mtri

    states, res, err, good = proj["states"], proj["res"], proj["err"], proj["good"]
    r, c = GRID_SHAPE
    ii, jj = torch.meshgrid(torch.arange(r), torch.arange(c), indexing="ij")
    tri = mtri.Triangulation(ii.reshape(-1).double().numpy(), jj.reshape(-1).double().numpy())
    q = pool.q.numpy()
    nd = min(s.paths_drawn, len(states))
    fig = plt.figure(figsize=(16, 5.6))
    for p, (elev, azim) in enumerate(((22, -62), (8, 28))):
        ax = fig.add_subplot(1, 3, p + 1, projection="3d")
        ax.plot_trisurf(q[:, 0], q[:, 1], q[:, 2], triangles=tri.triangles, color="0.8",
                        alpha=0.25, edgecolor="0.6", linewidth=0.1)
        for b in range(nd):
            a, e = states[b].numpy(), res.q[b].numpy()
            ax.plot(*zip(a, e), color="0.3", lw=0.6,
                    label="state to projection" if b == 0 else None)
            path = res.path[b].numpy()
            ax.plot(path[:, 0], path[:, 1], path[:, 2], color="tab:blue", lw=0.9,
                    label="on-manifold path from nearest training state" if b == 0 else None)
        fl = res.extrapolation[:nd]
        ax.scatter(*states[:nd].T, s=10, color="tab:red", label="random states", depthshade=False)
        ax.scatter(*res.q[:nd][~fl].T, s=12, color="tab:green", label="projections",
                   depthshade=False)
        if bool(fl.any()):
            ax.scatter(*res.q[:nd][fl].T, s=22, marker="^", color="tab:orange",
                       label="projection flagged extrapolation", depthshade=False)
        ax.set_xlabel("q1 [rad]")
        ax.set_ylabel("q2 [rad]")
        ax.set_zlabel("q3 [rad]")
        ax.view_init(elev=elev, azim=azim)
        if p == 0:
            ax.legend(fontsize=7, loc="upper left")
        ax.set_title(f"{nd} of {len(states)} random states (noise {s.noise} rad), "
                     f"view {p + 1}", fontsize=9)
    ax = fig.add_subplot(1, 3, 3)
    e = err.clamp_min(1e-12).log10()
    region, flagged = proj["region"], res.extrapolation
    # float64 edges: float32 ones can round the largest value out of the last bin
    bins = torch.linspace(float(e[good].min()), float(e[good].max()), 31,
                          dtype=torch.float64).numpy()
    groups = ((good & region & ~flagged, "tab:green", "task point in the grid's region"),
              (good & ~region & ~flagged, "tab:purple", "outside it (not flagged)"),
              (good & flagged, "tab:orange", "flagged extrapolation"))
    ax.hist([e[m].numpy() for m, _, _ in groups], bins=bins, stacked=True,
            color=[c for _, c, _ in groups], label=[f"{l} ({int(m.sum())})" for m, _, l in groups])
    ax.set_xlabel("log10 ||projection − oracle solution of its task point|| [rad]")
    ax.set_ylabel("states")
    ax.set_title(f"RMSE vs oracle in the grid's region {row['rmse_vs_oracle']:.2g} rad, "
                 f"all states {row['rmse_all_states']:.2g}\n(the large errors: task y < 0, where "
                 f"the oracle's optimum switches to the mirror branch)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------- main
METRIC_COLUMNS = ["metric", "grid_points", "time_s", "corr_with_true_distance",
                  "spearman_with_true_distance", "corr_near_manifold", "spearman_near_manifold",
                  "corr_all_states", "mean_abs_error", "rel_error_near_manifold",
                  "bias_near_manifold", "at_training_mean", "at_training_max"]
PROJECTION_COLUMNS = ["case", "states", "rmse_vs_oracle", "rmse_in_support", "rmse_all_states",
                      "median_error", "outside_task_region", "flagged_extrapolation",
                      "oracle_failures", "converged", "distance_rmse_vs_true", "time_s"]


def main(quick: bool = False, out=None, settings: Settings | None = None) -> list[dict]:
    setup_threads()
    s = settings or (QUICK if quick else Settings())
    out = results_dir(out)
    skill, pool, data, model = setup(s)
    surface = true_surface(pool.q, s.upsample)
    metric_rows, vol = metric_volume(model, data, surface, s)
    proj_row, proj = projection_case(skill, model, pool, surface, s)
    rows = metric_rows + [proj_row]
    for r in rows:
        r["settings"] = asdict(s) | {"quick": quick}
    print(table(metric_rows, METRIC_COLUMNS))
    print(table([proj_row], PROJECTION_COLUMNS))
    write_json(out / f"{NAME}.json", rows)
    save_figure(volume_figure(vol, data, model, surface, s), out / f"{NAME}_volume.png")
    save_figure(projections_figure(proj, pool, data, proj_row, s),
                out / f"{NAME}_projections.png")
    print(f"wrote {out / (NAME + '.json')}, {NAME}_volume.png and {NAME}_projections.png")
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"a {QUICK.grid}³ grid and {QUICK.states} random states")
    parser.add_argument("--out", default=None, help="results directory (./results)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.out)

    run_guarded(parser.prog, work, {"--out": args.out})
