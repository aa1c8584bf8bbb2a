"""§V-A3, Fig. 9: how far geodesics on the learnt manifold stray from the oracle's solutions.

Protocol (the paper's): per trial, random start and goal targets in task space — inside the
training data's region (*interpolation*) or outside it (*extrapolation*) — are turned into states
by the oracle; a geodesic of T waypoints is planned between them; every interior waypoint's task
point is solved by the oracle, and the RMSE between the waypoints and those solutions (rad, over
waypoints and joints) measures how well the path stays on the true solution manifold. The naive
baseline is the straight line in joint space between the same states, scored the same way.

Regions (task space; "outside" means both endpoints outside):

- arm3_min_norm: the 21 × 31 grid's box x ∈ [0.1, 0.6], y ∈ [0.1, 0.7] (100 of its points
  train the model, d = 2, K = 10); outside: the box grown to x ∈ [−0.15, 0.85],
  y ∈ [0.02, 0.95], within reach 0.95, minus the grid box.
- arm3_weighted: the skill's upper half disc (100 random targets train, d = 2, K = 10);
  outside: below it, x ∈ [0.1, 0.95], y ∈ [−0.3, 0], within reach 0.95 (in front of the base,
  where the solution set continues smoothly past y = 0).
- kuka_tray: the skill's workspace box (500 targets train, K = 20; d = 3, the dimension of its
  solution set — one optimum per 3-D position — and d = 4, the paper's setting); outside: the box
  grown by 0.12 m, minus the box, 0.5–0.8 m from the shoulder.

Each trial fits the arm models on a fresh training set (seed = trial); kuka uses one training set
(the oracle's 500 solutions) and fresh queries per trial.

    python -m torchmanifold.experiments.geodesic_accuracy [--quick] [--skills arm3_min_norm ...]

Writes results/geodesic_accuracy.json (rows: skill, d, case, method, rmse_median, rmse_mean,
rmse_std over queries; trial_rmse_mean/std over trials, the paper's statistic; time_s per
trajectory from one batched call; single_time_s one query alone; oracle_time_s for the oracle to
solve the same waypoints; ...) and the figures geodesic_accuracy_{rmse,time,paths}.png.
"""
from __future__ import annotations

import argparse
import math
import statistics
from dataclasses import asdict, dataclass

import torch

from ._common import Timer, report, results_dir, setup_threads

NAME = "geodesic_accuracy"
CASES = ("interpolation", "extrapolation")


@dataclass(frozen=True)
class SkillSetup:
    """How one skill is learnt and queried."""

    name: str
    train_points: int
    dims: tuple[int, ...]
    kernels: int
    trials: int
    queries: int
    fresh_training: bool


FULL = {
    "arm3_min_norm": SkillSetup("arm3_min_norm", 100, (2,), 10, 10, 50, True),
    "arm3_weighted": SkillSetup("arm3_weighted", 100, (2,), 10, 10, 50, True),
    "kuka_tray": SkillSetup("kuka_tray", 500, (3, 4), 20, 3, 15, False),
}
QUICK_TRIALS, QUICK_QUERIES = 2, 6


# ---------------------------------------------------------------------------- regions
def _uniform_box(n, lo, hi, g):
    lo = torch.tensor(lo, dtype=torch.float64)
    hi = torch.tensor(hi, dtype=torch.float64)
    return lo + (hi - lo) * torch.rand(n, len(lo), generator=g, dtype=torch.float64)


def _rejection(n, draw, keep, g, what):
    out, count = [], 0
    for _ in range(1000):
        pts = draw(4 * n + 16, g)
        pts = pts[keep(pts)]
        out.append(pts)
        count += len(pts)
        if count >= n:
            return torch.cat(out)[:n]
    raise RuntimeError(f"could not sample {n} targets in the {what} region")


def _inside(x, lo, hi):
    lo = torch.tensor(lo, dtype=x.dtype)
    hi = torch.tensor(hi, dtype=x.dtype)
    return ((x >= lo) & (x <= hi)).all(-1)


