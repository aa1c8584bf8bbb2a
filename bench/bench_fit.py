"""Fitting time of the tangent-space model.

1. The real case of the issue: kuka_tray, 500 points, K = 20, d = 4, D = 7 (ALS, 3 restarts).
2. Growth with N (100, 1 000, 10 000 points) and K (10, 20, 40) on a planted 3-manifold in R^7
   (a smooth map of a cube, so that no oracle has to solve 10 000 KUKA targets): the time of one
   iteration of all 3 restarts (the iteration count depends on the data, not on N).
3. Accuracy on arm3_min_norm (100 points, d=2, K=10): the median sine between the learnt and the
   true tangent planes (implicit differentiation of the oracle's KKT system) at the 551 held-out
   grid points, beside a local PCA of the 6 nearest training states (the baseline).
4. The Θ-step against its textbook form: our shared (dK × dK) normal matrix GᵀG against the
   Kronecker rows of Eq. 8–9 solved as one least-squares problem per row of Θ, same inputs.
5. Starting points, same data and seeds: the paper's three random restarts against the first
   restart from aligned local PCA frames (init="pca", the default), on arm3_min_norm over 10
   seeds: how many seeds end in a poor basin (best objective over twice the lowest seen) and
   the held-out tangent sines; and fitting times for both on kuka_tray.
6. The E-step's thousands of (d × d) systems on kuka_tray (500 points, d = 4, K = 20, 3 restarts):
   our edges-last vectorised Cholesky (manifold.edgewise) against one batched torch.linalg.solve
   over the (R·E) matrices, same Θ.

7. ``d="auto"`` against one fit: ``fit_manifold(d="auto")`` (graph, features, the cross-validation
   of d and the fit at the chosen d) against ``fit_manifold(d=<that d>)`` on the same data
   (arm3_weighted, kuka_tray; 100 and 300 points; with --nao also NAO's walking phases), best
   of 3 interleaved runs each, and the full cross-validation it replaced (d = 1 … D−1, three
   random restarts to convergence), with the d each chooses.

8. The two solvers side by side (``--only solvers``): ALS against autograd (closed-form E-step,
   full-batch L-BFGS Θ-step) on arm3_min_norm and arm3_weighted (100 states, d = 2, K = 10) and
   kuka_tray (500 states, d = 3, K = 20), seed 0, 3 restarts: the kept restart's objective, the
   training error, the held-out tangent error (10 % of the neighbour pairs kept out of training,
   seed 0: the pipeline's ``eval.heldout=edges``), whether the solver's test says converged (and
   autograd's stationarity), and ``fit_manifold``'s wall time (best of 3, interleaved), with the
   ratios autograd / ALS.

``--quick``: kuka_tray with 100 points, N up to 1 000 and K up to 20, 3 seeds, the 100-point
cases of table 7, 1 timing of table 8.

Prints tables, writes bench/results/fit.json. Usage: python bench/bench_fit.py [--quick]
[--only dimension|solvers] [--nao] (--only: table 7 alone, written to
bench/results/fit_dimension.json, or table 8 alone, bench/results/fit_solvers.json).
"""
from __future__ import annotations

import argparse

import torch
from common import section, table, timed, write

import torchmanifold as tm
from torchmanifold.manifold import objective as obj
from torchmanifold.manifold.evaluation import local_pca_basis, subspace_sine
from torchmanifold.manifold.fit import init_features, prepare_graph
from torchmanifold.manifold.solvers.als import als_iteration, als_start
from torchmanifold.skills.oracle import solution_tangent


def planted(n: int, seed: int = 0) -> torch.Tensor:
    """n points of a smooth 3-manifold in R^7: (n, 7)."""
    g = torch.Generator().manual_seed(seed)
    y = torch.rand(n, 3, generator=g, dtype=torch.float64)
    a = torch.randn(3, 7, generator=torch.Generator().manual_seed(123), dtype=torch.float64)
    return torch.sin(1.5 * y @ a)


