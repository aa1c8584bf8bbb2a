"""The registered solvers, plain and inside Lightning, on planted manifolds.

Planted cases (known tangent planes): a tilted plane z = 0.3x − 0.2y, a cylinder patch and a
sphere cap (polar angle < 60°: a whole sphere has no smooth global 2-frame, hairy ball). Both
solvers, ALS and autograd (closed-form E-step, L-BFGS or Adam Θ-step), must find the true planes and agree with
each other; the history is recorded per restart; each solver gives the same Θ whether it runs as
a plain loop or under ``trainer.fit``; and a two-process CPU DDP run fits the plane.
"""
import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from torchmanifold.manifold import fit_manifold
from torchmanifold.manifold import lightning as tml
from torchmanifold.manifold.model import TangentSpaceModel
from torchmanifold.manifold.fit import FitSettings, prepare_fit, run_solver
from torchmanifold.manifold import newton, objective
from torchmanifold.manifold.solvers import als, autograd

REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------- planted manifolds
def plane(n, seed=0, dtype=torch.float64):
    """(n, 3) points on z = 0.3x − 0.2y, and (n, 3) unit normals."""
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(n, 2, generator=g, dtype=torch.float64) * 2 - 1
    pts = torch.cat([xy, (0.3 * xy[:, 0] - 0.2 * xy[:, 1])[:, None]], 1)
    normal = torch.tensor([0.3, -0.2, -1.0], dtype=torch.float64)
    return pts.to(dtype), (normal / normal.norm()).expand(n, 3).to(dtype)


def cylinder(n, seed=0):
    """x² + y² = 1, angle in [0, π/2], z in [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(n, generator=g, dtype=torch.float64) * math.pi / 2
    z = torch.rand(n, generator=g, dtype=torch.float64)
    pts = torch.stack([a.cos(), a.sin(), z], 1)
    return pts, torch.stack([a.cos(), a.sin(), torch.zeros_like(a)], 1)


def sphere_cap(n, seed=0):
    """The unit sphere's cap with polar angle < 60°, uniform in area."""
    g = torch.Generator().manual_seed(seed)
    c = 1 - torch.rand(n, generator=g, dtype=torch.float64) * (1 - math.cos(math.pi / 3))
    s = (1 - c ** 2).clamp_min(0).sqrt()
    phi = torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi
    pts = torch.stack([s * phi.cos(), s * phi.sin(), c], 1)
    return pts, pts.clone()


def normal_sine(model, x, normal):
    """(B,) sine of the angle between the learnt plane and the true one: ||n̂ᵀQ||."""
    with torch.no_grad():
        q = model.orthonormal_basis(x)
    return (normal[:, None, :] @ q).squeeze(1).norm(dim=-1)


def plane_sine(model_a, model_b, x):
    """(B,) sine of the largest angle between two models' planes: ||(I − P_a) Q_b||₂."""
    with torch.no_grad():
        qa, qb = model_a.orthonormal_basis(x), model_b.orthonormal_basis(x)
    resid = qb - qa @ (qa.transpose(1, 2) @ qb)
    return torch.linalg.matrix_norm(resid, ord=2)


def problem_of(x, num_kernels=10, restarts=3, seed=0, **settings):
    """The prepared fit (all restarts from random Θ) and its settings."""
    settings = FitSettings(d=2, num_kernels=num_kernels, restarts=restarts, seed=seed,
                           init="random", **settings)
    return prepare_fit(x, settings), settings


# ---------------------------------------------------------------------- agreement with truth
def test_plane_both_solvers_find_the_plane():
    x, normal = plane(200)
    als = fit_manifold(x, d=2, num_kernels=10, solver="als", seed=0)
    auto = fit_manifold(x, d=2, num_kernels=10, solver="autograd", max_iter=100, seed=0)
    assert auto.theta.dtype == torch.float64
    assert normal_sine(als, x, normal).median() < 1e-6
    s_auto = normal_sine(auto, x, normal)
    assert s_auto.median() < 1e-3 and s_auto.max() < 1e-2
    assert plane_sine(als, auto, x).median() < 1e-3
    # held-out points of the same plane
    xt, nt = plane(100, seed=1)
    assert normal_sine(auto, xt, nt).median() < 1e-3
    assert auto.meta["fit"]["error"] < 1e-5


