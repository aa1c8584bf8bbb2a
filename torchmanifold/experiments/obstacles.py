"""§IV-B, §V-B3, Fig. 11: constrained geodesics that avoid obstacles placed on the unconstrained ones.

Protocol, per skill (arm3_weighted: 100 training targets, d = 2, K = 10; kuka_tray: the cached
500, d = 3, K = 20):

1. candidate queries: start and goal states are oracle solutions of random targets of the
   skill's sampler (held out from the training set); the unconstrained geodesic (T = 20) is
   planned between them;
2. the obstacle: a sphere (a disc for arm3's 2-D task) centred on the task point of the path's
   midpoint (the mean of waypoints 10 and 11), radius 0.4 × the smaller task distance from the
   centre to the start's and the goal's task points, capped at r_max (0.1 m arm3, 0.06 m kuka)
   and at the smallest distance of the centre to any link of the robot at the start or the
   goal less twice the fk margin (:func:`._obstacle_queries.place_sphere`) — a sphere that holds a fixed endpoint
   within the clearance is not a planning query, the robot cannot avoid it; a candidate is kept
   when that radius is at least r_min (0.04 / 0.03 m), the sphere grown by 2 r stays inside
   the region the training data covers (so a detour exists on the learnt manifold: arm3 within
   reach 0.97, kuka inside the workspace box grown by 0.05 m) and no obstacle point mapped from
   it (points mode) lies within r of the start or the goal. The first 50 kept candidates are
   the queries — each unconstrained path runs through its sphere; ``skipped_endpoint`` /
   ``skipped_points`` count the candidates skipped because an endpoint's links / a mapped
   obstacle point left no sphere of r_min outside the clearance, ``skipped_other`` those too
   short, without room or not converged;
3. both kinds of obstacle: ``points`` (the sphere's solid sampled, 200 samples, and mapped onto
   the manifold by :func:`~torchmanifold.planning.ik.manifold_ik`; Algorithm 2) and ``fk``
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

Executable paths, per row: ``blocked`` — the share of unconstrained paths that are not
clear under the same check (continuous path; fk: every link); ``success_rate`` — the share of
constrained paths clear by it (``res.clear``); ``min_clearance_ratio`` — the smallest (and
``median_clearance_ratio`` the median) continuous clearance over the requested one;
``turn_joint_max`` / ``turn_task_max`` — the sharpest turn (degrees) of any constrained path in
joint and task space at T = 20 (``free_turn_*`` of the unconstrained ones); ``length_ratio`` —
median constrained / unconstrained length; ``limit_violations`` — waypoints outside the model's
joint limits; ``time_ratio`` — constrained / unconstrained planning time. Two more rows:
``point`` (arm3_weighted: 20 training-state pairs, one obstacle point at
the middle waypoint of each geodesic, the default clearance, T = 20 and T = 80:
``clearance_T80_ratio``) and ``moving`` (a ball moving into the middle of the path during a
rollout of the ManifoldController, fk mode with all links: ``min_clearance_ratio`` over the
whole rollout, ``reached``).

    python -m torchmanifold.experiments.obstacles [--quick] [--skills arm3_weighted kuka_tray]

The measured rows of the quick and full study are on the documentation's Reproductions page.

Writes results/obstacles.json and obstacles_<skill>.png (Fig. 11: red unconstrained, blue
constrained, start and goal marked; the obstacle points in joint space; in task space the
spheres drawn as spheres on 3-D axes for kuka_tray, as discs for arm3's planar task).
"""
from __future__ import annotations

import argparse
import math
from dataclasses import asdict

import torch

from ..planning.obstacles import Obstacles, Sphere, path_clearance
from ._common import Timer, report, results_dir, setup_threads
from ._obstacle_queries import FULL, QUICK_QUERIES, T, Setup, blocked_queries, obstacle_settings
from .geodesic_accuracy import waypoint_rmse

NAME = "obstacles"
KINDS = ("points", "fk")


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


#: Turns are measured where both segments exceed this fraction of the path's mean segment.
TURN_MIN_SEGMENT = 0.01


