"""Table I (§V-C, §VI-A2; Figs. 13 and 15): manifold control against the naive quintic planner.

Row groups (``--robots``): ``arm3`` is arm3_weighted, the paper's setting — §V-C "uses the
implementation presented in §V-B2", the weighted cost w = (4, 2, 1) over the upper half disc,
whose solution set "bends backwards towards the edges, much like a section cut of a bent tube";
``arm3_min_norm`` is the minimum-norm skill of §V-A over the grid box, run as well; ``kuka`` is
kuka_tray.

Protocol, per row group: ``trials`` random start/goal pairs — the oracle's solutions of random
task-space targets inside the training region (arm3_weighted: the upper half disc;
arm3_min_norm: the grid box x ∈ [0.1, 0.6], y ∈ [0.1, 0.7]; kuka_tray: the skill's workspace
box) — are each executed by

- ``manifold``: :class:`~torchmanifold.control.ManifoldController` — a geodesic on the learnt
  manifold (arm3: 100 training points, d = 2, K = 10; kuka: 500 points, K = 20, d = 3, the
  dimension of its solution set, and d = 4, the paper's setting), feedforward + split feedback,
  and after the perturbation projection, return and replanning;
- ``naive``: :class:`~torchmanifold.baselines.QuinticController` — quintic interpolation in joint
  space (Craig 1989), replanned from the perturbed state;

in a kinematic rollout (q̇ = u, dt = 2 ms, duration 1 s), unperturbed and with a perturbation at
t = 0.25 s: a jump of ``size`` rad in a random direction, the *same* offsets for every method
(drawn so that every method's planned state at t = 0.25 s plus the offset stays inside the joint
limits). Sizes: arm3 0.5 rad; kuka 0.8 rad, calibrated to the paper's account that the naive
planner "on average tilts the tray by 0.55 rad" (0.8 rad gives a mean largest tilt of 0.53 rad
for the naive planner; 0.5 rad gave 0.35).

Where the solution set is nearly flat between the pairs, as arm3_min_norm's is across its box,
the joint-space chord of the naive planner is as cheap as the geodesic (J along the geodesic
minus J along the chord: +0.02 % on average over 60 pairs; −5.4 % on arm3_weighted, −0.7 % on
kuka_tray), so there the unperturbed costs tie and only the perturbed ones separate.

**Cost per trajectory** = the time average of the true cost over the executed motion,
(1/T_end) ∫₀^T_end J(q(t)) dt (trapezoid rule over the dt grid), J the skill's cost
(arm3_min_norm: ||q||²; kuka_tray: J = J1 + J2, J1 = Σ q², J2 = pitch² + roll² of the flange,
each also averaged alone). Rows report its mean ± std over trials. ``max_tilt``: per trial the
largest angle of the flange's z axis from vertical over the motion (rad), averaged over trials
(``max_tilt_worst``: the largest over trials). Also, because J alone does not penalise leaving
the manifold (a state off it reaches a *different* task point, whose optimum may cost less),
``excess``: the time average of J(q) − J*(f(q)), the cost above the oracle's optimum for the
state's own task point, from ``excess_samples`` evenly spaced times of the first
``excess_trials`` trials (the oracle is the slow part; 0 on the true manifold).

    python -m torchmanifold.experiments.table1 [--quick] [--robots arm3 kuka] [--trials N]
        [--size RAD] [--out DIR]

Writes results/table1.json (rows: robot, skill, method, d, perturbed, cost_mean, cost_std,
excess_mean, excess_std; kuka also j1_mean, j1_std, j2_mean, j2_std, max_tilt; reached,
replans, ... and settings) and table1_arm3.png (Fig. 13), table1_kuka.png (Fig. 15).
"""
from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, replace

import torch

from ._common import Timer, report, results_dir, setup_threads
from .geodesic_accuracy import query_states

NAME = "table1"


@dataclass(frozen=True)
class RobotSetup:
    """How one robot's row group is made."""

    robot: str
    skill: str
    train_points: int
    dims: tuple[int, ...]
    kernels: int
    size: float