@pytest.mark.parametrize("surface", [cylinder, sphere_cap], ids=["cylinder", "sphere_cap"])
def test_curved_surfaces_both_solvers_agree(surface):
    x, normal = surface(200)
    als = fit_manifold(x, d=2, num_kernels=10, solver="als", seed=0)
    auto = fit_manifold(x, d=2, num_kernels=10, solver="autograd", max_iter=150, seed=0)
    s_als = normal_sine(als, x, normal).median()
    s_auto = normal_sine(auto, x, normal).median()
    # measured: cylinder 3.0e-3 (ALS, 300 iterations) / 3.6e-3 (autograd, 150 epochs),
    # cap 5.3e-3 / 7.4e-3
    assert s_als < 0.01 and s_auto < 0.01
    assert s_auto < 2.0 * s_als and s_als < 2.0 * s_auto
    assert plane_sine(als, auto, x).median() < 0.01
    # the kept restart's objective is close to ALS's
    f_als, f_auto = als.meta["fit"], auto.meta["fit"]
    best_als = f_als["objective"][f_als["best"]][-1]
    best_auto = f_auto["objective"][f_auto["best"]][-1]
    assert best_auto < 2.0 * best_als


def test_float32_autograd_fits_in_float64_and_returns_float32():
    x64, normal = plane(200)
    x32 = x64.float()
    auto = fit_manifold(x32, d=2, num_kernels=10, solver="autograd", max_iter=100, seed=0)
    assert auto.theta.dtype == torch.float32 and auto.anchors.dtype == torch.float32
    assert auto.centres.dtype == torch.float32 and auto.sigma.dtype == torch.float32
    # the fit ran in float64 on the float32 points: the same Θ as a float64 fit of those points
    ref = fit_manifold(x32.double(), d=2, num_kernels=10, solver="autograd", max_iter=100, seed=0)
    assert auto.meta["fit"] == {**ref.meta["fit"], "seconds": auto.meta["fit"]["seconds"]}
    torch.testing.assert_close(auto.theta, ref.theta.float(), rtol=0, atol=0)
    with torch.no_grad():
        torch.testing.assert_close(auto(x32), ref(x64).float(), rtol=1e-5, atol=1e-5)
    assert normal_sine(auto, x32, normal.float()).median() < 2e-3


def _fit_quietly(module, problem, settings, max_epochs):
    """A bare CPU Trainer (no logger, checkpoints or bar) fitting ``module``; returns it."""
    trainer = tml.default_trainer(max_epochs)
    with tml.quiet():
        trainer.fit(module, datamodule=tml.EdgeDataModule.for_settings(problem.objective,
                                                                       settings))
    return trainer


# ---------------------------------------------------------------------- the history
def test_history_per_restart_and_logged_metrics():
    x, _ = cylinder(150)
    problem, settings = problem_of(x, num_kernels=8, max_iter=4, tol=0.0, solver="autograd")
    module = tml.AutogradFitModule(problem)
    trainer = _fit_quietly(module, problem, settings, max_epochs=4)
    hist = module.history()
    obj = torch.tensor(hist.objective, dtype=torch.float64)
    assert obj.shape == (3, 4) and hist.iterations == 4 and not hist.converged
    assert torch.isfinite(obj).all()
    assert hist.best == int(obj[:, -1].argmin())
    assert obj[:, -1].min() < 0.5 * obj[:, 0].min()           # it went on learning
    # the history's last entry is the objective at the returned Θ (with the ε it was balanced
    # with; a fresh E-step and gauge step there can only lower it, and only a little)
    fresh = als.als_start(module.fitted_theta(), problem.objective, settings.lam).total
    assert (fresh <= obj[:, -1] * (1 + 1e-12)).all()
    torch.testing.assert_close(fresh, obj[:, -1], rtol=1e-3, atol=0)
    best = als.als_start(module.best_theta()[None], problem.objective, settings.lam).total
    torch.testing.assert_close(best[0], fresh.min(), rtol=1e-10, atol=0)   # 1 vs 3 batched
    # the stationarity of the kept restart is recorded and positive (tol = 0: never settled)
    assert hist.stationarity is not None and hist.stationarity > 0
    # what train.py sees through Lightning's logging
    metrics = trainer.callback_metrics
    for r in range(3):
        assert float(metrics[f"train/objective_restart{r}"]) == pytest.approx(float(obj[r, -1]))
    assert float(metrics["train/objective_best"]) == pytest.approx(float(obj[:, -1].min()))
    assert float(metrics["train/error"]) == pytest.approx(hist.error)
    assert float(metrics["train/stationarity"]) == pytest.approx(hist.stationarity)
    # the module's models are TangentSpaceModels; the plain copies compute the same field
    plain = module.fitted_models()
    assert all(isinstance(m, TangentSpaceModel) for m in module.models)
    assert all(type(m) is TangentSpaceModel for m in plain)
    with torch.no_grad():
        for m, theta in zip(plain, module.fitted_theta()):
            assert list(dict(m.named_parameters())) == ["theta"]
            torch.testing.assert_close(m.theta, theta, rtol=0, atol=0)


