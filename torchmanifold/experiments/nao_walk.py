"""NAO walking (§VII-A, B; Figs. 19–24): novel steps as geodesics on learnt step manifolds.

Per swing leg (``left``: nao_walk_left, the left foot swings over the right stance foot;
``right``: the mirror), the oracle solves ``train_steps`` random steps (10 swing + 10 weight-shift
poses each, :mod:`torchmanifold.skills.nao`) and one manifold is learnt per phase (the paper's
d = 4, K = 20; the cross-validated d is printed too). Then ``steps`` new random steps (start,
goal, apex) are

- **solved by the oracle** (the ground truth, all 20 poses per step), and
- **generated on the manifolds**: the swing foot's start, apex (over the step's midpoint at the
  apex height) and goal are mapped onto the swing manifold by manifold IK (Gauss–Newton on the
  task error over tangent moves, :func:`~torchmanifold.planning.ik.manifold_ik`), the swing
  is the geodesic start → apex → goal (two geodesics of 6 waypoints), resampled to 10 waypoints
  evenly spaced in joint-space arc length; the weight shift is the geodesic (10 waypoints)
  between the shift manifold's poses at the shift's two ends.

The generated 20 poses of a step are compared index-wise with the oracle's: ``rmse`` is the
per-step root mean square joint error (rad) averaged over steps. ``time_s`` and
``oracle_time_s`` are per step, both batched over all test steps. ``stable_fraction``: share of
the generated poses that are statically stable with a 5 mm margin (swing: CoM over the stance
sole, weight shift: over the hull of both soles; :mod:`torchmanifold.robots.nao`).

**Blocked steps** (Figs. 22–24): a ball of radius 1.5 cm lies on the floor under the middle of
each step (centre at the step's midpoint, one radius up); on a short step, where the fixed start
or goal foot would lie within the margin of such a ball (no path could then keep it), the ball is
the largest that leaves them 5 mm (plus the smoothing's buffer) clear (:func:`ball_radii`;
``smaller_balls`` counts them; no ball on a step shorter than 1.05 cm). A step is blocked when a
waypoint of its generated swing brings the swing foot's midpoint (the sole origin, as the paper
plots it) within the 5 mm margin of the ball; its swing is then bent by Algorithm 2 in fk mode
(signed distance of the swing foot to the ball through FK), on the swing manifold.
``obstacle_cleared_fraction``: share of blocked steps that the solver reports clear (``clear``:
the swing foot keeps 5 mm from the ball on the whole continuous path, its fixed ends included;
``obstacle_min_clearance`` is over the interior waypoints);
``obstacle_no_contact_fraction``: share whose joint-space polyline between the waypoints (6
points a segment) never enters the ball. The foot goes over the ball or round it, whichever the
manifold's tangent space makes shorter (``obstacle_apex_after``, ``obstacle_lateral_m``).

    python -m torchmanifold.experiments.nao_walk [--quick] [--legs left right] [--steps N]
        [--train-steps N] [--d 4] [--kernels 20] [--out DIR]

Writes results/nao_walk.json (rows: leg, rmse, time_s, oracle_time_s, stable_fraction,
obstacle_cleared_fraction, and rmse_swing, rmse_shift, speedup, blocked, oracle_stable_fraction,
cv_d_swing, cv_d_shift (the cross-validated d, skipped with --quick), ... and settings) and nao_walk_<leg>.png (swing paths with and without the ball),
nao_walk_<leg>_step.png (stick figures of a generated step).
"""
from __future__ import annotations

import argparse
import math

import torch

from ..manifold.dimension import select_dimension
from ..manifold.fit import fit_manifold, prepare_graph
from ..planning.api import geodesic
from ..planning.ik import manifold_ik
from ..planning.obstacles import Obstacles, ObstacleSettings, Sphere
from ..planning.trajectory import resample_path
from ..robots.nao import stability_margin
from ..skills.nao import STABILITY_MARGIN, NaoWalk
from ..skills.nao_steps import POINTS_PER_PHASE, StepPlan, step_plans
from ._common import Timer, report, results_dir, setup_threads

