"""§IV-C: projections of random off-manifold states against the oracle.

Protocol: ``states`` random states near the data — training states plus isotropic Gaussian joint
noise of ``noise`` rad (seeded) — are projected onto the learnt manifold (:func:`tm.projection`,
from the nearest training state). Each projection's task point is solved by the oracle; the RMSE
(rad, over states and joints) between the projections and those solutions says whether the
projections landed on the true solution manifold. Scored are the projections whose task point
lies in the training data's task-space box and which are not flagged as extrapolation (the rest
are counted): beyond the data the oracle's optimum may switch branch — arm3_min_norm's flips to
its mirror image across y = 0 — which no model of the data can know. The projections are then projected again: projection
should be idempotent (the largest move and the largest ratio of re-projected to original
distance are reported). Skills: arm3_min_norm (100 points, d = 2, K = 10) and kuka_tray
(500 points, K = 20, d = 3 — its solution set's dimension — and d = 4, the paper's).

    python -m torchmanifold.experiments.projection_accuracy [--quick]

Writes results/projection_accuracy.json (rows: skill, d, states, rmse_vs_oracle, median_error,
max_error, reprojection_move, reprojection_distance_ratio, flagged_extrapolation,
outside_task_region, oracle_failures, unprojected_rmse, time_s).
"""
from __future__ import annotations

import argparse

import torch

from ._common import Timer, results_dir, setup_threads, table, write_json

NAME = "projection_accuracy"
CASES = (("arm3_min_norm", 100, 2, 10), ("kuka_tray", 500, 3, 20), ("kuka_tray", 500, 4, 20))


def run_case(skill_name: str, train_points: int, d: int, kernels: int, states: int,
             noise: float, seed: int = 0) -> dict:
    """One skill and model: the row of the module docstring."""
    import torchmanifold as tm

    skill = tm.load_skill(skill_name)
    data = skill.dataset(train_points, seed=0, progress=False)
    model = tm.fit_manifold(data, d=d, num_kernels=kernels, seed=0)
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, len(data), (states,), generator=g)
    q = data.q[idx] + noise * torch.randn(states, data.q.shape[1], generator=g,
                                          dtype=torch.float64)
    with Timer() as timer:
        res = tm.projection(model, q)
    again = tm.projection(model, res.q)
    sol = skill.solve_many(skill.task(res.q), generator=torch.Generator().manual_seed(seed + 1))
    x = skill.task(res.q)
    lo, hi = data.x.min(0).values, data.x.max(0).values
    inside = ((x >= lo) & (x <= hi)).all(-1)
    keep = sol.ok & ~sol.tie & ~res.extrapolation & inside
    err = (res.q - sol.q).pow(2).mean(-1).sqrt()
    before = skill.solve_many(skill.task(q), generator=torch.Generator().manual_seed(seed + 2))
    unprojected = (q - before.q)[before.ok].pow(2).mean().sqrt()
    return {"skill": skill_name, "d": d, "states": states, "noise": noise,
            "rmse_vs_oracle": float(err[keep].pow(2).mean().sqrt()),
            "median_error": float(err[keep].median()), "max_error": float(err[keep].max()),
            "scored": int(keep.sum()),
            "reprojection_move": float((again.q - res.q).abs().max()),
            "reprojection_distance_ratio": float((again.distance / res.distance
                                                  .clamp_min(1e-300)).max()),
            "flagged_extrapolation": int(res.extrapolation.sum()),
            "outside_task_region": int((~inside).sum()),
            "oracle_failures": int((~sol.ok).sum()),
            "converged": float(res.converged.double().mean()),
            "unprojected_rmse": float(unprojected), "time_s": timer.seconds,
            "train_points": train_points, "kernels": kernels}


COLUMNS = ["skill", "d", "states", "scored", "rmse_vs_oracle", "median_error", "max_error",
           "reprojection_move", "reprojection_distance_ratio", "flagged_extrapolation",
           "outside_task_region", "unprojected_rmse", "time_s"]


def main(quick: bool = False, cases=CASES, states: int | None = None, noise: float = 0.1,
         out=None) -> list[dict]:
    setup_threads()
    states = states or (30 if quick else 200)
    rows = [run_case(*case, states=states, noise=noise) for case in cases]
    print(table(rows, COLUMNS))
    out = results_dir(out)
    write_json(out / f"{NAME}.json", [r | {"quick": quick} for r in rows])
    print(f"wrote {out / (NAME + '.json')}")
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="30 states per case")
    parser.add_argument("--states", type=int, default=None, help="states per case (200)")
    parser.add_argument("--noise", type=float, default=0.1, help="joint noise, rad (0.1)")
    parser.add_argument("--out", default=None, help="results directory (./results)")
    args = parser.parse_args()
    from torchmanifold.pipeline.faults import run_guarded

    def work():
        main(args.quick, states=args.states, noise=args.noise, out=args.out)

    run_guarded(parser.prog, work, {"--out": args.out})