@pytest.mark.parametrize("solver, extra", [("als", {}), ("autograd", {}),
                                           ("autograd", {"optimizer": "adam", "batch_size": 100})],
                         ids=["als", "autograd-lbfgs", "autograd-adam"])
def test_each_solver_gives_the_same_theta_plain_and_under_lightning(solver, extra):
    """One stopping rule per solver, one result, whichever entry point."""
    x, _ = sphere_cap(150)
    problem, settings = problem_of(x, num_kernels=8, max_iter=40, solver=solver, **extra)
    theta_ref, ref = run_solver(problem)[:2]
    theta, hist = run_solver(problem, trainer_kwargs={})[:2]
    obj = torch.tensor(hist.objective, dtype=torch.float64)
    assert obj.shape == (3, hist.iterations) and hist.iterations >= 3
    assert hist.stationarity == ref.stationarity
    if solver == "als":
        assert (obj[:, 1:] <= obj[:, :-1] * (1 + 1e-12)).all()     # non-increasing
    assert hist.iterations == ref.iterations and hist.converged == ref.converged
    assert hist.best == ref.best == int(obj[:, -1].argmin())
    torch.testing.assert_close(obj, torch.tensor(ref.objective, dtype=torch.float64),
                               rtol=1e-12, atol=0)
    torch.testing.assert_close(theta, theta_ref, rtol=0, atol=1e-12)
    assert hist.error == pytest.approx(ref.error, rel=1e-12)
    # and through the public entry point, with and without a Trainer
    a = fit_manifold(x, d=2, num_kernels=8, max_iter=40, solver=solver, init="random", **extra)
    b = fit_manifold(x, d=2, num_kernels=8, max_iter=40, solver=solver, init="random",
                     trainer=tml.default_trainer(40), **extra)
    torch.testing.assert_close(a.theta, theta_ref[ref.best], rtol=0, atol=1e-12)
    torch.testing.assert_close(b.theta, a.theta, rtol=0, atol=1e-12)


def test_history_grows_past_max_iter():
    # a pipeline's own Trainer may run more epochs than settings.max_iter
    x, _ = plane(60)
    problem, settings = problem_of(x, num_kernels=4, restarts=2, max_iter=2, tol=0.0,
                                   solver="autograd", optimizer="adam")
    module = tml.AutogradFitModule(problem)
    _fit_quietly(module, problem, settings, max_epochs=5)
    hist = module.history()
    assert hist.iterations == 5 and len(hist.objective[0]) == 5
    assert all(math.isfinite(v) for row in hist.objective for v in row)
    # and a state dict of the grown module loads into a fresh one (the ddp_spawn round trip)
    fresh = tml.AutogradFitModule(problem)
    fresh.load_state_dict(module.state_dict())
    assert fresh.history() == hist
    # the trainer's max_epochs wins over settings.max_iter
    _, hist2, ran = tml.fit_with_trainer(problem, settings, trainer_kwargs={"max_epochs": 3})
    assert hist2.iterations == 3 and ran.max_iter == 3
    _, hist3, _ = tml.fit_with_trainer(problem, settings, tml.default_trainer(4))
    assert hist3.iterations == 4