NAME = "nao_walk"
LEGS = {"left": "l_sole", "right": "r_sole"}
TRAIN_STEPS, STEPS, QUICK_STEPS = 25, 50, 6
D, KERNELS = 4, 20
BALL_RADIUS = 0.015
CLEARANCE = 0.005
COLUMNS = ["leg", "rmse", "time_s", "oracle_time_s", "speedup", "stable_fraction", "blocked",
           "obstacle_cleared_fraction"]


def apex_targets(plan: StepPlan) -> torch.Tensor:
    """(S, 3) the swing foot over the step's midpoint at the apex height."""
    mid = 0.5 * (plan.start + plan.goal)
    mid[:, 2] = plan.apex
    return mid


def generate_steps(swing_model, shift_model, skill: NaoWalk, plan: StepPlan) -> dict:
    """Steps generated on the learnt manifolds (no oracle).

    Args:
        swing_model, shift_model: the phases' TangentSpaceModels; skill: the leg's swing skill;
            plan: S steps.

    Returns:
        dict with ``swing`` (S, 10, D), ``shift`` (S, 10, D) and ``ik_residual`` (S,) the largest
        task error of the manifold-IK endpoints (m).
    """
    s = len(plan)
    t = POINTS_PER_PHASE
    shift_skill = skill.phase_skill("shift")
    ik = manifold_ik(swing_model, skill.task, torch.cat([plan.start, apex_targets(plan), plan.goal]))
    qs, qa, qg = ik.q.reshape(3, s, -1)
    half = t // 2 + 1
    first = geodesic(swing_model, qs, qa, num_points=half)
    second = geodesic(swing_model, qa, qg, num_points=t + 2 - half)
    swing = resample_path(torch.cat([first.path, second.path[:, 1:]], 1), t)
    # the shift's IK targets (foot xyz, pelvis xy) are 5 numbers on a 3-D family: a least-squares
    # fit that stops at 0.1 mm
    ends = manifold_ik(shift_model, shift_skill.task,
                       torch.cat([plan.shift[:, 0], plan.shift[:, -1]]), tol=1e-4, max_iter=20)
    h0, h1 = ends.q.reshape(2, s, -1)
    shift = geodesic(shift_model, h0, h1, num_points=t).path
    resid = torch.maximum(ik.residual.reshape(3, s).amax(0), ends.residual.reshape(2, s).amax(0))
    return {"swing": swing, "shift": shift, "ik_residual": resid}


def ball_radii(plan: StepPlan, feet: torch.Tensor | None = None, radius: float = BALL_RADIUS,
               margin: float = CLEARANCE, buffer: float = ObstacleSettings.smooth_buffer
               ) -> torch.Tensor:
    """(S,) the ball of each step: ``radius``, or smaller where the step's fixed start or goal
    foot would lie within (1 + buffer) × ``margin`` of it (0: no ball leaves them that much).

    A ball resting on the floor (centre at height r over the step's midpoint) keeps a foot at
    height z and horizontal distance h from that midpoint m' = (1 + buffer) margin clear when
    √(h² + (r − z)²) − r >= m', i.e. r <= (h² + z² − m'²) / (2 (m' + z)). No path keeps the
    margin from a ball closer to its fixed ends; the buffer is the detour smoothing's, so its
    penalty can be met at the ends too.

    Args:
        plan: S steps (the balls lie under their midpoints); feet: (S, 2, 3) the swing foot at
            each swing's fixed start and goal (default: the plan's start and goal).
    """
    need = (1.0 + buffer) * margin
    mid = 0.5 * (plan.start + plan.goal)
    feet = torch.stack([plan.start, plan.goal], 1) if feet is None else feet
    fit = []
    for foot in feet.unbind(1):
        h2 = (foot[:, :2] - mid[:, :2]).pow(2).sum(-1)
        z = foot[:, 2]
        fit.append((h2 + z * z - need * need) / (2.0 * (need + z)))
    return torch.minimum(*fit).clamp(0.0, radius)