def theta_step_kronecker(problem, eps, lam):
    """Eq. 8–9 literally: rows E^{iT} ⊗ f^{iT}, one least-squares solve per row k of Θ."""
    r, e, d = eps.shape
    f = problem.features
    k = f.shape[1]
    reg = torch.linalg.cholesky(lam * torch.kron(torch.eye(d, dtype=f.dtype), problem.smooth)
                                + 1e-12 * torch.eye(d * k, dtype=f.dtype))
    out = []
    for ri in range(r):
        rows = torch.stack([torch.kron(eps[ri, i], f[i]) for i in range(e)])   # (E, dK)
        a = torch.cat([rows, reg.T])
        sols = []
        for kk in range(problem.deltas.shape[1]):
            b = torch.cat([problem.deltas[:, kk], torch.zeros(d * k, dtype=f.dtype)])
            sols.append(torch.linalg.lstsq(a, b[:, None]).solution[:, 0])
        out.append(torch.stack(sols).reshape(-1, d, k))
    return torch.stack(out)


def e_step_batched_lapack(theta, problem, lam):
    """ε = (HᵀH + λI)⁻¹HᵀΔ with H (R, E, D, d) and one batched torch.linalg.solve: (R, E, d)."""
    h = obj.tangents(theta, problem.features)
    eye = torch.eye(h.shape[-1], dtype=h.dtype)
    hth = h.transpose(-1, -2) @ h
    htd = (h.transpose(-1, -2) @ problem.deltas[None, :, :, None])
    return torch.linalg.solve(hth + lam * eye, htd).squeeze(-1)


def dimension_cases(quick: bool = False, nao: bool = False):
    """(name, N, K, data, dims of the full cross-validation) of table 7; with ``nao`` also the
    NAO walking phases of the experiment (25 steps of the left leg: 250 poses per phase, K = 20)
    and nao_balance (500 poses, K = 40), slow to generate once."""
    for name, k in [("arm3_weighted", 10), ("kuka_tray", 20)]:
        for n in ([100] if quick else [100, 300]):
            yield name, n, k, tm.load_skill(name).dataset(n, seed=0), None
    if nao:
        from torchmanifold.experiments.nao_walk import LEGS
        from torchmanifold.skills.nao import NaoWalk

        _, swing, shift = NaoWalk(LEGS["left"]).steps(25, seed=0)
        # the experiment's own cross-validation tries d = 1 … 5 (of D − 1 = 10)
        yield "nao_walk_left swing", len(swing), 20, swing, range(1, 6)
        yield "nao_walk_left shift", len(shift), 20, shift, range(1, 6)
        # Table II's data and its cross-validated K; its cross-validation tries d = 1 … 6
        yield "nao_balance", 500, 40, tm.load_skill("nao_balance").dataset(500, seed=0), \
            range(1, 7)


def dimension_rows(quick: bool = False, nao: bool = False) -> list[dict]:
    """Table 7: d="auto" against one fit of the chosen d (see the module docstring)."""
    from torchmanifold.manifold.dimension import select_dimension
    from torchmanifold.manifold.fit import prepare_graph as graph_of

    rows = []
    for name, n, k, data, dims in dimension_cases(quick, nao):
        auto_t, one_t = float("inf"), float("inf")
        for _ in range(3):                  # interleaved, so that load changes hit both
            auto, t = timed(lambda: tm.fit_manifold(data, d="auto", num_kernels=k, seed=0))
            auto_t = min(auto_t, t)
            _, t = timed(lambda: tm.fit_manifold(data, d=auto.d, num_kernels=k, seed=0))
            one_t = min(one_t, t)

        def full():
            states, graph = graph_of(data)
            states = states.double()
            return select_dimension(states, graph, num_kernels=k, seed=0, restarts=3,
                                    max_iter=300, tol=1e-3, dims=dims,
                                    features=init_features(states, k, 0))
        choice, full_t = timed(full)
        rows.append({"data": name, "N": n, "K": k, "d_auto": auto.d, "d_full_cv": choice.d,
                     "auto_s": auto_t, "one_fit_s": one_t, "ratio": auto_t / one_t,
                     "full_cv_s": full_t, "auto_dims_fitted": auto.meta["dimension"]["dims"],
                     "auto_heldout_error": auto.meta["dimension"]["heldout_error"],
                     "full_heldout_error": choice.errors})
    print(table(rows, ["data", "N", "K", "d_auto", "d_full_cv", "auto_s", "one_fit_s", "ratio",
                       "full_cv_s"]))
    print("ratio = fit_manifold(d='auto') time / fit_manifold(d=chosen) time (best of 3 each)")
    return rows


SOLVER_CASES = [("arm3_min_norm", 100, 2, 10), ("arm3_weighted", 100, 2, 10),
                ("kuka_tray", 500, 3, 20)]