def test_stops_at_stationarity_not_at_a_plateau():
    x, _ = sphere_cap(150)
    problem, settings = problem_of(x, num_kernels=8, max_iter=200, tol=1e-4, solver="autograd")
    _, hist = autograd.fit(problem, settings)
    assert hist.converged and 2 <= hist.iterations < 200
    assert len(hist.objective[0]) == hist.iterations
    assert 0 <= hist.stationarity <= settings.tol
    # the measure means what it says: the kept restart is within a few tol (relative) of the
    # minimum that ALS reaches when run far past its own tolerance
    deep = als.iterate(problem.objective, problem.theta0, replace(settings, tol=1e-12,
                                                                 max_iter=2000))[1]
    f_min = min(row[-1] for row in deep.objective)
    f_ag = hist.objective[hist.best][-1]
    assert (f_ag - f_min) / f_min < 10 * settings.tol
    # one epoch fewer: not converged, and the measure then is above the tolerance
    short = replace(settings, max_iter=hist.iterations - 1)
    _, cut_short = autograd.fit(problem, short)
    assert not cut_short.converged and cut_short.iterations == hist.iterations - 1
    assert cut_short.stationarity > settings.tol
    # far from a minimum (Θ0) the measure is large
    rel = autograd.stationarity(problem.theta0, problem.objective, settings.lam)
    assert (rel > 10 * settings.tol).all()


def test_stationarity_is_the_gauss_newton_decrease():
    """On a problem where the Gauss–Newton model is exact to first order, the predicted decrease
    of the measure agrees with the decrease a full (undamped) Newton step achieves."""
    x, _ = cylinder(120)
    problem, settings = problem_of(x, num_kernels=6, max_iter=3, tol=0.0, solver="autograd")
    theta, _ = autograd.fit(problem, settings)     # near, not at, the minimum
    obj = problem.objective
    start = als.als_start(theta, obj, settings.lam)
    rel = autograd.stationarity(start.theta, obj, settings.lam)
    step = newton.newton_step(start.theta, start.eps, obj, settings.lam,
                           torch.full_like(start.total, 1e-10), cg_iter=50, cg_tol=1e-8)
    after = als._balanced(step, obj, settings.lam)[2]
    achieved = (start.total - after) / start.total
    # the kept restart: a positive predicted decrease, matched by the step to within a factor 2
    r = int(start.total.argmin())
    assert rel[r] > 0 and 0.5 * rel[r] < achieved[r] < 2.0 * rel[r]


def test_gauge_step_speeds_up_adam():
    # measured at 40 epochs: 0.179 with the gauge step, 0.521 without
    x, _ = sphere_cap(150)
    problem, settings = problem_of(x, num_kernels=8, max_iter=40, tol=0.0, solver="autograd",
                                   optimizer="adam")
    finals = {}
    for gauge in (True, False):
        _, hist = autograd.fit(problem, replace(settings, gauge_step=gauge))
        finals[gauge] = min(row[-1] for row in hist.objective)
    assert finals[True] < 0.6 * finals[False]


def test_lbfgs_reaches_als_objective():
    """The full-batch Θ-step reaches ALS's objective where minibatch Adam stalls."""
    x, _ = sphere_cap(150)
    problem, settings = problem_of(x, num_kernels=8, solver="autograd")
    _, h_als = als.fit(problem, settings)
    _, h_lbfgs = autograd.fit(problem, settings)
    _, h_adam = autograd.fit(problem, replace(settings, optimizer="adam", max_iter=40))
    best = {n: h.objective[h.best][-1] for n, h in (("als", h_als), ("lbfgs", h_lbfgs),
                                                   ("adam", h_adam))}
    assert h_lbfgs.converged and best["lbfgs"] <= 1.01 * best["als"]
    assert not h_adam.converged and best["adam"] > best["lbfgs"]


def test_restores_global_determinism_flag():
    x, _ = plane(60)
    problem, settings = problem_of(x, num_kernels=4, restarts=1, max_iter=2, solver="autograd")
    before = torch.are_deterministic_algorithms_enabled()
    a, _, _ = tml.fit_with_trainer(problem, settings)
    assert torch.are_deterministic_algorithms_enabled() == before
    b, _, _ = tml.fit_with_trainer(problem, settings)
    torch.testing.assert_close(a, b, rtol=0, atol=0)            # seeded: reproducible
    assert not torch.equal(a, problem.theta0)                   # and it moved