def ball_centres(plan: StepPlan, radius: float | torch.Tensor = BALL_RADIUS) -> torch.Tensor:
    """(S, 3) a ball resting on the floor under the middle of each step (radius: a number or
    (S,))."""
    c = 0.5 * (plan.start + plan.goal)
    c[:, 2] = radius
    return c


def avoid_ball(swing_model, skill: NaoWalk, swing: torch.Tensor, centres: torch.Tensor,
               radius: float | torch.Tensor = BALL_RADIUS, margin: float = CLEARANCE):
    """Bend generated swings around balls with Algorithm 2 (fk mode) on the swing manifold.

    Args:
        swing: (S, T, D) generated swings; centres: (S, 3) ball centres; radius: a number or
            (S,).

    Returns:
        ((S, T, D) bent swings, (S,) bool the solver's ``clear``: the foot keeps ``margin`` from
        the ball on the whole continuous path).
    """
    ball = Obstacles(shapes=[Sphere(centres, radius)], mode="fk", task=skill.task,
                     clearance=margin, settings=ObstacleSettings(max_iter=300))
    # the generated swings are the paths bent (max_iter=0: taken as they are)
    res = geodesic(swing_model, swing[:, 0], swing[:, -1], initial=swing, max_iter=0,
                   obstacles=ball)
    return res.path, res.clear


def clearance(skill: NaoWalk, path: torch.Tensor, centres: torch.Tensor,
              radius: float | torch.Tensor = BALL_RADIUS) -> torch.Tensor:
    """(S,) the smallest distance of the swing foot to the ball surface over the waypoints
    (radius: a number or (S,))."""
    s, t, dim = path.shape
    with torch.no_grad():
        x = skill.task(path.reshape(-1, dim)).reshape(s, t, 3)
    r = torch.as_tensor(radius, dtype=x.dtype).reshape(-1, 1)
    return ((x - centres[:, None]).norm(dim=-1) - r).amin(-1)


