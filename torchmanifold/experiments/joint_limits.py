"""Joint limits on the learnt manifold: a KUKA skill whose optimum saturates a limit.

Skill ``kuka_min_norm_wide``: the shipped KUKA LWR, minimum joint norm J(q) = ||q||², flange
positions uniform in the box x ∈ [0.25, 0.6], y ∈ [−0.3, 0.3], z ∈ [0.2, 0.8] m. Targets within
~0.5 m of the shoulder need the elbow bent past its +120° limit: there the oracle's optimum sits
on the limit and the set of optima runs along it (a kink). The reference skill
``kuka_min_norm_far`` is the same arm, cost and box without the targets within 0.55 m of the
shoulder: its optima stay off the limits.

Per skill (N training states, d = 3, K kernels) the model is fitted with the robot's limits;
each row reports:

- ``at_limit_fraction``: the share of training states at a limit (within 1e-6 rad);
- projection of ``states`` training states plus N(0, noise²) joint noise (as
  :mod:`.projection_accuracy`): ``proj_outside`` projected states outside the limits,
  ``proj_at_limit`` flagged at a limit, ``idempotence`` the largest move when the projections
  are projected again (rad; ``idempotence_converged`` over those that converged both times),
  ``rmse_vs_oracle`` against the oracle's optimum for each
  projection's task point (scored: oracle solved, not extrapolation, task point inside the
  data's task box);
- geodesics between ``queries`` pairs of training states (T = 20, both initialisations):
  waypoints outside the limits, paths flagged at a limit, waypoint RMSE against the oracle;
- obstacle paths (points mode: the geodesic's middle waypoint as an obstacle point; fk mode: a
  task-space sphere at its task point): waypoints outside the limits;
- the default fit (``faces="auto"``: a piece of the field for the elbow's face,
  :mod:`torchmanifold.manifold.pieces`), one smooth field across the kink (``faces=False``), and
  the same model *without* limits (``bounded`` False).


    python -m torchmanifold.experiments.joint_limits [--quick]

Writes results/joint_limits.json (one row per skill and model).
"""
from __future__ import annotations

import argparse
import dataclasses

import torch

from ..skills.config import build_targets
from ._common import Timer, report, results_dir, setup_threads

NAME = "joint_limits"
BOX = ((0.25, -0.3, 0.2), (0.6, 0.3, 0.8))
SHOULDER = (0.0, 0.0, 0.3105)
FAR = 0.55


def box_sampler(min_reach: float = 0.0):
    """Uniform targets in :data:`BOX`, at least ``min_reach`` from the shoulder: a sampler
    (n, generator) -> (n, 3) (the skill configs' ``box`` targets)."""
    spec = {"type": "box", "low": list(BOX[0]), "high": list(BOX[1]), "centre": list(SHOULDER)}
    if min_reach > 0:
        spec["min_distance"] = min_reach
    return build_targets(spec, 3)[0]


def min_norm_skill(far: bool = False):
    """``kuka_min_norm_wide`` (far=False: its optimum saturates the elbow limit for ~16 % of the
    targets) or ``kuka_min_norm_far`` (far=True: off the limits)."""
    import torchmanifold as tm

    robot = tm.load_robot("kuka")
    return tm.Skill(robot, cost=lambda q: q.pow(2).sum(-1),
                    sampler=box_sampler(FAR if far else 0.0),
                    name="kuka_min_norm_far" if far else "kuka_min_norm_wide", version="1",
                    initial=torch.zeros(1, robot.dof, dtype=torch.float64))


