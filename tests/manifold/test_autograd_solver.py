"""The registered solvers, plain and inside Lightning, on planted manifolds.

Planted cases (known tangent planes): a tilted plane z = 0.3x − 0.2y, a cylinder patch and a
sphere cap (polar angle < 60°: a whole sphere has no smooth global 2-frame, hairy ball). Both
solvers, ALS and autograd (minibatch E-step + Adam), must find the true planes and agree with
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
from torchmanifold.manifold.fit import FitSettings, prepare_fit, run_solver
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
    problem, settings = problem_of(x, num_kernels=8, max_iter=30, tol=0.0, solver="autograd",
                                   batch_size=128)
    module = tml.ManifoldFitModule(problem)
    trainer = _fit_quietly(module, problem, settings, max_epochs=30)
    hist = module.history()
    obj = torch.tensor(hist.objective, dtype=torch.float64)
    assert obj.shape == (3, 30) and hist.iterations == 30 and not hist.converged
    assert torch.isfinite(obj).all()
    assert hist.best == int(obj[:, -1].argmin())
    assert obj[:, -1].max() < 0.05 * obj[:, 0].min()          # it did learn
    # the history's last entry is the objective at the returned Θ (with the ε it was balanced
    # with; a fresh E-step and gauge step there can only lower it, and only a little)
    _, total, data = module.full_objective()
    assert (total <= obj[:, -1] * (1 + 1e-12)).all()
    torch.testing.assert_close(total, obj[:, -1], rtol=1e-3, atol=0)
    assert hist.error == pytest.approx(float(data[hist.best]) / problem.objective.scale, rel=1e-3)
    # the kept Θ, evaluated afresh by ALS's E-step, has the smallest objective of all restarts
    fresh = als.als_start(module.fitted_theta(), problem.objective, settings.lam).total
    best = als.als_start(module.best_theta()[None], problem.objective, settings.lam).total
    torch.testing.assert_close(best[0], fresh.min(), rtol=1e-12, atol=0)
    torch.testing.assert_close(best[0], obj[:, -1].min(), rtol=1e-3, atol=0)
    # what train.py sees through Lightning's logging
    metrics = trainer.callback_metrics
    for r in range(3):
        assert float(metrics[f"train/objective_restart{r}"]) == pytest.approx(float(obj[r, -1]))
    assert float(metrics["train/objective_best"]) == pytest.approx(float(obj[:, -1].min()))
    assert float(metrics["train/error"]) == pytest.approx(hist.error)


@pytest.mark.parametrize("solver, extra", [("als", {}), ("autograd", {"batch_size": 100})])
def test_each_solver_gives_the_same_theta_plain_and_under_lightning(solver, extra):
    """One stopping rule per solver, one result, whichever entry point."""
    x, _ = sphere_cap(150)
    problem, settings = problem_of(x, num_kernels=8, max_iter=40, solver=solver, **extra)
    theta_ref, ref = run_solver(problem)[:2]
    theta, hist = run_solver(problem, trainer_kwargs={})[:2]
    obj = torch.tensor(hist.objective, dtype=torch.float64)
    assert obj.shape == (3, hist.iterations) and hist.iterations > 5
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
                                   solver="autograd")
    module = tml.ManifoldFitModule(problem)
    _fit_quietly(module, problem, settings, max_epochs=5)
    hist = module.history()
    assert hist.iterations == 5 and len(hist.objective[0]) == 5
    assert all(math.isfinite(v) for row in hist.objective for v in row)
    # and a state dict of the grown module loads into a fresh one (the ddp_spawn round trip)
    fresh = tml.ManifoldFitModule(problem)
    fresh.load_state_dict(module.state_dict())
    assert fresh.history() == hist
    # the trainer's max_epochs wins over settings.max_iter
    _, hist2, ran = tml.fit_with_trainer(problem, settings, trainer_kwargs={"max_epochs": 3})
    assert hist2.iterations == 3 and ran.max_iter == 3
    _, hist3, _ = tml.fit_with_trainer(problem, settings, tml.default_trainer(4))
    assert hist3.iterations == 4


def test_stops_at_tolerance():
    x, _ = plane(80)
    problem, settings = problem_of(x, num_kernels=6, max_iter=200, tol=1e-2, solver="autograd")
    _, hist = autograd.fit(problem, settings)
    assert hist.converged and 5 < hist.iterations < 200
    assert len(hist.objective[0]) == hist.iterations
    # the rule: over the last `patience` epochs every restart's best fell by <= tol·patience
    obj = torch.tensor(hist.objective, dtype=torch.float64)
    p = settings.patience
    assert bool((obj[:, -1 - p] - obj[:, -1] <= settings.tol * p * obj[:, -1 - p]).all())
    assert not autograd.converged(obj[:, :-1], settings.tol, p)       # not one epoch earlier


def test_gauge_step_speeds_up_autograd():
    # measured at 40 epochs: 0.179 with the gauge step, 0.521 without
    x, _ = sphere_cap(150)
    problem, settings = problem_of(x, num_kernels=8, max_iter=40, tol=0.0, solver="autograd")
    finals = {}
    for gauge in (True, False):
        _, hist = autograd.fit(problem, replace(settings, gauge_step=gauge))
        finals[gauge] = min(row[-1] for row in hist.objective)
    assert finals[True] < 0.6 * finals[False]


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
        tml.ManifoldFitModule(problem.objective, problem.theta0[:, :, :1], settings)
    with pytest.raises(ValueError, match="solver"):
        tml.ManifoldFitModule(problem, settings=replace(settings, solver="sgd"))
    with pytest.raises(ValueError, match="problem"):
        tml.ManifoldFitModule(problem.objective)


def test_whitening_leaves_the_model_unchanged():
    x, _ = cylinder(100)
    problem, settings = problem_of(x, num_kernels=8, solver="autograd")
    plain = tml.ManifoldFitModule(problem, precondition=False)
    white = tml.ManifoldFitModule(problem)
    torch.testing.assert_close(white.theta.detach(), problem.theta0, rtol=1e-7, atol=1e-9)
    idx = torch.arange(0, problem.objective.num_edges, 3)
    torch.testing.assert_close(white.batch_loss(idx), plain.batch_loss(idx), rtol=1e-7, atol=0)
    torch.testing.assert_close(white.full_objective()[1], plain.full_objective()[1],
                               rtol=1e-7, atol=0)
    # whitened: the features' second moment is the identity but for the ridge's damping of its
    # tiniest directions
    f = white.features_white
    moments = torch.linalg.eigvalsh(f.T @ f / f.shape[0])
    assert moments.max() < 1 + 1e-9 and (moments > 0.99).sum() >= 6


# ---------------------------------------------------------------------- DDP
def test_two_process_ddp_fits_the_plane(tmp_path):
    out = tmp_path / "ddp.json"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    script = Path(__file__).with_name("ddp_fit_script.py")
    proc = subprocess.run([sys.executable, str(script), str(out)], timeout=300, env=env,
                          cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["median_sine"] < 1e-3 and result["max_sine"] < 1e-2
    assert result["epochs"] > 0 and result["theta_norm"] > 0
    assert result["best"] == min(range(len(result["final_objective"])),
                                 key=result["final_objective"].__getitem__)
    # the other process trained the very same Θ
    other = json.loads((tmp_path / "ddp.json.rank1").read_text())
    assert other["theta"] == result["theta"]
    # and it is the Θ of one process (full batches: each rank's share of the edges, the
    # gradients and the line search's values summed over ranks)
    sys.path.insert(0, str(script.parent))
    from ddp_fit_script import FIT, planted_plane

    one = fit_manifold(planted_plane(100)[0], d=2, num_kernels=6, **FIT)
    theta = torch.tensor(result["theta"], dtype=torch.float64).view_as(one.theta)
    assert result["epochs"] == one.meta["fit"]["iterations"] and result["converged"]
    torch.testing.assert_close(theta, one.theta, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_two_process_ddp_spawn_returns_the_trained_theta(tmp_path):
    # ddp_spawn trains in child processes; Θ and the history come back through the state dict
    out = tmp_path / "spawn.json"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    script = Path(__file__).with_name("ddp_fit_script.py")
    proc = subprocess.run([sys.executable, str(script), str(out), "ddp_spawn"], timeout=300,
                          env=env, cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["median_sine"] < 1e-3 and result["epochs"] > 0
    assert len(result["final_objective"]) == 3
