"""§IV-B, §V-B3, Fig. 11: constrained geodesics that avoid obstacles placed on the unconstrained ones.

Protocol, per skill (arm3_weighted: 100 training targets, d = 2, K = 10; kuka_tray: the cached
500, d = 3, K = 20):

1. candidate queries: start and goal states are oracle solutions of random targets of the
   skill's sampler (held out from the training set); the unconstrained geodesic (T = 20) is
   planned between them;
2. the obstacle: a sphere (a disc for arm3's 2-D task) centred on the task point of the path's
   midpoint (the mean of waypoints 10 and 11), radius 0.4 × the smaller task distance from the
   centre to the start's and the goal's task points, capped at r_max (0.1 m arm3, 0.06 m kuka);
   a candidate is kept when that radius is at least r_min (0.04 / 0.03 m) and the sphere grown
   by 2 r stays inside the region the training data covers (so a detour exists on the learnt
   manifold): arm3 within reach 0.97, kuka inside the workspace box grown by 0.05 m. The first
   50 kept candidates are the queries — each unconstrained path runs through its sphere;
3. both kinds of obstacle: ``points`` (the sphere's solid sampled, 200 samples, and mapped onto
   the manifold by :func:`~torchmanifold.planning.obstacles.manifold_ik`; Algorithm 2) and ``fk``
   (the tip's signed distance through forward kinematics), with the same settings otherwise.

Scores per kind: success_rate — the share of queries whose every waypoint's task point lies
outside the sphere (``dense_success_rate``: also 4 points on every segment, the path as the
controller would interpolate it); clear_rate — the solver's own flag; min_clearance — the
smallest signed task-space distance of a waypoint to its sphere over all queries (m) and its
median over queries; length_overhead — mean constrained / unconstrained length − 1;
rmse — the waypoint RMSE against the oracle (every interior waypoint's task point solved by the
oracle, as in geodesic_accuracy; for kuka every 3rd interior waypoint, to bound the oracle's
cost) beside ``unconstrained_rmse`` of the unconstrained geodesics on the same waypoints;
time_s — seconds per query of one batched constrained call (mapping included) and
``unconstrained_time_s`` of the unconstrained call. For the points kind ``ik_rmse`` is the RMSE
of 60 mapped obstacle points against the oracle's solutions of their task samples.

    python -m torchmanifold.experiments.obstacles [--quick] [--skills arm3_weighted kuka_tray]

Writes results/obstacles.json and obstacles_<skill>.png (Fig. 11: red unconstrained, blue
constrained, the obstacle points in joint space and the spheres in task space).
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass

import torch

from ._common import Timer, report, results_dir, setup_threads
from .geodesic_accuracy import waypoint_rmse

NAME = "obstacles"
KINDS = ("points", "fk")


@dataclass(frozen=True)
class Setup:
    name: str
    train_points: int
    d: int
    kernels: int
    queries: int
    r_max: float
    r_min: float
    rmse_stride: int


FULL = {
    "arm3_weighted": Setup("arm3_weighted", 100, 2, 10, 50, 0.10, 0.04, 1),
    "kuka_tray": Setup("kuka_tray", 500, 3, 20, 50, 0.06, 0.03, 3),
}
QUICK_QUERIES = 8
T = 20


def obstacle_settings():
    from ..planning.obstacles import ObstacleSettings

    return ObstacleSettings()


def _room(setup: Setup, centre: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """(B, m), (B,) -> (B,) bool: the sphere grown by 2 r lies in the data's region."""
    grown = 3.0 * radius
    if setup.name == "arm3_weighted":
        return centre.norm(dim=-1) + grown <= 0.97
    from ..skills.kuka import WORKSPACE

    lo = torch.tensor([a for a, _ in WORKSPACE], dtype=centre.dtype) - 0.05
    hi = torch.tensor([b for _, b in WORKSPACE], dtype=centre.dtype) + 0.05
    return ((centre - grown[:, None] >= lo) & (centre + grown[:, None] <= hi)).all(-1)