def solver_rows(repeat: int = 3) -> list[dict]:
    """Table 8: ALS and autograd on the same data, graph, features and Θ0 (see the docstring)."""
    from torchmanifold.manifold.dimension import heldout_error
    from torchmanifold.pipeline.heldout import split_edges

    rows = []
    for name, n, d, k in SOLVER_CASES:
        data = tm.load_skill(name).dataset(n, seed=0)
        states, graph = prepare_graph(data)
        train_graph, held = split_edges(graph, 0.1, seed=0)
        best_t, models = {"als": float("inf"), "autograd": float("inf")}, {}
        for _ in range(repeat):                  # interleaved, so that load changes hit both
            for solver in ("als", "autograd"):
                model, t = timed(lambda: tm.fit_manifold(data, d=d, num_kernels=k, seed=0,
                                                         solver=solver, graph=train_graph))
                best_t[solver] = min(best_t[solver], t)
                models[solver] = model
        for solver, model in models.items():
            fit = model.meta["fit"]
            rows.append({"data": name, "N": n, "d": d, "K": k, "solver": solver,
                         "objective": fit["objective"][fit["best"]][-1],
                         "train_error": fit["error"],
                         "heldout_error": heldout_error(model, states.to(model.centres), held),
                         "fit_s": best_t[solver], "iterations": fit["iterations"],
                         "converged": fit["converged"], "stationarity": fit.get("stationarity")})
        als_row, ag_row = rows[-2], rows[-1]
        for key in ("objective", "train_error", "heldout_error", "fit_s"):
            ag_row[f"{key}_ratio"] = ag_row[key] / als_row[key]
    print(table(rows, ["data", "N", "d", "K", "solver", "objective", "train_error",
                       "heldout_error", "fit_s", "iterations", "converged", "stationarity"]))
    print(table([r for r in rows if r["solver"] == "autograd"],
                ["data", "objective_ratio", "train_error_ratio", "heldout_error_ratio",
                 "fit_s_ratio"]))
    print("ratios = autograd / ALS; fit_s = fit_manifold wall time, best of", repeat,
          "(graph, k-means, Θ0 and the solver)")
    return rows


def real_rows(data) -> list[dict]:
    """Table 1: kuka_tray at the paper's d = 4, K = 20 (best of 3)."""
    rows = []
    for d, k in [(4, 20)]:
        model, t = timed(lambda: tm.fit_manifold(data, d=d, num_kernels=k, seed=0), repeat=3)
        rows.append({"data": "kuka_tray", "N": len(data), "D": 7, "d": d, "K": k, "fit_s": t,
                     "iterations": model.meta["fit"]["iterations"],
                     "error": model.meta["fit"]["error"]})
    print(table(rows, list(rows[0])))
    return rows


def scaling_rows(quick: bool) -> list[dict]:
    """Table 2: one ALS iteration (3 restarts) against N and K on the planted 3-manifold."""
    rows = []
    sizes = [100, 1000, 10000] if not quick else [100, 1000]
    for n in sizes:
        states, graph = prepare_graph(planted(n))
        for k in ([10, 20, 40] if not quick else [10, 20]):
            centres, sigma = init_features(states, k, 0)
            problem, t_setup = timed(lambda: obj.build_problem(states, graph.edges, centres, sigma))
            theta0 = obj.random_theta(3, 7, 3, k, dtype=torch.float64, device="cpu",
                                      generator=torch.Generator().manual_seed(0))
            state = als_start(theta0, problem, 1e-3)

            def iterate(state=state, problem=problem, n_iter=10):
                for _ in range(n_iter):
                    state = als_iteration(state, problem, 1e-3)
                return state
            _, t = timed(iterate)
            rows.append({"N": n, "K": k, "edges": problem.num_edges, "setup_s": t_setup,
                         "s_per_iteration": t / 10})
    base = {r["K"]: r["s_per_iteration"] for r in rows if r["N"] == sizes[0]}
    prev = {}
    for r in rows:                          # each size against the smallest, and the 10x smaller
        r["time_ratio_vs_smallest_N"] = r["s_per_iteration"] / base[r["K"]]
        if r["K"] in prev:
            r["time_ratio_vs_previous_N"] = r["s_per_iteration"] / prev[r["K"]]
        prev[r["K"]] = r["s_per_iteration"]
    print(table(rows, list(rows[-1])))
    return rows