FULL = {
    "arm3": RobotSetup("arm3", "arm3_weighted", 100, (2,), 10, 0.5),
    "arm3_min_norm": RobotSetup("arm3", "arm3_min_norm", 100, (2,), 10, 0.5),
    "kuka": RobotSetup("kuka", "kuka_tray", 500, (3, 4), 20, 0.8),
}
TRIALS, QUICK_TRIALS = 100, 8
DURATION, DT, PERTURB_TIME = 1.0, 0.002, 0.25


# ---------------------------------------------------------------------------- scoring
def time_average(values: torch.Tensor, times: torch.Tensor) -> torch.Tensor:
    """(B, S) samples on the (S,) grid -> (B,) (1/T) ∫ v dt by the trapezoid rule."""
    return torch.trapezoid(values, times, dim=1) / (times[-1] - times[0])


def flange_tilt(robot, q: torch.Tensor) -> torch.Tensor:
    """Angle of the flange's z axis from the vertical. q: (N, D) -> (N,) rad."""
    r = robot.fk(q)[:, :3, :3]
    return torch.arccos(r[:, 2, 2].clamp(-1.0, 1.0))


def excess_cost(skill, states: torch.Tensor, times: torch.Tensor, samples: int,
                g: torch.Generator):
    """Time average of J(q) − J*(f(q)) from ``samples`` evenly spaced times (midpoints of
    equal intervals). states: (B, S, D) -> ((B,) excess, fraction of samples the oracle solved)."""
    b, s, dim = states.shape
    if samples <= 0:
        return torch.full((b,), math.nan, dtype=states.dtype), math.nan
    frac = (torch.arange(samples, dtype=torch.float64) + 0.5) / samples
    idx = (frac * (s - 1)).round().long()
    q = states[:, idx].reshape(-1, dim)
    sol = skill.solve_many(skill.task(q), generator=g)
    good = (sol.ok & ~sol.tie).reshape(b, samples)
    ex = (skill.cost(q) - sol.cost).reshape(b, samples)
    ex = torch.where(good, ex, torch.zeros_like(ex))
    out = ex.sum(1) / good.sum(1).clamp_min(1)
    out = torch.where(good.any(1), out, torch.full_like(out, math.nan))
    return out, float(good.double().mean())


def score(skill, res, excess_samples: int, g: torch.Generator, excess_trials: int = 25) -> dict:
    """Per-trial values of one rollout: dict of (B,) tensors (``excess`` for the first
    ``excess_trials`` trials only, NaN for the rest: the oracle is the slow part)."""
    b, s, dim = res.states.shape
    flat = res.states.reshape(-1, dim)
    out = {"cost": time_average(skill.cost(flat).reshape(b, s), res.times)}
    if skill.name == "kuka_tray":
        from ..skills.config import cost_terms
        j1, j2 = cost_terms(skill.spec["cost"], skill.robot)
        out["j1"] = time_average(j1(flat).reshape(b, s), res.times)
        out["j2"] = time_average(j2(flat).reshape(b, s), res.times)
        out["tilt"] = flange_tilt(skill.robot, flat).reshape(b, s).amax(1)
    ex, out["excess_solved"] = excess_cost(skill, res.states[:excess_trials], res.times,
                                           excess_samples, g)
    out["excess"] = torch.cat([ex, torch.full((b - len(ex),), math.nan, dtype=ex.dtype)])
    return out


def _mean_std(x: torch.Tensor) -> tuple[float, float]:
    x = x[torch.isfinite(x)]
    if x.numel() == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std()) if x.numel() > 1 else 0.0