def blocked_queries(skill, model, setup: Setup, n: int, g: torch.Generator):
    """n queries whose unconstrained geodesics run through a sphere built on them.

    Returns:
        dict: start, goal (n, D); sphere centre (n, m), radius (n,); the unconstrained result;
        candidates tried.
    """
    import torchmanifold as tm

    from .geodesic_accuracy import query_states

    starts, tried = [], 0
    have = 0
    for _ in range(6):
        want = max(8, 2 * (n - have))
        s, e, _, _ = query_states(skill, "interpolation", want, g)
        tried += len(s)
        res = tm.geodesic(model, s, e, num_points=T)
        task = skill.task(res.path.reshape(-1, s.shape[1])).reshape(len(s), T, -1)
        centre = 0.5 * (task[:, T // 2 - 1] + task[:, T // 2])
        ends = torch.minimum((task[:, 0] - centre).norm(dim=-1), (task[:, -1] - centre).norm(dim=-1))
        radius = (0.4 * ends).clamp_max(setup.r_max)
        keep = (radius >= setup.r_min) & _room(setup, centre, radius) & res.converged
        starts.append((s[keep], e[keep], centre[keep], radius[keep]))
        have += int(keep.sum())
        if have >= n:
            break
    s, e, c, r = (torch.cat(parts)[:n] for parts in zip(*starts))
    if len(s) < n:
        raise RuntimeError(f"{skill.name}: only {len(s)} of {tried} candidate queries are "
                           f"blocked with room for a detour; {n} needed")
    return dict(start=s, goal=e, centre=c, radius=r, tried=tried)


def _dense(path: torch.Tensor, per_segment: int = 4) -> torch.Tensor:
    """(B, T, D) -> (B, (T−1) per_segment + 1, D): the polyline sampled evenly on each segment."""
    frac = torch.arange(per_segment, dtype=path.dtype) / per_segment
    seg = path[:, :-1, None] + frac[None, None, :, None] * (path[:, 1:] - path[:, :-1])[:, :, None]
    return torch.cat([seg.reshape(path.shape[0], -1, path.shape[-1]), path[:, -1:]], 1)


def _sub(paths: torch.Tensor, stride: int) -> torch.Tensor:
    """Keep the endpoints and every stride-th interior waypoint (for the oracle's RMSE)."""
    if stride <= 1:
        return paths
    inner = torch.arange(1, paths.shape[1] - 1, stride)
    keep = torch.cat([torch.tensor([0]), inner, torch.tensor([paths.shape[1] - 1])])
    return paths[:, keep]


def run_skill(setup: Setup, log=print):
    import torchmanifold as tm
    from ..planning.obstacles import Sphere

    skill = tm.load_skill(setup.name)
    data = skill.dataset(setup.train_points, seed=0, progress=False)
    model = tm.fit_manifold(data, d=setup.d, num_kernels=setup.kernels, seed=0)
    g = torch.Generator().manual_seed(7)
    q = blocked_queries(skill, model, setup, setup.queries, g)
    start, goal = q["start"], q["goal"]
    sphere = Sphere(q["centre"], q["radius"])
    b, dim = start.shape
    tm.geodesic(model, start[:2], goal[:2], num_points=T)                    # warm up
    with Timer() as t0:
        free = tm.geodesic(model, start, goal, num_points=T)
    free_rmse = waypoint_rmse(skill, _sub(free.path, setup.rmse_stride), g)[0]
    settings = obstacle_settings()
    rows, samples = [], {}
    for kind in KINDS:
        with Timer() as t1:
            res = tm.geodesic(model, start, goal, num_points=T, obstacles=sphere,
                              obstacle_mode=kind, task=skill, obstacle_settings=settings)
        task = skill.task(res.path.reshape(-1, dim)).reshape(b, T, -1)
        dense = skill.task(_dense(res.path).reshape(-1, dim)).reshape(b, -1, task.shape[-1])
        sd = sphere.signed_distance(task)[:, 1:-1]
        sd_dense = sphere.signed_distance(dense)
        rmse = waypoint_rmse(skill, _sub(res.path, setup.rmse_stride), g)[0]
        fixed = bool(torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal))
        row = {
            "skill": setup.name, "obstacle": kind, "queries": b,
            "success_rate": float((sd > 0).all(-1).double().mean()),
            "dense_success_rate": float((sd_dense > 0).all(-1).double().mean()),
            "clear_rate": float(res.clear.double().mean()),
            "min_clearance": float(sd.amin()),
            "median_clearance": float(sd.amin(-1).median()),
            "length_overhead": float((res.length / free.length).mean() - 1),
            "length_overhead_median": float((res.length / free.length).median() - 1),
            "rmse": float(rmse.nanmean()), "unconstrained_rmse": float(free_rmse.nanmean()),
            "rmse_median": float(rmse.nanmedian()),
            "unconstrained_rmse_median": float(free_rmse.nanmedian()),
            "rmse_ratio": float(rmse.nanmean() / free_rmse.nanmean()),
            "time_s": t1.seconds / b, "unconstrained_time_s": t0.seconds / b,
            "iterations_mean": float(res.obstacle_iterations.double().mean()),
            "manifold_error_max": float(res.manifold_error.max()),
            "unconstrained_collided": float((sphere.signed_distance(
                skill.task(free.path.reshape(-1, dim)).reshape(b, T, -1))[:, 1:-1] <= 0)
                .any(-1).double().mean()),
            "endpoints_fixed": fixed, "candidates": q["tried"],
            "radius_mean": float(q["radius"].mean()),
            "rmse_waypoints": "every interior" if setup.rmse_stride == 1 else
                              f"every {setup.rmse_stride}rd interior",
            "settings": asdict(settings) | {"T": T, "d": setup.d, "K": setup.kernels,
                                            "train_points": setup.train_points},
        }
        if kind == "points":
            pts = res.obstacle_points[res.obstacle_mask]
            xs = skill.task(pts)
            pick = torch.randperm(len(pts), generator=g)[:60]
            sol = skill.solve(xs[pick], generator=g, warn_ties=False)
            ok = sol.ok & ~sol.tie
            row["ik_rmse"] = float((pts[pick][ok] - sol.q[ok]).pow(2).mean().sqrt())
            row["ik_mapped"] = float(res.obstacle_mask.double().mean())
        rows.append(row)
        samples[kind] = (res, task, skill.task(free.path.reshape(-1, dim)).reshape(b, T, -1))
        log(f"{setup.name} {kind}: success {row['success_rate']:.2f} (dense "
            f"{row['dense_success_rate']:.2f}), min clearance {row['min_clearance']:.3g}, "
            f"overhead {row['length_overhead']:.3f}, rmse {row['rmse']:.3g} vs "
            f"{row['unconstrained_rmse']:.3g}, {row['time_s'] * 1e3:.1f} ms/query")
    return rows, samples, model, sphere


COLUMNS = ["skill", "obstacle", "queries", "success_rate", "dense_success_rate", "clear_rate",
           "min_clearance", "length_overhead", "rmse", "unconstrained_rmse", "rmse_ratio",
           "time_s", "unconstrained_time_s"]


def main(quick: bool = False, skills=None, out=None) -> list[dict]:
    from ..pipeline.viz import obstacle_figure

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
            setup = Setup(**(asdict(setup) | {"queries": QUICK_QUERIES}))
        skill_rows, samples, model, sphere = run_skill(setup)
        for r in skill_rows:
            r["settings"]["quick"] = quick
        rows += skill_rows
        res, task, free_task = samples["points"]
        figures[f"{NAME}_{name}.png"] = obstacle_figure(
            model, res, task, free_task, shapes=[sphere], max_paths=5,
            title=f"{name}: constrained geodesics around spheres (points mode, Algorithm 2)")
    report(NAME, rows, COLUMNS, out, figures)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_QUERIES} queries per skill")
    parser.add_argument("--skills", nargs="+", default=None, help=f"subset of {sorted(FULL)}")
    parser.add_argument("--out", default=None, help="results directory (./results)")
    args = parser.parse_args()
    main(args.quick, args.skills, args.out)