def arm3_heldout():
    """arm3_min_norm's 100 training states and its held-out grid states with their true
    tangent planes (implicit differentiation of the oracle): (train, q, truth)."""
    arm = tm.load_skill("arm3_min_norm")
    grid, train = arm.pool_dataset(), arm.dataset(100, seed=0)
    used = {tuple(v) for v in train.x.tolist()}
    held = torch.tensor([i for i, v in enumerate(grid.x.tolist()) if tuple(v) not in used])
    q, x = grid.q[held], grid.x[held]
    return train, q, solution_tangent(q, x, arm._cost, arm._task)


def accuracy_rows(train, q, truth) -> list[dict]:
    """Table 3: the held-out tangent sines of the model and of a local PCA."""
    model, t = timed(lambda: tm.fit_manifold(train, d=2, num_kernels=10, seed=0))
    with torch.no_grad():
        ours = subspace_sine(model(q), truth)
    pca = subspace_sine(local_pca_basis(train.q, q, d=2, k=6), truth)
    rows = [{"data": "arm3_min_norm", "heldout_points": len(q),
             "model_median_sine": float(ours.median()), "pca6_median_sine": float(pca.median()),
             "pca_over_model": float(pca.median() / ours.median()), "fit_s": t,
             "iterations": model.meta["fit"]["iterations"]}]
    print(table(rows, list(rows[0])))
    return rows


def theta_step_rows() -> list[dict]:
    """Table 4: the shared normal matrix against the Kronecker rows of Eq. 8–9."""
    states, graph = prepare_graph(planted(300))
    centres, sigma = init_features(states, 10, 0)
    problem = obj.build_problem(states, graph.edges, centres, sigma)
    theta = obj.random_theta(3, 7, 3, 10, dtype=torch.float64, device="cpu",
                             generator=torch.Generator().manual_seed(0))
    eps, _ = obj.e_step(theta, problem.features, problem.deltas, 1e-3)
    ours, t_ours = timed(lambda: obj.theta_step(problem, eps, 1e-3), repeat=5)
    kron, t_kron = timed(lambda: theta_step_kronecker(problem, eps, 1e-3))
    # compare what Θ fits (H ε at every edge): Θ itself is not unique where a kernel sees
    # almost no data, and there the two solves may differ harmlessly
    fit_ours = (obj.tangents(ours, problem.features) @ eps[..., None]).squeeze(-1)
    fit_kron = (obj.tangents(kron, problem.features) @ eps[..., None]).squeeze(-1)
    rows = [{"edges": problem.num_edges, "dK": 30, "shared_normal_s": t_ours,
             "kronecker_rows_s": t_kron, "speedup": t_kron / t_ours,
             "fit_rel_diff": float((fit_ours - fit_kron).norm() / fit_kron.norm())}]
    print(table(rows, list(rows[0])))
    return rows


def e_step_rows(data) -> list[dict]:
    """Table 6: the edgewise Cholesky E-step against one batched torch.linalg.solve."""
    states, graph = prepare_graph(data)
    centres, sigma = init_features(states, 20, 0)
    problem = obj.build_problem(states, graph.edges, centres, sigma)
    theta = obj.random_theta(3, 7, 4, 20, dtype=torch.float64, device="cpu",
                             generator=torch.Generator().manual_seed(0))
    (eps, _), t_ours = timed(lambda: obj.e_step(theta, problem.features, problem.deltas, 1e-3),
                             repeat=20)
    eps_ref, t_ref = timed(lambda: e_step_batched_lapack(theta, problem, 1e-3), repeat=20)
    rows = [{"edges": problem.num_edges, "restarts": 3, "d": 4, "edgewise_s": t_ours,
             "batched_linalg_s": t_ref, "speedup": t_ref / t_ours,
             "max_rel_diff": float((eps - eps_ref).abs().max() / eps_ref.abs().max())}]
    print(table(rows, list(rows[0])))
    return rows


INIT_COLUMNS = ["init", "seeds", "poor_seeds", "arm3_median_sine_median", "arm3_median_sine_worst",
                "kuka_fit_s_median", "kuka_fit_s_max"]