# ---------------------------------------------------------------------- data module, checks
def test_edge_data_module_batches():
    dm = tml.EdgeDataModule(num_edges=10, batch_size=4, seed=3)
    epochs = [torch.cat([b[0] for b in dm.train_dataloader()]) for _ in range(2)]
    sizes = [b[0].shape[0] for b in dm.train_dataloader()]
    assert sizes == [4, 4, 2]
    for e in epochs:
        assert sorted(e.tolist()) == list(range(10))
    again = torch.cat([b[0] for b in tml.EdgeDataModule(10, 4, seed=3).train_dataloader()])
    assert torch.equal(epochs[0], again)                        # seeded shuffle
    assert tml.EdgeDataModule(10, 100).batch_size == 10
    single = tml.EdgeDataModule(10, 4, single_batch=True).train_dataloader()
    assert len(list(single)) == 1
    with pytest.raises(ValueError, match="batch_size"):
        tml.EdgeDataModule(10, 0)


def test_module_rejects_bad_input():
    x, _ = plane(60)
    problem, settings = problem_of(x, num_kernels=4, restarts=2, solver="autograd")
    with pytest.raises(ValueError, match="theta0"):
        tml.AutogradFitModule(problem, problem.theta0[:, :, :1])
    with pytest.raises(ValueError, match="solver"):
        tml.AutogradFitModule(problem, settings=replace(settings, solver="als"))
    with pytest.raises(ValueError, match="optimizer"):
        tml.AutogradFitModule(problem, optimizer="sgd")
    with pytest.raises(ValueError, match="problem"):
        tml.AutogradFitModule(problem.objective)
    with pytest.raises(ValueError, match="solver"):
        tml.ManifoldFitModule(problem)                # the ALS module runs ALS only
    assert isinstance(tml.fit_module(problem), tml.AutogradFitModule)
    als_problem = prepare_fit(x, replace(settings, solver="als"))
    assert isinstance(tml.fit_module(als_problem, optimizer="lbfgs"), tml.ManifoldFitModule)
    wrong = prepare_fit(x, replace(settings, d=1))
    with pytest.raises(ValueError, match="models"):
        tml.AutogradFitModule(problem, models=wrong.model(wrong.theta0[0]))


def test_preconditioning_leaves_the_model_unchanged():
    x, _ = cylinder(100)
    problem, settings = problem_of(x, num_kernels=8, solver="autograd")
    plain = tml.AutogradFitModule(problem, precondition=False)
    white = tml.AutogradFitModule(problem)
    torch.testing.assert_close(white.theta.detach(), problem.theta0, rtol=1e-7, atol=1e-9)
    torch.testing.assert_close(plain.theta.detach(), problem.theta0, rtol=0, atol=0)
    idx = torch.arange(0, problem.objective.num_edges, 3)
    torch.testing.assert_close(white.loss(idx), plain.loss(idx), rtol=1e-7, atol=0)
    # the optimiser steps Φ, the model computes with Θ = Φ C
    names = [n for n, _ in white.named_parameters()]
    assert names == [f"models.{r}.parametrizations.theta.original" for r in range(3)]
    # in Φ the objective's Hessian at fixed ε is the identity: C M C = I with M the
    # fixed-ε Hessian of one row of Θ, here from autograd on the objective itself
    obj = problem.objective
    eps, _ = objective.e_step(problem.theta0, obj.features, obj.deltas, settings.lam)
    c = white.models[0].parametrizations.theta[0].coords
    dk = c.shape[0]

    def row_loss(row):                         # the objective in Θ's first row, ε fixed
        theta = problem.theta0[:1].clone()
        theta[0, 0] = row.view(theta.shape[2:])
        h = objective.tangents(theta, obj.features)                     # (1, E, D, d)
        resid = (h @ eps[:1, :, :, None]).squeeze(-1) - obj.deltas
        return resid.pow(2).sum() + objective.regulariser(theta, eps[:1], obj.smooth,
                                                          settings.lam).sum()

    hess = torch.autograd.functional.hessian(row_loss, problem.theta0[0, 0].reshape(dk))
    torch.testing.assert_close(c @ (0.5 * hess) @ c, torch.eye(dk, dtype=c.dtype),
                               rtol=0, atol=1e-8)
    # set_theta goes through the parametrisation in place
    param = white.models[0].parametrizations.theta.original
    tml.set_theta(white.models[0], problem.theta0[1])
    assert white.models[0].parametrizations.theta.original is param
    torch.testing.assert_close(white.models[0].theta.detach(), problem.theta0[1], rtol=1e-7,
                               atol=1e-9)


