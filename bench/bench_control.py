"""Speed of the reactive controller's pieces (§IV-C/D).

1. Projection against the oracle: one batched ``tm.projection`` of 10 000 random arm3_min_norm
   states (training states plus N(0, 0.2²) rad noise), per-state time, against the oracle's time
   per state to solve the same states' task points (the expensive alternative: the optimal state
   for where the arm is) — timed on a subset, in one batched oracle call — and against projecting
   states one call at a time.
2. One control step for one robot (B = 1; a 1 kHz loop needs < 1 ms): ``ManifoldController.step``
   while tracking, for arm3 (d = 2) and kuka_tray (d = 3 and d = 4), with its parts (reference
   ``Trajectory.at``, tangent basis, the rest), the naive ``QuinticController.step``, and the
   step on which a perturbation is handled (projection + replanned geodesic).

Both against another checkout, in one process: ``bench/bench_before_after.py``.

``--quick``: 2 000 projected states, 200 control steps, 3 perturbation trials.

Prints tables, writes bench/results/control.json. Usage: python bench/bench_control.py [--quick]
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch
from common import section, table, timed, write

import torchmanifold as tm
from torchmanifold.baselines import QuinticController
from torchmanifold.control import ManifoldController

MODELS = {"arm3_min_norm": (100, 10), "kuka_tray": (500, 20)}


def projection_vs_oracle(quick: bool):
    skill = tm.load_skill("arm3_min_norm")
    data = skill.dataset(100, seed=0, progress=False)
    pool = skill.pool_dataset(progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    g = torch.Generator().manual_seed(0)
    n = 2000 if quick else 10_000
    idx = torch.randint(0, len(pool), (n,), generator=g)
    q = pool.q[idx] + 0.2 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    tm.projection(model, q[:8])                                          # warm up
    res, t_proj = timed(lambda: tm.projection(model, q), repeat=1 if not quick else 2)
    loop_n = 50 if quick else 200

    def loop():
        for i in range(loop_n):
            tm.projection(model, q[i:i + 1])
    _, t_loop = timed(loop)
    oracle_n = 32 if quick else 128
    x = skill.task(q[:oracle_n])
    _, t_oracle = timed(lambda: skill.solve(x, generator=torch.Generator().manual_seed(1),
                                            warn_ties=False))
    per_proj = t_proj / n
    per_oracle = t_oracle / oracle_n
    return [{"states": n, "projection_s": t_proj, "per_state_us": 1e6 * per_proj,
             "loop_per_state_us": 1e6 * t_loop / loop_n,
             "oracle_states": oracle_n, "oracle_per_state_us": 1e6 * per_oracle,
             "oracle_over_projection": per_oracle / per_proj,
             "loop_over_batched": (t_loop / loop_n) / per_proj,
             "converged": float(res.converged.double().mean()),
             "mean_iterations": float(res.iterations.double().mean()),
             "mean_distance": float(res.distance.mean())}]


def _step_times(ctl, q, times, dt):
    out = []
    for t in times:
        t0 = time.perf_counter()
        ctl.step(q, t, dt)
        out.append(time.perf_counter() - t0)
    return out


def control_step(quick: bool):
    rows = []
    steps = 200 if quick else 1000
    for name, d in (("arm3_min_norm", 2), ("kuka_tray", 3), ("kuka_tray", 4)):
        n, k = MODELS[name]
        skill = tm.load_skill(name)
        data = skill.dataset(n, seed=0, progress=False)
        model = tm.fit_manifold(data, d=d, num_kernels=k, seed=0)
        start, goal = data.q[:1], data.q[1:2]
        ctl = ManifoldController(model, skill=skill)
        ctl.reset(start, goal)
        dt = 1.0 / steps
        times = [i * dt for i in range(steps)]
        # the state follows the reference exactly, so no perturbation is detected
        refs = [ctl.reference(t)[0] for t in times]
        for _ in range(2):
            _step_times(ctl, refs[0], times[:20], dt)
        per = []
        for t, r in zip(times, refs):
            t0 = time.perf_counter()
            ctl.step(r, t, dt)
            per.append(time.perf_counter() - t0)
        ref_t = min(timed(lambda: ctl.reference(0.5), repeat=200)[1], 1.0)
        basis_t = timed(lambda: ctl.tangent_basis(refs[steps // 2]), repeat=200)[1]
        naive = QuinticController(dim=skill.dim)
        naive.reset(start, goal)
        nrefs = [naive.reference(t)[0] for t in times]
        nper = []
        for t, r in zip(times, nrefs):
            t0 = time.perf_counter()
            naive.step(r, t, dt)
            nper.append(time.perf_counter() - t0)
        # a perturbation step: a jump of 0.5 rad off the plan at t = 0.25
        events = []
        for trial in range(3 if quick else 10):
            ctl.reset(start, goal)
            ctl.step(ctl.reference(0.249)[0], 0.249, dt)
            v = torch.randn(1, skill.dim, generator=torch.Generator().manual_seed(trial),
                            dtype=torch.float64)
            q = ctl.reference(0.25)[0] + 0.5 * v / v.norm()
            t0 = time.perf_counter()
            ctl.step(q, 0.25, dt)
            events.append(time.perf_counter() - t0)
        median = statistics.median(per)
        rows.append({"skill": name, "D": skill.dim, "d": d, "steps": steps,
                     "step_median_us": 1e6 * median, "step_p99_us": 1e6 * sorted(per)[int(0.99 * steps)],
                     "reference_us": 1e6 * ref_t, "tangent_basis_us": 1e6 * basis_t,
                     "rest_us": 1e6 * (median - ref_t - basis_t),
                     "naive_step_median_us": 1e6 * statistics.median(nper),
                     "event_step_ms": 1e3 * statistics.median(events),
                     "fits_1khz": median < 1e-3})
    return rows


def main(quick: bool = False):
    rows_p = projection_vs_oracle(quick)
    print(table(rows_p, list(rows_p[0])))
    rows_c = control_step(quick)
    print(table(rows_c, list(rows_c[0])))
    sections = [
        section("projection", rows_p, note="per-state times of one batched tm.projection, a "
                "loop of single projections and the oracle on the same states"),
        section("step", rows_c, note="one ManifoldController.step for one robot while "
                "tracking (median and 99th percentile), its parts, the naive quintic step "
                "and the step that handles a perturbation")]
    print("saved", write("control", sections, {"quick": quick}))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="fewer states (2 000), steps (200) and perturbation trials")
    main(parser.parse_args().quick)