def init_rows(train, q, truth, data, quick: bool) -> list[dict]:
    """Table 5: random restarts against the aligned local PCA start, over seeds."""
    rows = []
    for init in ("random", "pca"):
        objective, sines, kuka_t = [], [], []
        for seed in range(10 if not quick else 3):
            model = tm.fit_manifold(train, d=2, num_kernels=10, seed=seed, init=init)
            fit = model.meta["fit"]
            objective.append(fit["objective"][fit["best"]][-1])
            with torch.no_grad():
                sines.append(float(subspace_sine(model(q), truth).median()))
            _, t = timed(lambda: tm.fit_manifold(data, d=4, num_kernels=20, seed=seed,
                                                 init=init))
            kuka_t.append(t)
        rows.append({"init": init, "seeds": len(objective), "objective": objective,
                     "sines": sines, "kuka_fit_s": kuka_t})
    lowest = min(min(r["objective"]) for r in rows)
    for r in rows:
        r["poor_seeds"] = sum(v > 2 * lowest for v in r["objective"])
        r["arm3_median_sine_worst"] = max(r["sines"])
        r["arm3_median_sine_median"] = sorted(r["sines"])[len(r["sines"]) // 2]
        r["kuka_fit_s_median"] = sorted(r["kuka_fit_s"])[len(r["kuka_fit_s"]) // 2]
        r["kuka_fit_s_max"] = max(r["kuka_fit_s"])
    print(table(rows, INIT_COLUMNS))
    return rows


DIMENSION_COLUMNS = ["data", "N", "K", "d_auto", "d_full_cv", "auto_s", "one_fit_s", "ratio",
                     "full_cv_s"]
SOLVER_COLUMNS = ["data", "N", "d", "K", "solver", "objective", "train_error", "heldout_error",
                  "fit_s", "iterations", "converged", "stationarity", "objective_ratio",
                  "train_error_ratio", "heldout_error_ratio", "fit_s_ratio"]
NOTES = {
    "dimension": "ratio = fit_manifold(d='auto') time / fit_manifold(d=chosen) time, best of 3",
    "solvers": "the *_ratio columns (autograd rows) = autograd / ALS; fit_s = fit_manifold's "
               "wall time (graph, k-means, Θ0 and the solver)",
}


def main(quick: bool = False, only: str | None = None, nao: bool = False):
    settings = {"quick": quick, "only": only, "nao": nao}
    if only == "solvers":
        rows = solver_rows()
        print("wrote", write("fit_solvers", [section("solvers", rows, SOLVER_COLUMNS,
                                                     note=NOTES["solvers"])], settings))
        return
    if only == "dimension":
        rows = dimension_rows(quick, nao)
        print("wrote", write("fit_dimension", [section("dimension", rows, DIMENSION_COLUMNS,
                                                       note=NOTES["dimension"])], settings))
        return
    data = tm.load_skill("kuka_tray").dataset(500 if not quick else 100, seed=0)
    train, q, truth = arm3_heldout()
    sections = [
        section("real", real_rows(data), note="kuka_tray, ALS with 3 restarts, best of 3"),
        section("scaling", scaling_rows(quick), note="one ALS iteration (3 restarts) on a "
                "planted 3-manifold in R^7; the time ratios against the smallest N and the 10x "
                "smaller N (linear growth: 10 per 10x N)"),
        section("accuracy", accuracy_rows(train, q, truth), note="median sine between the "
                "learnt (or local-PCA) and the true tangent planes at held-out grid states"),
        section("theta_step", theta_step_rows(), note="speedup = Kronecker rows / shared "
                "normal matrix, same inputs"),
        section("e_step", e_step_rows(data), note="speedup = batched torch.linalg.solve / "
                "edgewise Cholesky, same Θ"),
        section("init", init_rows(train, q, truth, data, quick), INIT_COLUMNS,
                note="poor_seeds: best objective over twice the lowest seen"),
        section("dimension", dimension_rows(quick, nao), DIMENSION_COLUMNS,
                note=NOTES["dimension"]),
        section("solvers", solver_rows(1 if quick else 3), SOLVER_COLUMNS,
                note=NOTES["solvers"])]
    print("wrote", write("fit", sections, settings))


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="smaller data and sizes, fewer seeds and repeats")
    p.add_argument("--only", choices=["dimension", "solvers"], default=None,
                   help="table 7 alone (fit_dimension.json) or table 8 (fit_solvers.json)")
    p.add_argument("--nao", action="store_true", help="table 7 also on the NAO walking phases")
    args = p.parse_args()
    main(args.quick, args.only, args.nao)
