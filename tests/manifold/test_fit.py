import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold import newton
from torchmanifold.manifold import objective as obj
from torchmanifold.manifold.evaluation import local_pca_basis, subspace_sine
from torchmanifold.manifold.fit import prepare_graph
from torchmanifold.skills.oracle import solution_tangent


def plane(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    uv = torch.rand(n, 2, generator=g, dtype=torch.float64)
    pts = torch.cat([uv, (0.3 * uv[:, :1] - 0.2 * uv[:, 1:])], dim=1)
    normal = torch.tensor([0.3, -0.2, -1.0], dtype=torch.float64)
    return pts, (normal / normal.norm()).expand(n, 3)


def cylinder(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(n, generator=g, dtype=torch.float64) * torch.pi / 2
    z = torch.rand(n, generator=g, dtype=torch.float64)
    pts = torch.stack([torch.cos(a), torch.sin(a), z], dim=1)
    return pts, torch.stack([torch.cos(a), torch.sin(a), torch.zeros_like(a)], dim=1)


def sphere_cap(n, seed=0):
    # a cap (polar angle < 60°): a whole sphere has no smooth global 2-frame (hairy ball)
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(6 * n, 3, generator=g, dtype=torch.float64)
    pts = pts / pts.norm(dim=1, keepdim=True)
    pts = pts[pts[:, 2] > 0.5][:n]
    return pts, pts


def normal_sine(model, x, normal):
    with torch.no_grad():
        q = model.orthonormal_basis(x)
    return (normal[:, None, :] @ q).norm(dim=-1).squeeze(-1)


@pytest.mark.parametrize("surface, bound", [(plane, 1e-6), (cylinder, 0.02), (sphere_cap, 0.02)])
def test_planted_tangent_spaces(surface, bound):
    x, _ = surface(300, seed=0)
    xt, nt = surface(200, seed=1)
    model = tm.fit_manifold(x, d=2, num_kernels=10, seed=0)
    sine = normal_sine(model, xt, nt)
    assert float(sine.median()) < bound
    assert model.meta["fit"]["error"] < 1e-2


def test_als_objective_never_increases_and_keeps_best_restart():
    x, _ = cylinder(200)
    model = tm.fit_manifold(x, d=2, num_kernels=8, restarts=3, max_iter=60, tol=0.0)
    hist = model.meta["fit"]["objective"]
    assert len(hist) == 3 and all(len(h) == 60 for h in hist)
    for h in hist:
        assert all(b <= a * (1 + 1e-12) for a, b in zip(h, h[1:]))
    finals = [h[-1] for h in hist]
    assert model.meta["fit"]["best"] == finals.index(min(finals))


def test_closed_form_steps_are_exact_minimisers():
    x, _ = sphere_cap(120)
    states, graph = prepare_graph(x)
    centres, sigma = tm.manifold.fit.init_features(states, 6, 0)
    problem = obj.build_problem(states, graph.edges, centres, sigma)
    g = torch.Generator().manual_seed(0)
    theta = obj.random_theta(2, 3, 2, 6, dtype=torch.float64, device="cpu", generator=g)
    lam = 1e-3
    eps, data = obj.e_step(theta, problem.features, problem.deltas, lam)
    # data term from the Gram identity equals the explicit residual
    h = obj.tangents(theta, problem.features)
    resid = (h @ eps[..., None]).squeeze(-1) - problem.deltas
    assert torch.allclose(data, resid.pow(2).sum((1, 2)), rtol=1e-9)

    def total(th, ep):
        hh = obj.tangents(th, problem.features)
        r = (hh @ ep[..., None]).squeeze(-1) - problem.deltas
        return r.pow(2).sum((1, 2)) + obj.regulariser(th, ep, problem.smooth, lam)

    base = total(theta, eps)
    for _ in range(5):   # perturbing ε or Θ away from their closed-form minimisers costs
        assert bool((total(theta, eps + 1e-3 * torch.randn_like(eps)) > base).all())
        new_theta = obj.theta_step(problem, eps, lam)
        assert bool((total(new_theta + 1e-3 * torch.randn_like(new_theta), eps)
                     > total(new_theta, eps)).all())
    # the gauge step keeps the data term and lowers the regulariser
    th2, ep2 = obj.rebalance(theta, eps, problem.smooth)
    h2 = obj.tangents(th2, problem.features)
    assert torch.allclose((h2 @ ep2[..., None]).squeeze(-1), (h @ eps[..., None]).squeeze(-1), atol=1e-9)
    assert bool((obj.regulariser(th2, ep2, problem.smooth, lam)
                 <= obj.regulariser(theta, eps, problem.smooth, lam) + 1e-12).all())


def test_float32_fit():
    """float32 data: fitted in float64, returned in float32, the same model as a float64 fit of
    the same (rounded) points."""
    x, _ = plane(150)
    x32 = x.float()
    model = tm.fit_manifold(x32, d=2, num_kernels=6)
    ref = tm.fit_manifold(x32.double(), d=2, num_kernels=6)
    for name in ("theta", "centres", "sigma", "anchors"):
        assert getattr(model, name).dtype == torch.float32, name
        torch.testing.assert_close(getattr(model, name), getattr(ref, name).float(), rtol=0,
                                   atol=0)
    assert model.meta["fit"]["objective"] == ref.meta["fit"]["objective"]
    xt, nt = plane(50, seed=2)
    with torch.no_grad():
        basis = model(xt.float())
        assert basis.dtype == torch.float32
        torch.testing.assert_close(basis, ref(xt).float(), rtol=1e-5, atol=1e-6)
    assert float(normal_sine(model, xt.float(), nt.float()).median()) < 1e-3


def test_float32_kuka_fit_runs_in_float64():
    """float32 data are fitted in float64 (in float32 the smoothness matrix lost its positive
    semi-definiteness on kuka_tray and the gauge step diverged) and returned in float32."""
    data = tm.load_skill("kuka_tray").dataset(100, seed=0, progress=False)
    q32 = data.q.float()
    model = tm.fit_manifold(q32, d=4, num_kernels=20, seed=0)
    fit = model.meta["fit"]
    assert model.theta.dtype == torch.float32 and model.anchors.dtype == torch.float32
    assert all(0.0 <= r[-1] < float("inf") for r in fit["objective"])
    assert fit["converged"] and fit["error"] < 1e-3
    same = tm.fit_manifold(q32.double(), d=4, num_kernels=20, seed=0)
    assert torch.equal(model.theta, same.theta.float())


def test_arm3_tangents_beat_local_pca(arm3_data):
    skill, grid, data = arm3_data
    train = {tuple(v) for v in data.x.tolist()}
    held = torch.tensor([i for i, v in enumerate(grid.x.tolist()) if tuple(v) not in train])
    q, x = grid.q[held], grid.x[held]
    truth = solution_tangent(q, x, skill._cost, skill._task)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    with torch.no_grad():
        ours = float(subspace_sine(model(q), truth).median())
    pca = float(subspace_sine(local_pca_basis(data.q, q, d=2, k=6), truth).median())
    assert ours <= pca
    assert ours < 0.01


@pytest.mark.parametrize("kwargs, match", [
    (dict(d=3), "d: expected"),
    (dict(d=0), "d: expected"),
    (dict(num_kernels=500), "num_kernels"),
    (dict(num_kernels=1), "num_kernels"),
    (dict(solver="sgd"), "solver"),
    (dict(restarts=0), "restarts"),
    (dict(lam=0.0), "lam"),
    (dict(space="joint"), "space"),
])
def test_bad_arguments(kwargs, match):
    x, _ = plane(50)
    args = dict(d=2, num_kernels=5)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        tm.fit_manifold(x, **args)


@pytest.mark.parametrize("data, match", [
    (torch.zeros(0, 3, dtype=torch.float64), "at least"),
    (torch.tensor([[0.0, 1.0, float("inf")]] * 5, dtype=torch.float64), "NaN/Inf"),
    (torch.zeros(10, dtype=torch.float64), "shape"),
    (torch.zeros(10, 3, dtype=torch.int64), "float32 or float64"),
])
def test_bad_data(data, match):
    with pytest.raises(ValueError, match=match):
        tm.fit_manifold(data, d=2, num_kernels=3)


def test_newton_step_solves_the_schur_system():
    """The matrix-free CG step equals the dense Gauss–Newton step with ε eliminated."""
    x, _ = cylinder(40)
    states, graph = prepare_graph(x)
    centres, sigma = tm.manifold.fit.init_features(states, 3, 0)
    problem = obj.build_problem(states, graph.edges, centres, sigma)
    lam = 1e-3
    theta = obj.random_theta(2, 3, 2, 3, dtype=torch.float64, device="cpu",
                             generator=torch.Generator().manual_seed(1))
    eps, _ = obj.e_step(theta, problem.features, problem.deltas, lam)
    damping = torch.full((2,), 1e-3, dtype=torch.float64)
    step = newton.newton_step(theta, eps, problem, lam, damping, cg_iter=500, cg_tol=1e-13) - theta
    f, e = problem.features, problem.features.shape[0]
    for r in range(2):
        h = obj.tangents(theta[r:r + 1], f)[0]                           # (E, D, d)
        proj = h @ torch.linalg.inv(h.transpose(1, 2) @ h + lam * torch.eye(2)) @ h.transpose(1, 2)
        g = (eps[r][:, :, None] * f[:, None, :]).reshape(e, 6)
        reg = lam * torch.kron(torch.eye(2, dtype=torch.float64), problem.smooth)
        block = g.T @ g + reg
        block = block + damping[r] * block.diagonal().mean() * torch.eye(6, dtype=torch.float64)
        schur = torch.kron(torch.eye(3, dtype=torch.float64), block) - torch.einsum(
            "ekl,ec,ed->kcld", proj, g, g).reshape(18, 18)
        resid = (h @ eps[r][:, :, None]).squeeze(-1) - problem.deltas
        grad = resid.T @ g + theta[r].reshape(3, 6) @ reg
        dense = -torch.linalg.solve(schur, grad.reshape(-1))
        assert torch.allclose(step[r].reshape(-1), dense, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("field, value", [("batch_size", 0), ("batch_size", 1.5), ("lr", 0.0),
                                          ("lr", "fast")])
def test_fit_settings_check_the_minibatch_options(field, value):
    from torchmanifold.manifold import FitSettings

    with pytest.raises(ValueError, match=f"^{field}: expected"):
        FitSettings(d=2, num_kernels=4, **{field: value}).check()
