"""Table II (§VII-C; Figs. 25–27): NAO balancing on one leg — oracle, projection and geodesics.

The balance manifold (``nao_balance``: standing on the left foot, the right foot anywhere in
Eq. 24's box, the CoM over the stance sole; :mod:`torchmanifold.skills.nao`) is learnt from
``train_points`` oracle poses, with d and K chosen by cross-validation (§III-D: the elbow of the
held-out tangent error for each K in ``kernel_grid``; the d most K agree on, and the K with the
smallest held-out error at that d). Then, over ``trials`` trials:

- ``oracle``: random targets from Eq. 24's box solved by the oracle (no pose discarded);
  ``time_s`` per target (all targets batched); stable/unstable count the converged ones (the
  paper's † — unreachable targets are not counted);
- ``random``: poses uniform within the joint limits (Fig. 26's grey skeletons);
- ``projection``: each random pose projected onto the learnt manifold *within the data's
  support* (:func:`tm.projection` with ``bound=SUPPORT_BOUND``, batched; ``time_s`` per pose):
  random poses are far from the data, and their closest points on the learnt manifold mostly lie
  beyond it, where the model extrapolates (the balance manifold is only known where the oracle's
  poses are), so the on-manifold path from the nearest training state towards the closest point
  is cut at its last waypoint within one training-state spacing (the poses' median
  nearest-neighbour distance) of a training pose; ``rmse``: the root mean square joint error
  (rad) of each projection against the oracle's pose for the projection's own swing-foot
  position, averaged over the projections the oracle solves;
- ``projection_unbounded``: the same with the plain closest point of the learnt manifold
  (:func:`tm.projection`'s default), extrapolation included;
- ``geodesic``: the geodesics (10 waypoints) from each projected pose to the next (Fig. 27's
  motion through the poses); ``time_s`` per geodesic; stable/unstable count *waypoints*, and
  ``paths_stable`` the geodesics whose every waypoint is stable.

Stability: the CoM's ground projection inside the left sole's support polygon by 5 mm
(:func:`torchmanifold.robots.nao.static_stability`).

    python -m torchmanifold.experiments.table2 [--quick] [--trials N] [--train-points N]
        [--out DIR]

Writes results/table2.json (rows: case, trials, time_s, rmse, stable, unstable, ... and
settings, including the cross-validated d and K) and table2_poses.png (random poses and their
projections as stick figures, Fig. 26).
"""
from __future__ import annotations

import argparse
import math

import torch

from ..manifold.dimension import select_dimension
from ..manifold.fit import fit_manifold, prepare_graph
from ..planning.api import geodesic
from ..planning.projection import projection
from ..skills.nao import STABILITY_MARGIN, NaoBalance
from ._common import Timer, report, results_dir, setup_threads

NAME = "table2"
TRIALS, QUICK_TRIALS = 50, 6
TRAIN_POINTS = 500
KERNEL_GRID = (10, 20, 40)
WAYPOINTS = 10
SUPPORT_BOUND = 1.0          # training-state spacings (see the module docstring)
PROJECTION_POINTS = 16       # waypoints of the projection's path: where the bound cuts it
COLUMNS = ["case", "trials", "time_s", "rmse", "stable", "unstable"]


def choose_model_size(data, kernel_grid=KERNEL_GRID, seed: int = 0, log=print) -> dict:
    """Cross-validated d and K: the elbow d (§III-D) for each K in the grid, d the one most K
    agree on, and K the one with the least held-out error at that d.

    Returns:
        {"d", "num_kernels", "grid": [{K, d, heldout_error, errors: {d: error}}, ...]}."""
    q, graph = prepare_graph(data)
    grid = []
    for k in kernel_grid:
        if k > len(q):
            continue
        choice = select_dimension(q, graph, num_kernels=k, dims=range(1, 7), seed=seed)
        err = choice.errors[choice.dims.index(choice.d)]
        grid.append({"K": k, "d": choice.d, "heldout_error": err,
                     "errors": dict(zip(choice.dims, choice.errors))})
        log(f"CV K={k}: d={choice.d}, held-out error {err:.2e}  "
            f"({', '.join(f'd={d}: {e:.1e}' for d, e in zip(choice.dims, choice.errors))})")
    # d: the elbow most K agree on (the smaller on a tie); K: the least held-out error at that d
    votes = [r["d"] for r in grid]
    d = min(set(votes), key=lambda v: (-votes.count(v), v))
    best = min(grid, key=lambda r: r["errors"][d])
    return {"d": d, "num_kernels": best["K"], "grid": grid}