# ---------------------------------------------------------------------------- one robot
def run_robot(setup: RobotSetup, trials: int, seed: int = 0, excess_samples: int = 4,
              log=print, dt: float = DT):
    """All rows of one robot, and the samples for its figure."""
    import torchmanifold as tm

    from ..baselines import QuinticController, QuinticSettings
    from ..control import ControllerSettings, ManifoldController, Perturbation, rollout
    from ..control.rollout import random_offsets

    skill = tm.load_skill(setup.skill)
    data = skill.dataset(setup.train_points, seed=0, progress=False)
    g = torch.Generator().manual_seed(seed)
    with Timer() as t_q:
        # random targets inside the training region (arm3: the grid's box), by the oracle
        start, goal, _, _ = query_states(skill, "interpolation", trials, g)
    log(f"{setup.robot}: {trials} start/goal pairs by the oracle in {t_q.seconds:.1f} s")
    csettings = ControllerSettings(duration=DURATION)
    qsettings = QuinticSettings(duration=DURATION)
    controllers = {}
    for d in setup.dims:
        model = tm.fit_manifold(data, d=d, num_kernels=setup.kernels, seed=0)
        controllers[("manifold", d)] = lambda model=model: ManifoldController(
            model, csettings, skill=skill)
    controllers[("naive", None)] = lambda: QuinticController(qsettings, dim=skill.dim)
    # the same offsets for every method: every method's planned state at t_p stays inside
    anchors = []
    for make in controllers.values():
        c = make()
        c.reset(start, goal)
        anchors.append(c.reference(PERTURB_TIME * DURATION)[0])
    offsets = random_offsets(setup.size, anchors, skill.robot.lower, skill.robot.upper,
                             torch.Generator().manual_seed(seed + 1))
    perturbation = Perturbation(size=setup.size, time=PERTURB_TIME, offsets=offsets)
    rows, sample = [], {"start": start, "goal": goal}
    for (method, d), make in controllers.items():
        for perturbed in (False, True):
            ctl = make()
            with Timer() as t_run:
                res = rollout(ctl, start, goal, perturbation=perturbation if perturbed else None,
                              dt=dt)
            per = score(skill, res, excess_samples, torch.Generator().manual_seed(seed + 2))
            row = {"robot": setup.robot, "skill": setup.skill, "method": method, "d": d,
                   "perturbed": perturbed, "trials": trials}
            row["cost_mean"], row["cost_std"] = _mean_std(per["cost"])
            if "j1" in per:
                row["j1_mean"], row["j1_std"] = _mean_std(per["j1"])
                row["j2_mean"], row["j2_std"] = _mean_std(per["j2"])
                row["max_tilt"], row["max_tilt_std"] = _mean_std(per["tilt"])
                row["max_tilt_worst"] = float(per["tilt"].max())
            row["excess_mean"], row["excess_std"] = _mean_std(per["excess"])
            row["excess_solved"] = per["excess_solved"]
            row["excess_trials"] = int(torch.isfinite(per["excess"]).sum())
            row["reached"] = float(res.reached.double().mean())
            row["final_error_max"] = float(res.final_error.max())
            row["replans_mean"] = float(ctl.replans.double().mean())
            if method == "manifold":
                row["projection_distance_mean"] = _mean_std(ctl.projection_distance)[0]
                row["plan_converged"] = float(ctl.plan_result.converged.double().mean())
                row["plan_extrapolation"] = float(ctl.plan_result.extrapolation.double().mean())
                if perturbed:
                    row["projection_converged"] = float(ctl.projection_converged.double().mean())
                    row["replan_converged"] = float(ctl.replan_converged.double().mean())
            row["time_s"] = t_run.seconds / trials
            row["settings"] = {"duration": DURATION, "dt": dt, "perturb_time": PERTURB_TIME,
                               "perturb_size": setup.size, "seed": seed,
                               "train_points": setup.train_points, "kernels": setup.kernels,
                               "excess_samples": excess_samples,
                               "controller": asdict(csettings) if method == "manifold"
                               else asdict(qsettings),
                               "cost": "time average of J over the executed motion"}
            rows.append(row)
            log(f"  {method:8s} d={d} perturbed={perturbed!s:5s} cost {row['cost_mean']:.4f} ± "
                f"{row['cost_std']:.4f}  excess {row['excess_mean']:.4f}  "
                f"({t_run.seconds:.1f} s)")
            if perturbed:
                sample[(method, d)] = (res, ctl)
    return rows, skill, sample