def sample_targets(skill, case: str, n: int, g: torch.Generator) -> torch.Tensor:
    """n task-space targets of the case's region for the skill: (n, m)."""
    name = skill.name
    if name == "arm3_min_norm":
        box = ((0.1, 0.1), (0.6, 0.7))
        if case == "interpolation":
            return _uniform_box(n, *box, g)
        return _rejection(n, lambda k, g: _uniform_box(k, (-0.15, 0.02), (0.85, 0.95), g),
                          lambda x: (x.norm(dim=1) <= 0.95) & ~_inside(x, *box), g, case)
    if name == "arm3_weighted":
        if case == "interpolation":
            return skill.sample(n, g)
        return _rejection(n, lambda k, g: _uniform_box(k, (0.1, -0.3), (0.95, 0.0), g),
                          lambda x: x.norm(dim=1) <= 0.95, g, case)
    if name == "kuka_tray":
        if case == "interpolation":
            return skill.sample(n, g)
        box = skill.spec["targets"]          # the skill's box, its centre the shoulder
        lo, hi = tuple(box["low"]), tuple(box["high"])
        grown = (tuple(a - 0.12 for a in lo), tuple(b + 0.12 for b in hi))
        shoulder = torch.tensor(box["centre"], dtype=torch.float64)
        return _rejection(n, lambda k, g: _uniform_box(k, *grown, g),
                          lambda x: ((x - shoulder).norm(dim=1) >= box["min_distance"])
                          & ((x - shoulder).norm(dim=1) <= 0.8) & ~_inside(x, lo, hi), g, case)
    raise ValueError(f"skills: no query regions defined for {name!r}; expected one of {sorted(FULL)}")


def query_states(skill, case: str, n: int, g: torch.Generator):
    """n start/goal state pairs solved by the oracle: ((n, D), (n, D), (n, m), (n, m))."""
    want = 2 * n
    x = sample_targets(skill, case, 2 * want, g)
    sol = skill.solve_many(x, generator=g)
    good = sol.ok & ~sol.tie
    q, x = sol.q[good], x[good]
    if len(q) < want:
        raise RuntimeError(f"{skill.name} {case}: the oracle solved only {len(q)} of the "
                           f"{want} targets needed")
    return q[:n], q[n:want], x[:n], x[n:want]


# ---------------------------------------------------------------------------- scoring
def waypoint_rmse(skill, paths: torch.Tensor, generator=None):
    """Per-path RMSE of the interior waypoints against the oracle's solutions of their task points.

    Args:
        paths: (B, T, D).

    Returns:
        ((B,) RMSE over the waypoints the oracle solved, (B,) squared-error sums, (B,) counts,
        number of waypoints the oracle failed on, oracle seconds).
    """
    b, t, dim = paths.shape
    inner = paths[:, 1:-1].reshape(-1, dim)
    with Timer() as timer:
        sol = skill.solve_many(skill.task(inner), generator=generator)
    good = (sol.ok & ~sol.tie).reshape(b, t - 2)
    sq = torch.where(good, (inner - sol.q).pow(2).mean(-1).reshape(b, t - 2).nan_to_num(0.0), 0.0)
    count = good.sum(-1)
    rmse = (sq.sum(-1) / count.clamp_min(1)).sqrt()
    rmse = torch.where(count > 0, rmse, torch.full_like(rmse, math.nan))
    return rmse, sq.sum(-1), count, int((~good).sum()), timer.seconds


def fit_model(skill, setup: SkillSetup, d: int, trial: int):
    import torchmanifold as tm

    seed = trial if setup.fresh_training else 0
    data = skill.dataset(setup.train_points, seed=seed, progress=False)
    return tm.fit_manifold(data, d=d, num_kernels=setup.kernels, seed=0), data