def sharpest_turn(path: torch.Tensor, min_segment: float = TURN_MIN_SEGMENT) -> torch.Tensor:
    """(B, T, X) -> (B,) the largest angle between consecutive segments (degrees).

    A direction is undefined on a segment of (near) zero length — a task point that stands
    still while the joints move — so a turn counts only where both of its segments are longer
    than ``min_segment`` × the path's mean segment (0: every waypoint, the old definition, which
    read a zero-length segment as a 90° turn). The study reports both
    (``turn_task_max_all_waypoints``) and the shorter segment at each path's sharpest task-space
    turn over its mean segment (``task_segment_min_ratio``, the smallest over the queries).
    """
    d = path[:, 1:] - path[:, :-1]
    s = d.norm(dim=-1)                                                   # (B, T−1)
    cos = (d[:, 1:] * d[:, :-1]).sum(-1) / (s[:, 1:] * s[:, :-1]).clamp_min(1e-300)
    ang = torch.rad2deg(torch.acos(cos.clamp(-1.0, 1.0)))
    if min_segment > 0:
        long = s > min_segment * s.mean(-1, keepdim=True)
        ang = torch.where(long[:, 1:] & long[:, :-1], ang, torch.zeros_like(ang))
    return ang.amax(-1)


def turn_segment_ratio(path: torch.Tensor) -> torch.Tensor:
    """(B, T, X) -> (B,) the shorter segment at each path's sharpest turn (old definition) over
    the path's mean segment: how well defined that turn's directions are."""
    d = path[:, 1:] - path[:, :-1]
    s = d.norm(dim=-1)
    cos = (d[:, 1:] * d[:, :-1]).sum(-1) / (s[:, 1:] * s[:, :-1]).clamp_min(1e-300)
    at = torch.acos(cos.clamp(-1.0, 1.0)).argmax(-1, keepdim=True)
    short = torch.minimum(s[:, 1:], s[:, :-1]).gather(1, at)[:, 0]
    return short / s.mean(-1).clamp_min(1e-300)


def _limit_violations(model, path: torch.Tensor) -> int:
    if model.lower is None:
        return 0
    lo, hi = model.lower.to(path), model.upper.to(path)
    return int(((path < lo - 1e-9) | (path > hi + 1e-9)).any(-1).sum())


def executable(model, skill, free, res, kind, sphere, t_free, t_con) -> dict:
    """The executability measures of one batch of constrained paths (see the module docstring)."""
    b, t, dim = res.path.shape
    if kind == "point":
        blocked = ~path_clearance(model, free.path, Obstacles(points=res.obstacle_points))[0]
    else:
        spec = Obstacles(shapes=[sphere], mode=kind, task=skill)
        blocked = ~path_clearance(model, free.path, spec)[0]
    task = skill.task(res.path.reshape(-1, dim)).reshape(b, t, -1)
    free_task = skill.task(free.path.reshape(-1, dim)).reshape(b, t, -1)
    ratio = res.min_clearance / res.clearance
    ok = ~res.endpoint_inside
    return {
        "blocked": float(blocked.double().mean()),
        "success_rate": float(res.clear.double().mean()),
        "requested_clearance": float(res.clearance[0]),
        "min_clearance_ratio": float(ratio.min()),
        "median_clearance_ratio": float(ratio.median()),
        "turn_joint_max": float(sharpest_turn(res.path).max()),
        "turn_joint_median": float(sharpest_turn(res.path).median()),
        "turn_task_max": float(sharpest_turn(task).max()),
        "turn_task_max_all_waypoints": float(sharpest_turn(task, 0.0).max()),
        "task_segment_min_ratio": float(turn_segment_ratio(task).min()),
        "free_graph": int(res.free_graph.sum()),
        "free_turn_joint_max": float(sharpest_turn(free.path).max()),
        "free_turn_task_max": float(sharpest_turn(free_task).max()),
        "length_ratio": float((res.length / free.length).median()),
        "length_ratio_max": float((res.length / free.length).max()),
        "limit_violations": _limit_violations(model, res.path),
        "time_ratio": t_con / t_free,
        # queries whose fixed start or goal lies within the clearance (fk: some link) cannot
        # be cleared; the measures over the others:
        "endpoint_inside": int(res.endpoint_inside.sum()),
        "success_rate_free_ends": float(res.clear[ok].double().mean()) if bool(ok.any()) else math.nan,
        "min_clearance_ratio_free_ends": float(ratio[ok].min()) if bool(ok.any()) else math.nan,
        "turn_joint_max_free_ends": float(sharpest_turn(res.path[ok]).max()) if bool(ok.any()) else math.nan,
        "turn_task_max_free_ends": float(sharpest_turn(task[ok]).max()) if bool(ok.any()) else math.nan,
    }