def random_poses(robot, n: int, generator: torch.Generator) -> torch.Tensor:
    """(n, J) uniform within the joint limits."""
    lo, hi = robot.lower.double(), robot.upper.double()
    return lo + torch.rand(n, robot.dof, generator=generator, dtype=torch.float64) * (hi - lo)


def _counts(stable: torch.Tensor) -> dict:
    return {"stable": int(stable.sum()), "unstable": int((~stable).sum())}


def _scored(skill, q: torch.Tensor, gen: torch.Generator) -> dict:
    """RMSE (rad) of poses q (B, J) against the oracle's poses for their own swing-foot
    positions (mean, median, max over the ones the oracle solves), and their stability counts."""
    ref = skill.solve(skill.task(q).detach(), generator=gen, warn_ties=False, discard=False)
    err = (q[ref.ok] - ref.q[ref.ok]).pow(2).mean(-1).sqrt()
    stats = {k: (float(getattr(err, k)()) if len(err) else math.nan)
             for k in ("mean", "median", "max")}
    return {"rmse": stats["mean"], "rmse_median": stats["median"], "rmse_max": stats["max"],
            **_counts(skill.stable(q)), "oracle_solved": int(ref.ok.sum())}


def run(trials: int, train_points: int, kernel_grid=KERNEL_GRID, seed: int = 0, log=print):
    """The rows of Table II and what the figure needs."""
    skill = NaoBalance()
    robot = skill.robot
    data = skill.dataset(train_points, seed=seed, progress=False)
    size = choose_model_size(data, kernel_grid, seed, log)
    with Timer() as fit_t:
        model = fit_manifold(data, d=size["d"], num_kernels=size["num_kernels"], seed=seed)
    gen = torch.Generator().manual_seed(20_000 + seed)
    settings = {"train_points": len(data), "d": size["d"], "num_kernels": size["num_kernels"],
                "cv": size["grid"], "stability_margin": STABILITY_MARGIN, "seed": seed,
                "waypoints": WAYPOINTS, "data_success_rate": data.meta.get("success_rate"),
                "fit_time_s": fit_t.seconds}
    rows = []
    # the oracle on random targets of Eq. 24, nothing discarded: † count the converged ones
    targets = skill.sample(trials, gen)
    with Timer() as ot:
        sol = skill.solve(targets, generator=gen, warn_ties=False, discard=False)
    ok = sol.ok
    rows.append({"case": "oracle", "trials": trials, "time_s": ot.seconds / trials, "rmse": None,
                 **_counts(skill.stable(sol.q[ok])), "not_converged": int((~ok).sum())})
    # random poses within the joint limits
    q_rand = random_poses(robot, trials, gen)
    rows.append({"case": "random", "trials": trials, "time_s": None, "rmse": None,
                 **_counts(skill.stable(q_rand))})
    # their projections onto the learnt manifold within the data's support, scored against
    # the oracle at their task point; then the unbounded closest points
    with Timer() as pt:
        proj = projection(model, q_rand, num_points=PROJECTION_POINTS, bound=SUPPORT_BOUND)
    q_proj = proj.q
    rows.append({"case": "projection", "trials": trials, "time_s": pt.seconds / trials,
                 **_scored(skill, q_proj, gen), "converged": int(proj.converged.sum()),
                 "bounded": int(proj.bounded.sum()), "bound": SUPPORT_BOUND})
    with Timer() as ut:
        free = projection(model, q_rand)
    rows.append({"case": "projection_unbounded", "trials": trials, "time_s": ut.seconds / trials,
                 **_scored(skill, free.q, gen), "converged": int(free.converged.sum()),
                 "extrapolation": int(free.extrapolation.sum())})
    # geodesics through the projected poses, each to the next
    nxt = torch.roll(q_proj, -1, 0)
    with Timer() as gt:
        geo = geodesic(model, q_proj, nxt, num_points=WAYPOINTS)
    way = geo.path.reshape(-1, robot.dof)
    stable_way = skill.stable(way).reshape(trials, WAYPOINTS)
    rows.append({"case": "geodesic", "trials": trials, "time_s": gt.seconds / trials, "rmse": None,
                 **_counts(stable_way), "unit": "waypoint",
                 "paths_stable": int(stable_way.all(1).sum()),
                 "converged": int(geo.converged.sum())})
    for r in rows:
        r["settings"] = settings
    return rows, {"skill": skill, "random": q_rand, "projection": q_proj}