def run_skill(setup: SkillSetup, num_points: int, single_queries: int = 3, log=print):
    """All trials and cases of one skill: (rows, per-query records, sample paths for figures)."""
    import torchmanifold as tm
    from ..planning.steps import straight_line

    skill = tm.load_skill(setup.name)
    records = []          # one per (trial, case, method, d): arrays of per-query values
    samples = {}
    for trial in range(setup.trials):
        models = {d: fit_model(skill, setup, d, trial) for d in setup.dims}
        for ci, case in enumerate(CASES):
            g = torch.Generator().manual_seed(1000 * trial + ci)
            start, goal, _, _ = query_states(skill, case, setup.queries, g)
            line = straight_line(start, goal, num_points)
            rmse, sq, cnt, fails, t_oracle = waypoint_rmse(skill, line, g)
            with Timer() as t_line:
                straight_line(start, goal, num_points)
            records.append(dict(trial=trial, case=case, method="straight_line", d=None,
                                rmse=rmse, sq=sq, count=cnt, fails=fails,
                                time_s=t_line.seconds / len(start), single_time_s=math.nan,
                                oracle_time_s=t_oracle / len(start),
                                converged=math.nan, flagged=math.nan))
            for d, (model, data) in models.items():
                tm.geodesic(model, start[:2], goal[:2], num_points=num_points)     # warm up
                with Timer() as t_plan:
                    res = tm.geodesic(model, start, goal, num_points=num_points)
                singles = []
                for i in range(min(single_queries, len(start))):
                    with Timer() as t_one:
                        tm.geodesic(model, start[i:i + 1], goal[i:i + 1], num_points=num_points)
                    singles.append(t_one.seconds)
                rmse, sq, cnt, fails, t_oracle = waypoint_rmse(skill, res.path, g)
                records.append(dict(trial=trial, case=case, method="geodesic", d=d,
                                    rmse=rmse, sq=sq, count=cnt, fails=fails,
                                    time_s=t_plan.seconds / len(start),
                                    single_time_s=statistics.mean(singles),
                                    oracle_time_s=t_oracle / len(start),
                                    converged=float(res.converged.float().mean()),
                                    flagged=float(res.extrapolation.float().mean())))
                if trial == 0:
                    samples[(case, d)] = dict(path=res.path, line=line, data=data)
            last = records[-1]
            log(f"{setup.name} trial {trial} {case}: geodesic median RMSE "
                f"{float(last['rmse'].nanmedian()):.3g}, straight line "
                f"{float(records[-1 - len(models)]['rmse'].nanmedian()):.3g}")
    return summarise(setup, records, num_points), samples


def summarise(setup: SkillSetup, records: list[dict], num_points: int) -> list[dict]:
    rows = []
    keys = sorted({(r["case"], r["method"], r["d"]) for r in records},
                  key=lambda k: (CASES.index(k[0]), k[1] != "geodesic", k[2] or 0))
    for case, method, d in keys:
        recs = [r for r in records if (r["case"], r["method"], r["d"]) == (case, method, d)]
        rmse = torch.cat([r["rmse"] for r in recs])
        rmse = rmse[~rmse.isnan()]
        trial_rmse = torch.tensor([float((r["sq"].sum() / r["count"].sum().clamp_min(1)).sqrt())
                                   for r in recs], dtype=torch.float64)
        rows.append({
            "skill": setup.name, "d": d if d is not None else "", "case": case, "method": method,
            "rmse_median": float(rmse.median()), "rmse_mean": float(rmse.mean()),
            "rmse_std": float(rmse.std()) if len(rmse) > 1 else 0.0,
            "trial_rmse_mean": float(trial_rmse.mean()),
            "trial_rmse_std": float(trial_rmse.std()) if len(trial_rmse) > 1 else 0.0,
            "time_s": statistics.mean(r["time_s"] for r in recs),
            "single_time_s": statistics.mean(r["single_time_s"] for r in recs),
            "oracle_time_s": statistics.mean(r["oracle_time_s"] for r in recs),
            "converged": statistics.mean(r["converged"] for r in recs),
            "flagged_extrapolation": statistics.mean(r["flagged"] for r in recs),
            "oracle_failures": sum(r["fails"] for r in recs),
            "queries": int(len(rmse)), "trials": setup.trials, "T": num_points,
            "train_points": setup.train_points, "kernels": setup.kernels,
        })
    geo = {(r["case"], r["d"]): r for r in rows if r["method"] == "geodesic"}
    line = {r["case"]: r for r in rows if r["method"] == "straight_line"}
    for (case, _), r in geo.items():
        r["rmse_over_straight_line"] = r["rmse_median"] / line[case]["rmse_median"]
    return rows