def _outside(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """(..., D) -> (...,) bool: some coordinate lies outside [lower, upper] (strictly)."""
    return ((q < lower) | (q > upper)).any(-1)


def _oracle_rmse(skill, q: torch.Tensor, box, seed: int, extra_keep=None
                 ) -> tuple[float, int, float, float]:
    """RMSE (rad) of states against the oracle's optima at their task points, over the states
    the oracle solved whose task point lies inside ``box``; (rmse, scored, median and largest
    per-state RMSE)."""
    x = skill.task(q)
    sol = skill.solve_many(x, generator=torch.Generator().manual_seed(seed))
    inside = ((x >= box[0]) & (x <= box[1])).all(-1)
    keep = sol.ok & ~sol.tie & inside
    if extra_keep is not None:
        keep = keep & extra_keep
    if not bool(keep.any()):
        return float("nan"), 0, float("nan"), float("nan")
    err = (q - sol.q)[keep].pow(2).mean(-1).sqrt()
    return (float(err.pow(2).mean().sqrt()), int(keep.sum()), float(err.median()),
            float(err.max()))


def run_case(far: bool, train_points: int, states: int, queries: int, bounded: bool = True,
             d: int = 3, kernels: int = 20, noise: float = 0.1, seed: int = 0,
             oracle: bool = True, faces="auto") -> dict:
    """One skill and model: the row of the module docstring (``faces``: as
    :func:`~torchmanifold.fit_manifold`; False: one smooth field)."""
    import torchmanifold as tm
    from torchmanifold.manifold.limits import at_limit

    skill = min_norm_skill(far)
    robot = skill.robot
    lower, upper = robot.lower.double(), robot.upper.double()
    data = skill.dataset(train_points, seed=0, progress=False)
    at = at_limit(data.q, lower, upper)
    import warnings
    # without limits: the data's own limits (SkillData.lower/upper) must not reach the model
    fit_data = data if bounded else dataclasses.replace(data, lower=None, upper=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = tm.fit_manifold(fit_data, d=d, num_kernels=kernels, seed=0,
                                lower=lower if bounded else None,
                                upper=upper if bounded else None, faces=faces)
    box = (data.x.min(0).values, data.x.max(0).values)
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, len(data), (states,), generator=g)
    q = data.q[idx] + noise * torch.randn(states, data.q.shape[1], generator=g, dtype=torch.float64)
    with Timer() as timer:
        proj = tm.projection(model, q)
    again = tm.projection(model, proj.q)
    label = ("piecewise" if model.piecewise else "one field") if bounded else "one, no limits"
    row = {"skill": skill.name, "model": label, "faces": len(model.meta.get("pieces", [1])) - 1,
           "bounded": bounded, "train_points": train_points, "d": d,
           "kernels": kernels, "at_limit_states": int(at.any(-1).sum()),
           "at_limit_fraction": float(at.any(-1).double().mean()),
           "at_limit_joints": at.sum(0).tolist(),
           "states": states, "noise": noise,
           "proj_outside": int(_outside(proj.q, lower, upper).sum()),
           "proj_max_violation": float(tm.manifold.limits.limit_violation(proj.q, lower, upper).max()),
           "proj_at_limit": int(proj.at_limit.sum()) if proj.at_limit is not None else 0,
           "proj_converged": float(proj.converged.double().mean()),
           "idempotence": float((again.q - proj.q).abs().max()),
           # over the projections that converged, both times (the others are flagged)
           "idempotence_converged": float((again.q - proj.q)[proj.converged & again.converged]
                                          .abs().max()),
           "proj_time_s": timer.seconds}
    if oracle:
        (row["rmse_vs_oracle"], row["scored"], row["median_error"],
         row["max_error"]) = _oracle_rmse(skill, proj.q, box, seed + 1, ~proj.extrapolation)
    # geodesics between training states, both initialisations
    pairs = torch.randperm(len(data), generator=g)[:2 * queries]
    start, goal = data.q[pairs[:queries]], data.q[pairs[queries:]]
    for init in ("algorithm1", "straight"):
        res = tm.geodesic(model, start, goal, num_points=20, init=init)
        key = "geo" if init == "algorithm1" else "geo_straight"
        row[f"{key}_outside"] = int(_outside(res.path, lower, upper).sum())
        row[f"{key}_init_outside"] = int(_outside(res.initial, lower, upper).sum())
        row[f"{key}_at_limit"] = int(res.at_limit.sum())
        row[f"{key}_converged"] = float(res.converged.double().mean())
        if oracle and init == "algorithm1":
            row["geo_rmse_vs_oracle"] = _oracle_rmse(skill, res.path[:, 1:-1].reshape(-1, 7),
                                                     box, seed + 2)[0]
    # obstacle paths: points mode (the middle waypoint as an obstacle point) and fk mode
    res = tm.geodesic(model, start, goal, num_points=20)
    mid = res.path[:, 10]
    pts = mid[:, None] + 1e-3 * torch.randn(queries, 4, 7, generator=g, dtype=torch.float64)
    obs = tm.geodesic(model, start, goal, num_points=20, obstacles=pts)
    row["obs_points_outside"] = int(_outside(obs.path, lower, upper).sum())
    row["obs_points_paths_outside"] = int(_outside(obs.path, lower, upper).any(-1).sum())
    row["obs_points_at_limit"] = int(obs.at_limit.sum())
    from torchmanifold.planning.obstacles import Sphere
    sphere = Sphere(skill.task(mid), 0.03)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fk = tm.geodesic(model, start, goal, num_points=20,
                         obstacles=tm.Obstacles(shapes=[sphere], task=skill))
    row["obs_fk_outside"] = int(_outside(fk.path, lower, upper).sum())
    row["obs_fk_paths_outside"] = int(_outside(fk.path, lower, upper).any(-1).sum())
    row["obs_fk_clear"] = float(fk.clear.double().mean())
    row["queries"] = queries
    return row


COLUMNS = ["skill", "model", "faces", "train_points", "at_limit_fraction", "proj_outside",
           "proj_max_violation", "proj_at_limit", "idempotence", "idempotence_converged",
           "rmse_vs_oracle",
           "median_error", "max_error", "scored",
           "geo_outside", "geo_straight_outside", "geo_at_limit", "geo_rmse_vs_oracle",
           "obs_points_outside", "obs_fk_outside"]


def main(quick: bool = False, out=None, log=print) -> list[dict]:
    setup_threads()
    n, states, queries = (150, 40, 10) if quick else (300, 100, 50)
    rows = [run_case(False, n, states, queries, bounded=True),
            run_case(False, n, states, queries, bounded=True, faces=False),
            run_case(False, n, states, queries, bounded=False),
            run_case(True, n, states, queries, bounded=True)]
    wide, one, far = rows[0], rows[1], rows[3]
    ratio = wide["rmse_vs_oracle"] / far["rmse_vs_oracle"]
    median_ratio = wide["median_error"] / far["median_error"]
    for r in rows:
        r["quick"] = quick
        r["rmse_ratio_to_far"] = r["rmse_vs_oracle"] / far["rmse_vs_oracle"]
    verdict = [f"at-limit fraction of the training data: {wide['at_limit_fraction']:.3f}",
               f"with limits: {wide['proj_outside']} projections, {wide['geo_outside']} + "
               f"{wide['geo_straight_outside']} geodesic waypoints, {wide['obs_points_outside']} + "
               f"{wide['obs_fk_outside']} obstacle-path waypoints outside the limits; "
               f"idempotence {wide['idempotence']:.2e} rad ({wide['idempotence_converged']:.2e} "
               f"over the projections that converged)",
               f"projection RMSE vs oracle: {wide['rmse_vs_oracle']:.4g} (limits active) / "
               f"{far['rmse_vs_oracle']:.4g} (off the limits) = {ratio:.2f}; median "
               f"{wide['median_error']:.3g} / {far['median_error']:.3g} = {median_ratio:.2f}",
               f"one smooth field (faces=False): projection RMSE vs oracle "
               f"{one['rmse_vs_oracle']:.4g} = {one['rmse_ratio_to_far']:.2f} x off the limits; "
               f"median {one['median_error']:.3g}; {one['proj_outside']} outside the limits; "
               f"idempotence {one['idempotence']:.2e} rad; projection {wide['proj_time_s']:.1f} s "
               f"(default, {wide['faces']} face piece) vs {one['proj_time_s']:.1f} s (one field) "
               f"for {wide['states']} states"]
    report(NAME, rows, COLUMNS, results_dir(out), verdict=verdict, log=log)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="150 training states, 40 states")
    parser.add_argument("--out", default=None, help="results directory (./results)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, out=args.out)

    run_guarded(parser.prog, work, {"--out": args.out})