def figure(extra: dict, count: int = 5):
    from ..pipeline.nao_viz import skeleton_figure

    n = min(count, len(extra["random"]))
    poses = [torch.stack([extra["random"][i], extra["projection"][i]]) for i in range(n)]
    return skeleton_figure(extra["skill"].robot, poses, stance="l_sole",
                           labels=[f"trial {i}: random (grey) → projected (black)" for i in range(n)],
                           colors=[["0.7", "k"]] * n)


def verdict(rows: list[dict]) -> list[str]:
    by = {r["case"]: r for r in rows}
    p, g, r = by["projection"], by["geodesic"], by["random"]
    ps = p["stable"] / p["trials"]
    gs = g["stable"] / (g["stable"] + g["unstable"])
    lines = [f"projections (within {p['bound']:g} training-state spacing of the data) stable "
             f"{ps:.0%} (target >= 90%, paper 47/50), rmse {p['rmse']:.4f} rad "
             f"(median {p['rmse_median']:.4f}; target <= 0.01, paper 0.01); {p['bounded']} of "
             f"{p['trials']} held at the data's support"]
    if "projection_unbounded" in by:
        u = by["projection_unbounded"]
        lines.append(f"unbounded closest points: rmse {u['rmse']:.4f} rad (median "
                     f"{u['rmse_median']:.4f}), stable {u['stable']}/{u['trials']}; "
                     f"{u['extrapolation']} lie beyond 2 ℓ of the data")
    return lines + [
        f"geodesic waypoints stable {gs:.0%} (target >= 84%, paper 42/50)",
        f"random poses unstable {r['unstable']}/{r['trials']} (paper 50/50)"]


def main(quick: bool = False, trials: int | None = None, train_points: int = TRAIN_POINTS,
         seed: int = 0, out=None, figures: bool = True, log=print) -> list[dict]:
    setup_threads()
    trials = trials if trials is not None else (QUICK_TRIALS if quick else TRIALS)
    if not isinstance(trials, int) or trials < 2:
        raise ValueError(f"trials: expected an integer >= 2, got {trials!r}")
    if not isinstance(train_points, int) or train_points < 50:
        raise ValueError(f"train_points: expected an integer >= 50, got {train_points!r}")
    out = results_dir(out)
    rows, extra = run(trials, train_points, seed=seed, log=log)
    for r in rows:
        r["settings"] = {**r["settings"], "quick": quick}
    s = rows[0]["settings"]
    log(f"balance manifold: N={s['train_points']}, d={s['d']}, K={s['num_kernels']} (by CV)")
    report(NAME, rows, COLUMNS, out, {f"{NAME}_poses.png": figure(extra)} if figures else None,
           verdict(rows), log)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_TRIALS} trials")
    parser.add_argument("--trials", type=int, default=None, help=f"trials ({TRIALS})")
    parser.add_argument("--train-points", type=int, default=TRAIN_POINTS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="results directory (./results)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.trials, args.train_points, args.seed, args.out)

    run_guarded(parser.prog, work, {"--out": args.out})