def test_users_models_are_fitted_in_place():
    x, _ = sphere_cap(120)
    problem, settings = problem_of(x, num_kernels=8, restarts=1, solver="autograd")
    model = problem.model(problem.theta0[0])
    module = tml.AutogradFitModule(problem, models=model, precondition=False)
    assert module.models[0] is model
    _fit_quietly(module, problem, settings, max_epochs=settings.max_iter)
    theta_ref, hist_ref = autograd.fit(problem, replace(settings, precondition=False))
    assert module.history().converged and module.history().iterations == hist_ref.iterations
    torch.testing.assert_close(model.theta.detach(), theta_ref[0], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- DDP
@pytest.mark.xdist_group("ddp")   # one DDP run at a time: each starts 2 processes
@pytest.mark.integration
def test_two_process_ddp_fits_the_plane(tmp_path):
    out = tmp_path / "ddp.json"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    script = Path(__file__).with_name("ddp_fit_script.py")
    proc = subprocess.run([sys.executable, str(script), str(out)], timeout=300, env=env,
                          cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # no process aborted at exit with its gloo group alive (ReleaseProcessGroup)
    assert "terminate called" not in proc.stderr
    result = json.loads(out.read_text())
    assert result["median_sine"] < 1e-2 and result["max_sine"] < 5e-2
    assert result["epochs"] > 0 and result["theta_norm"] > 0
    assert result["best"] == min(range(len(result["final_objective"])),
                                 key=result["final_objective"].__getitem__)
    # the other process trained the very same Θ
    other = json.loads((tmp_path / "ddp.json.rank1").read_text())
    assert other["theta"] == result["theta"]
    # and it is the Θ of one process (full batches: each rank's share of the edges, the
    # gradients and the line search's values summed over ranks)
    sys.path.insert(0, str(script.parent))
    from ddp_fit_script import FIT, planted_cap

    one = fit_manifold(planted_cap(100)[0], d=2, num_kernels=6, **FIT)
    theta = torch.tensor(result["theta"], dtype=torch.float64).view_as(one.theta)
    assert result["epochs"] == one.meta["fit"]["iterations"] and result["converged"]
    assert result["best"] == one.meta["fit"]["best"]
    # the objective to 1e-10 and Θ to 1e-6 of its size (measured 6e-12 and 3.3e-8: the two
    # processes sum the edges in another order; train.py on arm3: test_train_autograd.py)
    assert result["final_objective"][result["best"]] == pytest.approx(
        one.meta["fit"]["objective"][one.meta["fit"]["best"]][-1], rel=1e-10)
    torch.testing.assert_close(theta, one.theta.detach(), rtol=0,
                               atol=1e-6 * float(one.theta.detach().abs().max()))


@pytest.mark.xdist_group("ddp")   # one DDP run at a time: each starts 2 processes
@pytest.mark.integration
def test_two_process_ddp_spawn_returns_the_trained_theta(tmp_path):
    # ddp_spawn trains in child processes; Θ and the history come back through the state dict
    out = tmp_path / "spawn.json"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    script = Path(__file__).with_name("ddp_fit_script.py")
    proc = subprocess.run([sys.executable, str(script), str(out), "ddp_spawn"], timeout=300,
                          env=env, cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # no process aborted at exit with its gloo group alive (ReleaseProcessGroup)
    assert "terminate called" not in proc.stderr
    result = json.loads(out.read_text())
    assert result["median_sine"] < 1e-2 and result["epochs"] > 0
    assert len(result["final_objective"]) == 3


def test_module_pickles_with_its_preconditioned_models():
    """ddp_spawn pickles the module; torch cannot pickle parametrised modules as they are."""
    import pickle

    x, _ = cylinder(80)
    problem, _ = problem_of(x, num_kernels=6, solver="autograd")
    module = tml.AutogradFitModule(problem)
    tml.set_theta(module.models[0], problem.theta0[1])
    back = pickle.loads(pickle.dumps(module))
    assert [n for n, _ in back.named_parameters()] == [n for n, _ in module.named_parameters()]
    torch.testing.assert_close(back.theta, module.theta, rtol=0, atol=0)
    orig = module.models[0].parametrizations.theta.original
    torch.testing.assert_close(back.models[0].parametrizations.theta.original, orig, rtol=0,
                               atol=0)
    assert module.models[0].theta.shape == problem.theta0.shape[1:]    # the original unchanged
