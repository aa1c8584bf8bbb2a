"""Every solver on the device of its inputs, without host reads in its iterations.

A CPU run cannot transfer anything, so the solvers' accelerator policy is forced on the CPU
(:func:`torchmanifold.planning.batch.sync_free`, behind the ``host_syncs`` fixture) and the
operations that read a tensor on the host are counted: the count may grow by at most one per
extra iteration (its convergence check). The sync-free paths must give the CPU's results. The
``device`` fixture runs the same queries on CUDA when there is a GPU.
"""
import copy

import pytest
import torch

import torchmanifold as tm

from .conftest import plane_model


def _queries(model, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    i = torch.randint(0, len(model.anchors), (n,), generator=g)
    j = (i + 1 + torch.randint(0, len(model.anchors) - 1, (n,), generator=g)) % len(model.anchors)
    return model.anchors[i], model.anchors[j]


def _bounded_sphere(sphere_model):
    """The sphere cap with a joint limit that the paths between its anchors press on."""
    model = tm.TangentSpaceModel(sphere_model.centres, sphere_model.sigma, 2,
                                 sphere_model.anchors, theta=sphere_model.theta.detach(),
                                 mean_edge_length=sphere_model.mean_edge_length)
    a = model.anchors
    lower = a.min(0).values - 1e-3
    upper = a.max(0).values + 1e-3
    upper[0] = a[:, 0].quantile(0.8)
    keep = (a <= upper).all(-1)
    model = tm.TangentSpaceModel(model.centres, model.sigma, 2, a[keep],
                                 theta=model.theta.detach(),
                                 mean_edge_length=model.mean_edge_length,
                                 lower=lower, upper=upper)
    return model


def _at_bound_queries(model, n):
    """Pairs of anchors near the upper bound of joint 0, far apart: the great circle between
    them bulges past x = const, so their paths press on the bound."""
    a = model.anchors
    near = a[(a[:, 0] - model.upper[0]).abs().argsort()[:4 * n]]
    near = near[near[:, 1].argsort()]
    return near[:n], near[-n:]


def _reads(host_syncs, fn, **kw):
    with host_syncs() as s:
        out = fn(**kw)
    return s.total, out


@pytest.mark.parametrize("bounded", [False, True])
def test_geodesic_iterations_read_the_host_once(host_syncs, sphere_model, bounded):
    model = _bounded_sphere(sphere_model) if bounded else sphere_model
    start, goal = _at_bound_queries(model, 6) if bounded else _queries(model, 6)

    def run(max_iter):
        return tm.geodesic(model, start, goal, max_iter=max_iter, tol=1e-300,
                           init="straight")
    few, _ = _reads(host_syncs, run, max_iter=2)
    many, res = _reads(host_syncs, run, max_iter=7)
    assert many - few <= 5, (few, many)
    assert not res.converged.any()                     # all iterations ran
    if bounded:
        assert res.at_limit.any()                      # the limits' branch was exercised
    ref = run(7)                                       # the CPU's own branches
    torch.testing.assert_close(res.path, ref.path, atol=1e-10, rtol=0)


def test_algorithm1_steps_read_the_host_once(host_syncs, sphere_model):
    model = _bounded_sphere(sphere_model)
    start, goal = _at_bound_queries(model, 6)

    def run(steps):
        return tm.geodesic(model, start, goal, max_iter=0, max_init_steps=steps)
    few, _ = _reads(host_syncs, run, steps=2)
    many, res = _reads(host_syncs, run, steps=6)
    assert many - few <= 4, (few, many)
    torch.testing.assert_close(res.path, run(6).path, atol=1e-10, rtol=0)


@pytest.mark.parametrize("bounded", [False, True])
def test_projection_iterations_read_the_host_once(host_syncs, sphere_model, bounded):
    model = _bounded_sphere(sphere_model) if bounded else sphere_model
    start, _ = _at_bound_queries(_bounded_sphere(sphere_model), 8)
    q = start + torch.tensor([0.3, 0.0, 0.0], dtype=torch.float64)      # beyond the bound

    def run(max_iter):
        return tm.projection(model, q, start, max_iter=max_iter, tol=1e-300)
    few, _ = _reads(host_syncs, run, max_iter=2)
    many, res = _reads(host_syncs, run, max_iter=7)
    # a bounded projection runs both active-set strategies: two loops
    assert many - few <= (10 if bounded else 5), (few, many)
    if bounded:
        assert res.at_limit.any()
    torch.testing.assert_close(res.q, run(7).q, atol=1e-10, rtol=0)


def test_host_sync_counter_sees_a_read_per_iteration(host_syncs):
    """The counter is not blind: a loop that reads the host every iteration is caught."""
    x = torch.ones(4)

    def loop(n):
        for _ in range(n):
            if bool((x > 0).any()) and x[x > 0].numel():
                pass
    few, _ = _reads(host_syncs, loop, n=2)
    many, _ = _reads(host_syncs, loop, n=7)
    assert many - few == 10


def test_plane_geodesic_on_every_device(device):
    """A planted case: on a plane the geodesic is the straight line, on every device."""
    model, a = plane_model()
    model = model.to(device)
    g = torch.Generator().manual_seed(0)
    start = (a @ torch.randn(2, 5, generator=g, dtype=torch.float64)).T.to(device)
    goal = (a @ torch.randn(2, 5, generator=g, dtype=torch.float64)).T.to(device)
    res = tm.geodesic(model, start, goal, num_points=9)
    assert res.path.device.type == device.type
    line = start[:, None] + torch.linspace(0, 1, 9, dtype=torch.float64, device=device)[
        None, :, None] * (goal - start)[:, None]
    torch.testing.assert_close(res.path, line, atol=1e-8, rtol=0)
    assert res.converged.all()


def test_controller_step_reads_the_host_once(host_syncs, sphere_model):
    """A tracking step: one host read (the perturbation check, which also catches NaN)."""
    from torchmanifold.control import ManifoldController

    model = _bounded_sphere(sphere_model)
    start, goal = _queries(model, 4, seed=2)
    ctl = ManifoldController(model)
    ctl.reset(start, goal)
    q = ctl.reference(0.3)[0]
    ref_u = ctl.step(q, 0.3, 1e-3)
    with host_syncs() as s:
        for k in range(5):
            u = ctl.step(q, 0.3, 1e-3)
    assert s.total <= 5, s.counts
    torch.testing.assert_close(u, ref_u, atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="q"):
        ctl.step(torch.full_like(q, float("nan")), 0.3, 1e-3)


def test_plane_projection_on_every_device(device):
    """A planted case: the projection onto a plane through the origin is the orthogonal one."""
    model, a = plane_model()
    g = torch.Generator().manual_seed(1)
    q = torch.randn(6, 3, generator=g, dtype=torch.float64)
    res = tm.projection(model.to(device), q.to(device))
    assert res.q.device.type == device.type
    torch.testing.assert_close(res.q.cpu(), q @ a @ a.T, atol=1e-8, rtol=0)
    bounded = tm.projection(model.to(device), q.to(device), bound=2.0)
    assert bounded.q.device.type == device.type


def test_sphere_solvers_on_cuda_equal_the_cpu(device, sphere_model):
    """The same queries on every device give the CPU's results (dtype tolerance)."""
    start, goal = _queries(sphere_model, 8, seed=5)
    ref = tm.geodesic(sphere_model, start, goal)
    moved = copy.deepcopy(sphere_model).to(device)     # (the fixture stays on the CPU)
    got = tm.geodesic(moved, start.to(device), goal.to(device))
    torch.testing.assert_close(got.path.cpu(), ref.path, atol=1e-7, rtol=0)
    assert (got.converged.cpu() == ref.converged).all()
    q = start * 1.1
    torch.testing.assert_close(tm.project(moved, q.to(device)).cpu(),
                               tm.project(sphere_model, q), atol=1e-7, rtol=0)


def test_rollout_steps_read_the_host_once(host_syncs, sphere_model):
    from torchmanifold.control import ManifoldController, rollout

    model = _bounded_sphere(sphere_model)
    start, goal = _queries(model, 3, seed=6)
    counts = []
    for dt in (0.05, 0.02):                          # 20 and 50 steps
        with host_syncs() as s:
            res = rollout(ManifoldController(model), start, goal, dt=dt)
        counts.append(s.total)
    assert counts[1] - counts[0] <= 30, counts
    assert res.reached.all()