def _record(name: str, skill, sample, folder) -> None:
    """A viewer recording of one robot's perturbed rollouts (the manifold controller, its
    first d)."""
    from pathlib import Path

    from ..viz import Viewer

    runs = [run for key, run in sample.items() if isinstance(key, tuple) and key[0] == "manifold"]
    with Viewer(skill.robot) as v:
        v.show_rollout(runs[0][0], name="manifold controller, pushed")
        v.record(Path(folder) / f"{NAME}_{name}.html")


# ---------------------------------------------------------------------------- figures
def _pick_trial(sample) -> int:
    """The perturbed trial with the largest manifold-controller projection distance below the
    90th percentile (a clear but typical example)."""
    key = next(k for k in sample if isinstance(k, tuple) and k[0] == "manifold")
    dist = sample[key][1].projection_distance
    dist = torch.where(torch.isfinite(dist), dist, torch.zeros_like(dist))
    cut = torch.quantile(dist, 0.9)
    dist = torch.where(dist <= cut, dist, torch.zeros_like(dist))
    return int(dist.argmax())


def trajectory_figure(setup: RobotSetup, skill, sample):
    """Fig. 13 (arm3, task-space plane) / Fig. 15 (kuka, flange positions in 3-D, with the joint
    trajectories beside): one perturbed trial."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    i = _pick_trial(sample)
    key = next(k for k in sample if isinstance(k, tuple) and k[0] == "manifold")
    res, ctl = sample[key]
    naive, _ = sample[("naive", None)]
    task = lambda q: skill.task(q.reshape(-1, skill.dim)).reshape(*q.shape[:-1], -1)  # noqa: E731
    planned = task(ctl.initial_path[i])
    executed = task(res.states[i])
    naive_x = task(naive.states[i])
    replanned = task(ctl.replanned_path[i])
    kick = task(res.pushed[i][None])[0]
    proj = task(ctl.projection[i][None])[0]
    p = res.perturbed_index
    three_d = executed.shape[-1] == 3
    fig = plt.figure(figsize=(11, 4.6) if three_d else (5.4, 4.8))
    ax = fig.add_subplot(1, 2 if three_d else 1, 1, projection="3d" if three_d else None)

    def line(x, *args, **kw):
        ax.plot(*[x[:, j].numpy() for j in range(x.shape[-1])], *args, **kw)

    def point(x, *args, **kw):
        ax.plot(*[x[j:j + 1].numpy() for j in range(x.shape[-1])], *args, **kw)

    line(planned, "b--", lw=1.2, label="initial geodesic plan")
    line(executed[:p + 1], "k-", lw=1.0, label="executed (manifold)")
    line(torch.stack([executed[p], kick]), "r-", lw=1.5, label="perturbation")
    line(executed[p + 1:], "r-", lw=1.0)
    line(replanned, "b-", lw=1.6, label="replanned from the projection")
    line(naive_x[p + 1:], color="0.55", lw=1.0, ls=":", label="naive (quintic) after it")
    point(kick, "r*", ms=12)
    point(proj, "go", ms=7, label="projection")
    point(planned[0], "ks", ms=6)
    point(planned[-1], "k^", ms=7)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if three_d:
        ax.set_zlabel("z [m]")
    ax.set_title(f"{setup.skill}: perturbed trial {i} (size {setup.size} rad)")
    ax.legend(fontsize=7, loc="best")
    if three_d:
        ax2 = fig.add_subplot(1, 2, 2)
        t = res.times.numpy()
        for j in range(skill.dim):
            c = f"C{j}"
            ax2.plot(t, res.states[i, :, j].numpy(), c, lw=1.2)
            ax2.plot(t, naive.states[i, :, j].numpy(), c, lw=0.8, ls=":")
        ax2.axvline(t[p], color="r", lw=0.8)
        ax2.set_xlabel("t [s]")
        ax2.set_ylabel("joint angle [rad]")
        ax2.set_title("joints: manifold (solid), naive (dotted)")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------- main
COLUMNS = ["robot", "skill", "method", "d", "perturbed", "cost_mean", "cost_std", "j1_mean",
           "j1_std", "j2_mean", "j2_std", "max_tilt", "excess_mean", "excess_std", "reached",
           "time_s"]


def verdict(rows: list[dict]) -> list[str]:
    """The paper's claims checked on the rows (first manifold d of each robot)."""
    lines = []
    for robot, skill in sorted({(r["robot"], r["skill"]) for r in rows}):
        rr = [r for r in rows if r["robot"] == robot and r["skill"] == skill]
        d0 = next(r["d"] for r in rr if r["method"] == "manifold")
        for perturbed in (False, True):
            m = next(r for r in rr if r["method"] == "manifold" and r["d"] == d0
                     and r["perturbed"] == perturbed)
            n = next(r for r in rr if r["method"] == "naive" and r["perturbed"] == perturbed)
            lines.append(f"{skill} d={d0} perturbed={perturbed}: manifold cost {m['cost_mean']:.4f} "
                         f"{'<' if m['cost_mean'] < n['cost_mean'] else '>='} naive "
                         f"{n['cost_mean']:.4f}")
            if "j2_mean" in m and perturbed:
                lines.append(f"{skill} perturbed J2: manifold {m['j2_mean']:.4f} vs naive "
                             f"{n['j2_mean']:.4f} (ratio {m['j2_mean'] / n['j2_mean']:.3f}; "
                             f"paper 0.0785 / 0.5546 = 0.142)")
    return lines