# ---------------------------------------------------------------------------- figures
def rmse_figure(rows):
    """Fig. 9(c): median waypoint RMSE (log scale), geodesic against the straight line."""
    import matplotlib.pyplot as plt

    groups = sorted({(r["skill"], r["d"]) for r in rows if r["method"] == "geodesic"},
                    key=lambda k: (k[0], k[1]))
    fig, axes = plt.subplots(1, len(groups), figsize=(3.6 * len(groups), 3.4), squeeze=False)
    for ax, (skill, d) in zip(axes[0], groups):
        for ci, case in enumerate(CASES):
            for mi, (method, colour) in enumerate((("geodesic", "tab:blue"),
                                                   ("straight_line", "tab:grey"))):
                r = next(r for r in rows if r["skill"] == skill and r["case"] == case
                         and r["method"] == method and (method != "geodesic" or r["d"] == d))
                ax.bar(ci + 0.38 * (mi - 0.5), r["trial_rmse_mean"], 0.36, color=colour,
                       yerr=r["trial_rmse_std"], capsize=3,
                       label=method.replace("_", " ") if ci == 0 else None)
        ax.set_yscale("log")
        ax.set_xticks(range(len(CASES)), CASES)
        ax.set_title(f"{skill} (d={d})", fontsize=9)
        ax.set_ylabel("waypoint RMSE vs oracle [rad]")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def time_figure(rows):
    """Fig. 9(d): time per trajectory — one geodesic alone, in a batch, and the oracle."""
    import matplotlib.pyplot as plt

    geo = [r for r in rows if r["method"] == "geodesic"]
    labels = [f"{r['skill']}\nd={r['d']} {r['case'][:6]}" for r in geo]
    fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(geo)), 3.6))
    x = torch.arange(len(geo)).tolist()
    for off, key, colour, label in ((-0.27, "single_time_s", "tab:blue", "geodesic (alone)"),
                                    (0.0, "time_s", "tab:cyan", "geodesic (batched, per path)"),
                                    (0.27, "oracle_time_s", "tab:red", "oracle (same waypoints)")):
        ax.bar([i + off for i in x], [r[key] for r in geo], 0.26, color=colour, label=label)
    ax.set_yscale("log")
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylabel("seconds per trajectory")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def paths_figure(skill_name, samples):
    """Fig. 9(a)/(b): sample interpolating and extrapolating geodesics in task space."""
    import matplotlib.pyplot as plt

    import torchmanifold as tm

    skill = tm.load_skill(skill_name)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.2))
    for ax, case in zip(axes, CASES):
        key = next(k for k in samples if k[0] == case)
        s = samples[key]
        if skill.pool is not None:
            grid = skill.pool
            ax.scatter(grid[:, 0], grid[:, 1], s=2, color="0.85")
        ax.scatter(s["data"].x[:, 0], s["data"].x[:, 1], s=6, color="0.55", label="training")
        for i in range(min(12, len(s["path"]))):
            tp = skill.task(s["path"][i])
            tl = skill.task(s["line"][i])
            ax.plot(tp[:, 0], tp[:, 1], color="tab:blue", lw=1.2,
                    label="geodesic" if i == 0 else None)
            ax.plot(tl[:, 0], tl[:, 1], color="tab:grey", lw=0.8, ls="--",
                    label="straight line (joint space)" if i == 0 else None)
            ax.scatter(tp[[0, -1], 0], tp[[0, -1], 1], s=12, color="k", zorder=3)
        ax.set_title(f"{skill_name}: {case}", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x")
        ax.set_ylabel("y")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------- main
COLUMNS = ["skill", "d", "case", "method", "rmse_median", "rmse_mean", "rmse_std",
           "trial_rmse_mean", "trial_rmse_std", "rmse_over_straight_line", "time_s",
           "single_time_s", "oracle_time_s", "converged", "flagged_extrapolation", "queries"]


def main(quick: bool = False, skills=None, num_points: int = 20, out=None) -> list[dict]:
    setup_threads()
    skills = list(skills or FULL)
    for name in skills:
        if name not in FULL:
            raise ValueError(f"skills: expected names from {sorted(FULL)}, got {name!r}")
    out = results_dir(out)
    rows, figures = [], {}
    for name in skills:
        setup = FULL[name]
        if quick:
            setup = SkillSetup(setup.name, setup.train_points, setup.dims, setup.kernels,
                               min(setup.trials, QUICK_TRIALS), QUICK_QUERIES,
                               setup.fresh_training)
        skill_rows, samples = run_skill(setup, num_points)
        for r in skill_rows:
            r["settings"] = asdict(setup) | {"quick": quick}
        rows += skill_rows
        if name.startswith("arm3"):
            figures[f"{NAME}_paths_{name}.png"] = paths_figure(name, samples)
    figures[f"{NAME}_rmse.png"] = rmse_figure(rows)
    figures[f"{NAME}_time.png"] = time_figure(rows)
    report(NAME, rows, COLUMNS, out, figures)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_TRIALS} trials of "
                        f"{QUICK_QUERIES} queries per case")
    parser.add_argument("--skills", nargs="+", default=None, help=f"subset of {sorted(FULL)}")
    parser.add_argument("--num-points", type=int, default=20, help="T waypoints (20)")
    parser.add_argument("--out", default=None, help="results directory (./results)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.skills, args.num_points, args.out)

    run_guarded(parser.prog, work, {"--out": args.out})