def point_study(log=print) -> dict:
    """The point protocol on arm3_weighted (see the module docstring)."""
    import torchmanifold as tm

    skill = tm.load_skill("arm3_weighted")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    g = torch.Generator().manual_seed(1)
    i = torch.randint(0, 100, (80,), generator=g)
    j = torch.randint(0, 100, (80,), generator=g)
    free = tm.geodesic(model, data.q[i], data.q[j], num_points=T)
    keep = ((free.length > 4 * model.mean_nearest_distance) & free.converged).nonzero()[:20, 0]
    start, goal = data.q[i][keep], data.q[j][keep]
    with Timer() as t0:
        free = tm.geodesic(model, start, goal, num_points=T)
    point = free.path[:, T // 2:T // 2 + 1]
    with Timer() as t1:
        res = tm.geodesic(model, start, goal, num_points=T, obstacles=point)
    res80 = tm.geodesic(model, start, goal, num_points=80, obstacles=point)
    g = torch.Generator().manual_seed(0)
    rmse = waypoint_rmse(skill, res.path, g)[0]
    free_rmse = waypoint_rmse(skill, free.path, g)[0]
    row = {"skill": "arm3_weighted", "obstacle": "point", "queries": len(start)}
    row |= executable(model, skill, free, res, "point", None, t0.seconds, t1.seconds)
    row |= {"clearance_T80_ratio_max": float((res80.min_clearance / res.min_clearance - 1)
                                             .abs().max() + 1),
            "success_rate_T80": float(res80.clear.double().mean()),
            "rmse": float(rmse.nanmean()), "unconstrained_rmse": float(free_rmse.nanmean()),
            "time_s": t1.seconds / len(start), "unconstrained_time_s": t0.seconds / len(start),
            "endpoints_fixed": bool(torch.equal(res.path[:, 0], start)
                                    and torch.equal(res.path[:, -1], goal)),
            "settings": {"T": T, "d": 2, "K": 10, "train_points": 100}}
    log(f"arm3_weighted point: clear {row['success_rate']:.2f}, clearance ratio "
        f"{row['min_clearance_ratio']:.3f}, turns {row['turn_joint_max']:.1f}/"
        f"{row['turn_task_max']:.1f} deg, T80 ratio {row['clearance_T80_ratio_max']:.3f}")
    return row


def moving_study(log=print, dt: float = 0.004) -> dict:
    """A ball moving into the path during a rollout (see the module docstring)."""
    import torchmanifold as tm
    from ..control import ManifoldController, rollout

    skill = tm.load_skill("arm3_weighted")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    inner = (skill.task(data.q).norm(dim=1) < 0.85).nonzero().squeeze(1)
    start, goal = data.q[inner[[1, 15]]], data.q[inner[[40, 45]]]
    free = tm.geodesic(model, start, goal, num_points=T)
    x = skill.task(free.path.reshape(-1, 3)).reshape(len(start), T, 2)
    mid = x[:, T // 2]
    d = x[:, T // 2 + 2] - x[:, T // 2 - 2]
    n = torch.stack([-d[:, 1], d[:, 0]], 1)
    n = n / n.norm(dim=1, keepdim=True)
    n = torch.where(((n * mid).sum(-1) < 0)[:, None], -n, n)
    far = mid + 0.35 * n

    def obstacles(t):
        a = min(max((t - 0.05) / 0.3, 0.0), 1.0)
        return Obstacles(shapes=[Sphere(far + a * (mid - far), 0.05)], task=skill)

    ctl = ManifoldController(model, skill=skill, obstacles=obstacles)
    with Timer() as t1:
        res = rollout(ctl, start, goal, dt=dt, settle=0.2)
    row = {"skill": "arm3_weighted", "obstacle": "moving", "queries": len(start),
           "success_rate": float(res.reached.double().mean()),
           "requested_clearance": res.required_clearance,
           "min_clearance_ratio": float(res.min_clearance.min() / res.required_clearance),
           "replans_mean": float(ctl.obstacle_replans.double().mean()),
           "final_error_max": float(res.final_error.max()), "time_s": t1.seconds / len(start),
           "settings": {"dt": dt, "duration": ctl.settings.duration, "radius": 0.05}}
    log(f"arm3_weighted moving: reached {row['success_rate']:.2f}, min clearance ratio "
        f"{row['min_clearance_ratio']:.3f}, replans {row['replans_mean']:.1f}")
    return row


def run_skill(setup: Setup, log=print):
    import torchmanifold as tm

    skill = tm.load_skill(setup.name)
    data = skill.dataset(setup.train_points, seed=0, progress=False)
    model = tm.fit_manifold(data, d=setup.d, num_kernels=setup.kernels, seed=0)
    g = torch.Generator().manual_seed(7)
    settings = obstacle_settings()
    q = blocked_queries(skill, model, setup, setup.queries, g, settings)
    start, goal = q["start"], q["goal"]
    sphere = Sphere(q["centre"], q["radius"])
    b, dim = start.shape
    tm.geodesic(model, start[:2], goal[:2], num_points=T)                    # warm up
    with Timer() as t0:
        free = tm.geodesic(model, start, goal, num_points=T)
    free_rmse = waypoint_rmse(skill, _sub(free.path, setup.rmse_stride), g)[0]
    rows, samples = [], {}
    for kind in KINDS:
        with Timer() as t1:
            spec = Obstacles(shapes=[sphere], mode=kind, task=skill, settings=settings)
            res = tm.geodesic(model, start, goal, num_points=T, obstacles=spec)
        task = skill.task(res.path.reshape(-1, dim)).reshape(b, T, -1)
        dense = skill.task(_dense(res.path).reshape(-1, dim)).reshape(b, -1, task.shape[-1])
        sd = sphere.signed_distance(task)[:, 1:-1]
        sd_dense = sphere.signed_distance(dense)
        rmse = waypoint_rmse(skill, _sub(res.path, setup.rmse_stride), g)[0]
        fixed = bool(torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal))
        row = {
            "skill": setup.name, "obstacle": kind, "queries": b,
            "task_waypoint_success_rate": float((sd > 0).all(-1).double().mean()),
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
            "skipped_endpoint": q["skipped_endpoint"],
            "skipped_points": q["skipped_points"], "skipped_other": q["skipped_other"],
            "radius_mean": float(q["radius"].mean()),
            "rmse_waypoints": "every interior" if setup.rmse_stride == 1 else
                              f"every {setup.rmse_stride}rd interior",
            "settings": asdict(settings) | {"T": T, "d": setup.d, "K": setup.kernels,
                                            "train_points": setup.train_points},
        }
        row |= executable(model, skill, free, res, kind, sphere, t0.seconds, t1.seconds)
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


COLUMNS = ["skill", "obstacle", "queries", "skipped_endpoint", "skipped_points", "blocked",
           "endpoint_inside", "success_rate", "free_graph", "min_clearance_ratio", "turn_joint_max",
           "turn_task_max", "turn_task_max_all_waypoints", "free_turn_joint_max", "free_turn_task_max", "length_ratio",
           "limit_violations", "rmse", "unconstrained_rmse", "time_s", "time_ratio"]


def main(quick: bool = False, skills=None, out=None, viewer=None) -> list[dict]:
    """The study; ``viewer``: a folder for a 3-D viewer recording per skill (``obstacles_<skill>
    .html``: the robot along the constrained geodesics around each query's sphere, the plain
    geodesic as the ghost; the ``viz`` extra)."""
    from ..pipeline.viz.obstacles import obstacle_figure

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
        if viewer is not None:
            _record(name, res, sphere, viewer)
        figures[f"{NAME}_{name}.png"] = obstacle_figure(
            model, res, task, free_task, shapes=[sphere], max_paths=5,
            title=f"{name}: constrained geodesics around spheres (points mode, Algorithm 2)")
    rows.append(point_study())
    rows.append(moving_study(dt=0.01 if quick else 0.004))
    report(NAME, rows, COLUMNS, out, figures)
    return rows


def _record(name: str, res, sphere, folder) -> None:
    """A viewer recording of one skill's constrained geodesics (points mode) around the spheres."""
    from pathlib import Path

    import torchmanifold as tm
    from ..viz import Viewer

    skill = tm.load_skill(name)
    with Viewer(skill.robot) as v:
        v.show_path(res, baseline="unconstrained")
        v.show_obstacles(Obstacles(shapes=[sphere], mode="points", task=skill))
        v.record(Path(folder) / f"{NAME}_{name}.html")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_QUERIES} queries per skill")
    parser.add_argument("--skills", nargs="+", default=None, help=f"subset of {sorted(FULL)}")
    parser.add_argument("--out", default=None, help="results directory (./results)")
    parser.add_argument("--viewer", default=None, metavar="DIR",
                        help="write a 3-D viewer recording per skill there (the viz extra)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.skills, args.out, args.viewer)

    run_guarded(parser.prog, work, {"--out": args.out, "--viewer": args.viewer})