def main(quick: bool = False, robots=None, trials: int | None = None, size: float | None = None,
         excess_samples: int | None = None, seed: int = 0, out=None, figures: bool = True,
         log=print, dt: float = DT, viewer=None) -> list[dict]:
    """Table I; ``viewer``: a folder for a 3-D viewer recording per robot
    (``table1_<robot>.html``: the manifold controller's perturbed rollouts, the push marked
    and the recovery visible; the ``viz`` extra)."""
    setup_threads()
    robots = list(robots or FULL)
    for name in robots:
        if name not in FULL:
            raise ValueError(f"robots: expected names from {sorted(FULL)}, got {name!r}")
    if trials is None:
        trials = QUICK_TRIALS if quick else TRIALS
    if not isinstance(trials, int) or trials < 2:
        raise ValueError(f"trials: expected an integer >= 2, got {trials!r}")
    if size is not None and not size > 0:
        raise ValueError(f"size: expected a positive perturbation size (rad), got {size!r}")
    if excess_samples is None:
        excess_samples = 2 if quick else 4
    out = results_dir(out)
    rows, figs = [], {}
    for name in robots:
        setup = FULL[name] if size is None else replace(FULL[name], size=size)
        robot_rows, skill, sample = run_robot(setup, trials, seed, excess_samples, log, dt)
        for r in robot_rows:
            r["settings"]["quick"] = quick
        rows += robot_rows
        if figures:
            figs[f"{NAME}_{name}.png"] = trajectory_figure(setup, skill, sample)
        if viewer is not None:
            _record(name, skill, sample, viewer)
    report(NAME, rows, COLUMNS, out, figs, verdict(rows), log)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_TRIALS} trials per robot")
    parser.add_argument("--robots", nargs="+", default=None, help=f"subset of {sorted(FULL)}")
    parser.add_argument("--trials", type=int, default=None, help=f"start/goal pairs ({TRIALS})")
    parser.add_argument("--size", type=float, default=None,
                        help="perturbation size in rad (arm3 0.5, kuka 0.8)")
    parser.add_argument("--excess-samples", type=int, default=None,
                        help="times per trajectory the oracle scores for the excess cost (4; 0: off)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="results directory (./results)")
    parser.add_argument("--viewer", default=None, metavar="DIR",
                        help="write a 3-D viewer recording per robot there (the viz extra)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, args.robots, args.trials, args.size, args.excess_samples, args.seed, args.out,
             viewer=args.viewer)

    run_guarded(parser.prog, work, {"--out": args.out, "--viewer": args.viewer})