def stable_poses(skill: NaoWalk, swing: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """(S, 20) bool: each pose of the steps statically stable (5 mm margin)."""
    s, t, dim = swing.shape
    robot, stance = skill.robot, skill.stance
    with torch.no_grad():
        a = stability_margin(robot, swing.reshape(-1, dim), stance) >= STABILITY_MARGIN
        b = stability_margin(robot, shift.reshape(-1, dim), stance, True) >= STABILITY_MARGIN
    return torch.cat([a.reshape(s, t), b.reshape(s, t)], 1)


def _rmse(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a - b).pow(2).mean((1, 2)).sqrt()


def _obstacle_stats(blocked, cleared, after, dense, x_gen, x_bent, bent_stable) -> dict:
    """The blocked steps' obstacle measures (NaN when no step is blocked)."""
    keys = ("obstacle_cleared_fraction", "obstacle_min_clearance", "obstacle_no_contact_fraction",
            "obstacle_lateral_m", "obstacle_apex_before", "obstacle_apex_after",
            "obstacle_stable_fraction")
    if not bool(blocked.any()):
        return dict.fromkeys(keys, math.nan)
    gen, bent = x_gen[blocked], x_bent[blocked]
    values = (cleared[blocked].double().mean(), after[blocked].min(),
              (dense[blocked] >= 0).double().mean(),
              (bent[..., 1] - gen[..., 1]).abs().amax(-1).mean(), gen[..., 2].amax(-1).mean(),
              bent[..., 2].amax(-1).mean(), bent_stable.double().mean())
    return {k: float(v) for k, v in zip(keys, values)}


def run_leg(leg: str, steps: int, train_steps: int, d: int, kernels: int, seed: int = 0,
            log=print, cv: bool = True) -> tuple[dict, dict]:
    """One row of the table and what its figures need (``cv``: also cross-validate d)."""
    skill = NaoWalk(LEGS[leg])
    shift_skill = skill.phase_skill("shift")
    _, swing_data, shift_data = skill.steps(train_steps, seed=seed)
    cv_d = {"swing": None, "shift": None}
    for phase, data in (("swing", swing_data), ("shift", shift_data)) if cv else ():
        q, graph = prepare_graph(data)
        cv_d[phase] = select_dimension(q, graph, num_kernels=kernels, dims=range(1, 6),
                                       seed=seed).d
    with Timer() as fit_t:
        swing_model = fit_manifold(swing_data, d=d, num_kernels=kernels, seed=seed)
        shift_model = fit_manifold(shift_data, d=d, num_kernels=kernels, seed=seed)
    gen = torch.Generator().manual_seed(10_000 + seed)
    plan = step_plans(steps, LEGS[leg], gen, skill.robot)
    with Timer() as oracle_t:
        osw = skill.solve(plan.swing.reshape(-1, 3), generator=gen, warn_ties=False)
        osh = shift_skill.solve(plan.shift.reshape(-1, 5), generator=gen, warn_ties=False)
    t = POINTS_PER_PHASE
    solved = osw.ok.reshape(steps, t).all(1) & osh.ok.reshape(steps, t).all(1)
    with Timer() as gen_t:
        out = generate_steps(swing_model, shift_model, skill, plan)
    idx = solved.nonzero().squeeze(-1)
    ref_sw, ref_sh = osw.q.reshape(steps, t, -1)[idx], osh.q.reshape(steps, t, -1)[idx]
    sw, sh = out["swing"][idx], out["shift"][idx]
    err = _rmse(torch.cat([sw, sh], 1), torch.cat([ref_sw, ref_sh], 1))
    stable = stable_poses(skill, out["swing"], out["shift"])
    oracle_stable = stable_poses(skill, ref_sw, ref_sh)
    with torch.no_grad():                # the swings' fixed ends (manifold IK of start and goal)
        feet = skill.task(out["swing"][:, [0, -1]].reshape(-1, skill.dim)).reshape(steps, 2, 3)
    radii = ball_radii(plan, feet)
    centres = ball_centres(plan, radii)
    before = clearance(skill, out["swing"], centres, radii)
    blocked = (before < CLEARANCE) & (radii > 0)
    bent, cleared = out["swing"].clone(), torch.zeros(steps, dtype=torch.bool)
    bent_time = 0.0
    if bool(blocked.any()):
        with Timer() as bt:
            path, clear = avoid_ball(swing_model, skill, out["swing"][blocked], centres[blocked],
                                     radii[blocked])
        bent_time = bt.seconds / int(blocked.sum())
        bent[blocked], cleared[blocked] = path, clear
    after = clearance(skill, bent[:, 1:-1], centres, radii)    # the interior: the ends are fixed
    # between waypoints too: the joint-space polyline, 6 points per segment, never enters the ball
    dense = clearance(skill, resample_path(bent, 6 * (t - 1) + 1), centres, radii)
    bent_stable = stable_poses(skill, bent[blocked], out["shift"][blocked])[:, :t]
    with torch.no_grad():
        x_bent = skill.task(bent.reshape(-1, skill.dim)).reshape(steps, t, 3)
        x_gen = skill.task(out["swing"].reshape(-1, skill.dim)).reshape(steps, t, 3)
    row = {
        "leg": leg, "skill": skill.name,
        "rmse": float(err.mean()), "rmse_std": float(err.std()) if len(err) > 1 else 0.0,
        "rmse_swing": float(_rmse(sw, ref_sw).mean()), "rmse_shift": float(_rmse(sh, ref_sh).mean()),
        "time_s": gen_t.seconds / steps, "oracle_time_s": oracle_t.seconds / steps,
        "speedup": oracle_t.seconds / gen_t.seconds,
        "stable_fraction": float(stable.double().mean()),
        "oracle_stable_fraction": float(oracle_stable.double().mean()),
        "blocked": int(blocked.sum()), "smaller_balls": int((radii < BALL_RADIUS).sum()),
        **_obstacle_stats(blocked, cleared, after, dense, x_gen, x_bent, bent_stable),
        "obstacle_time_s": bent_time,
        "steps": steps, "solved_steps": int(solved.sum()),
        "ik_residual_max": float(out["ik_residual"].max()),
        "cv_d_swing": cv_d["swing"], "cv_d_shift": cv_d["shift"],
        "fit_time_s": fit_t.seconds,
        "settings": {"train_steps": train_steps, "train_points_per_phase": len(swing_data),
                     "d": d, "kernels": kernels, "seed": seed, "ball_radius": BALL_RADIUS,
                     "clearance": CLEARANCE, "stability_margin": STABILITY_MARGIN},
    }
    extra = {"skill": skill, "x_gen": x_gen, "x_bent": x_bent, "blocked": blocked,
             "centres": centres, "radii": radii, "swing": out["swing"], "shift": out["shift"]}
    log(f"{leg}: rmse {row['rmse']:.4f} rad, {row['speedup']:.1f}x faster than the oracle, "
        f"{row['stable_fraction']:.1%} stable, {row['blocked']} blocked steps, "
        f"{row['obstacle_cleared_fraction']:.1%} cleared; CV d: swing {cv_d['swing']}, "
        f"shift {cv_d['shift']}")
    return row, extra


def figures(leg: str, extra: dict) -> dict:
    from ..pipeline.nao_viz import skeleton_figure, swing_paths_figure

    blocked = extra["blocked"].clone()
    blocked[blocked.cumsum(0) > 6] = False              # six steps keep the figure readable
    figs = {f"{NAME}_{leg}.png": swing_paths_figure(
        extra["x_gen"][blocked] if bool(blocked.any()) else extra["x_gen"],
        constrained=extra["x_bent"][blocked] if bool(blocked.any()) else None,
        balls=((extra["centres"][blocked], extra["radii"][blocked]) if bool(blocked.any())
               else None),
        title=f"NAO {leg} swing foot: generated (red dashed), bent around the ball (blue)")}
    step = torch.cat([extra["swing"][0], extra["shift"][0]])
    figs[f"{NAME}_{leg}_step.png"] = skeleton_figure(
        extra["skill"].robot, [step[::3]], stance=extra["skill"].stance,
        labels=[f"generated {leg} step (every third pose)"])
    return figs


def verdict(rows: list[dict]) -> list[str]:
    lines = []
    for r in rows:
        lines.append(f"{r['leg']}: rmse {r['rmse']:.3f} (target <= 0.1), {r['speedup']:.0f}x "
                     f"faster (target >= 20x), stable {r['stable_fraction']:.1%} (target >= 95%), "
                     f"ball cleared {r['obstacle_cleared_fraction']:.1%} of {r['blocked']} "
                     f"blocked steps (target >= 95%)")
    return lines


def main(quick: bool = False, legs=None, steps: int | None = None, train_steps: int = TRAIN_STEPS,
         d: int = D, kernels: int = KERNELS, seed: int = 0, out=None, figures_on: bool = True,
         log=print) -> list[dict]:
    setup_threads()
    legs = list(legs or LEGS)
    for leg in legs:
        if leg not in LEGS:
            raise ValueError(f"legs: expected names from {sorted(LEGS)}, got {leg!r}")
    steps = steps if steps is not None else (QUICK_STEPS if quick else STEPS)
    if not isinstance(steps, int) or steps < 2:
        raise ValueError(f"steps: expected an integer >= 2, got {steps!r}")
    out = results_dir(out)
    rows, figs = [], {}
    for leg in legs:
        row, extra = run_leg(leg, steps, train_steps, d, kernels, seed, log, cv=not quick)
        row["settings"]["quick"] = quick
        rows.append(row)
        if figures_on:
            figs.update(figures(leg, extra))
    report(NAME, rows, COLUMNS, out, figs, verdict(rows), log)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_STEPS} test steps per leg")
    parser.add_argument("--legs", nargs="+", default=None, help=f"subset of {sorted(LEGS)}")
    parser.add_argument("--steps", type=int, default=None, help=f"test steps per leg ({STEPS})")
    parser.add_argument("--train-steps", type=int, default=TRAIN_STEPS)
    parser.add_argument("--d", type=int, default=D)
    parser.add_argument("--kernels", type=int, default=KERNELS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="results directory (./results)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.legs, args.steps, args.train_steps, args.d, args.kernels, args.seed,
             args.out)

    run_guarded(parser.prog, work, {"--out": args.out})
