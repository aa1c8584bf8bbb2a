"""The projection's Newton step at the end against the paper's step (``newton=False``)."""
import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold.limits import JointLimits
from torchmanifold.planning.frames import TangentField, tangent_bases
from torchmanifold.planning.projection_path import newton_pull

from .conftest import plane_model


def _targets(model, n, seed, size=0.15):
    g = torch.Generator().manual_seed(seed)
    i = torch.randint(0, len(model.anchors), (n,), generator=g)
    return model.anchors[i] + size * torch.randn(n, model.dim, generator=g, dtype=torch.float64)


def test_one_newton_move_on_the_sphere_lands_much_closer_than_the_paper_step(sphere_model):
    """Planted: the closest point of the unit sphere to q is q/|q|. From an on-manifold x a
    tangential move along the learnt sphere, retracted radially, lands at the closest point to
    second order with the turn of the tangent space, and only to first order without it."""
    g = torch.Generator().manual_seed(2)
    x = sphere_model.anchors[torch.randint(0, len(sphere_model.anchors), (64,), generator=g)]
    x = x / x.norm(dim=-1, keepdim=True)
    tangent = torch.randn(64, 3, generator=g, dtype=torch.float64)
    tangent = tangent - (tangent * x).sum(-1, keepdim=True) * x
    radial = 1.0 + 0.3 * (torch.rand(64, 1, generator=g, dtype=torch.float64) - 0.5)
    q = (x + 0.1 * tangent / tangent.norm(dim=-1, keepdim=True)) * radial   # off the sphere
    field = TangentField(sphere_model, q.dtype, q.device)
    u = tangent_bases(field, x)
    paper = (u @ (u.transpose(-1, -2) @ (q - x)[..., None]))[..., 0]
    newton = newton_pull(field, x, q)
    truth = q / q.norm(dim=-1, keepdim=True)

    def miss(move):
        y = x + move
        return (y / y.norm(dim=-1, keepdim=True) - truth).norm(dim=-1)
    # the learnt field is the unit sphere's only to ~1e-3, which bounds the Newton move's miss
    assert float(miss(newton).median()) < 0.15 * float(miss(paper).median())
    assert float(miss(newton).max()) < 0.5 * float(miss(paper).max())


def test_on_a_plane_the_newton_move_is_the_paper_step():
    """Planted: the tangent space of a plane does not turn, so both moves are P(q − x)."""
    model, a = plane_model()
    x = model.anchors[:10]
    q = x + torch.randn(10, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    move = newton_pull(TangentField(model, q.dtype, q.device), x, q)
    torch.testing.assert_close(move, (q - x) @ a @ a.T, atol=1e-12, rtol=0)


@pytest.mark.parametrize("given_start", [False, True])
def test_newton_projection_equals_the_paper_iteration_in_fewer_iterations(sphere_model,
                                                                         given_start):
    q = _targets(sphere_model, 200, seed=3)
    start = tm.projection(sphere_model, q).q if given_start else None
    if given_start:
        q = q + 0.1 * torch.randn(q.shape, generator=torch.Generator().manual_seed(4),
                                  dtype=torch.float64)
    fast = tm.projection(sphere_model, q, start)
    slow = tm.projection(sphere_model, q, start, newton=False)
    assert bool(fast.converged.all()) and bool(slow.converged.all())
    torch.testing.assert_close(fast.q, slow.q, atol=1e-8, rtol=0)
    torch.testing.assert_close(fast.path, slow.path, atol=1e-8, rtol=0)
    assert torch.equal(fast.start, slow.start)
    assert fast.iterations.double().mean() < 0.75 * slow.iterations.double().mean()
    # the exact closest point of the unit sphere, to the learnt field's accuracy (worse near
    # the cap's rim, where it extrapolates)
    miss = (fast.q - q / q.norm(dim=-1, keepdim=True)).norm(dim=-1)
    assert float(miss.quantile(0.9)) < 5e-3


def test_newton_setting_is_checked():
    with pytest.raises(ValueError, match="newton"):
        tm.ProjectionSettings(newton=1)


def test_a_wide_batch_equals_small_batches(sphere_model):
    """From WIDE_MIN_ROWS segments on, the iteration runs with the rows last
    (:data:`torchmanifold._layout.COLS`, :func:`torchmanifold.planning.layout.layout_for`): the same projections as batches below it."""
    from torchmanifold.planning.layout import WIDE_MIN_ROWS

    n = 2 * WIDE_MIN_ROWS // 5 + 1                   # > WIDE_MIN_ROWS segments of 5
    q = _targets(sphere_model, n, seed=6)
    whole = tm.projection(sphere_model, q)
    parts = [tm.projection(sphere_model, q[i:i + 50]) for i in range(0, n, 50)]
    for name in ("q", "path", "start"):
        torch.testing.assert_close(getattr(whole, name),
                                   torch.cat([getattr(p, name) for p in parts]),
                                   atol=1e-10, rtol=0)
    assert torch.equal(whole.converged, torch.cat([p.converged for p in parts]))
    assert bool(whole.converged.all())


def test_free_queries_do_not_depend_on_a_bounded_one_in_their_batch(sphere_model):
    """A query whose path presses on a joint limit sends its batch through the bounded
    iteration; the queries with nothing on a bound keep their Newton moves there, so they
    project as in a batch of their own."""
    a = sphere_model.anchors
    upper = a.max(0).values + 1e-3
    upper[0] = a[:, 0].quantile(0.8)
    keep = (a <= upper).all(-1)
    model = tm.TangentSpaceModel(sphere_model.centres, sphere_model.sigma, 2, a[keep],
                                 theta=sphere_model.theta.detach(),
                                 mean_edge_length=sphere_model.mean_edge_length,
                                 lower=a.min(0).values - 1e-3, upper=upper)
    free = _targets(model, 40, seed=7, size=0.05)
    alone = tm.projection(model, free)
    limits = JointLimits.of(model, free)
    untouched = ~limits.at(alone.path).flatten(1).any(-1)
    free, alone_q, alone_path = free[untouched], alone.q[untouched], alone.path[untouched]
    assert len(free) >= 30
    # a state of the unit sphere past the bound: its closest point lies on the bound
    beyond = model.anchors[model.anchors[:, 0].argmax()][None].clone()
    beyond[0, 0] = 0.75
    beyond = beyond / beyond.norm()
    mixed = tm.projection(model, torch.cat([free, beyond]))
    assert bool(mixed.at_limit[-1])
    torch.testing.assert_close(mixed.q[:-1], alone_q, atol=1e-12, rtol=0)
    torch.testing.assert_close(mixed.path[:-1], alone_path, atol=1e-12, rtol=0)


def test_newton_move_of_a_wide_batch_equals_small_batches(sphere_model):
    from torchmanifold.planning.layout import WIDE_MIN_ROWS

    q = _targets(sphere_model, WIDE_MIN_ROWS + 100, seed=8)
    x = tm.projection(sphere_model, q[:1]).start.expand(len(q), -1).contiguous()
    field = TangentField(sphere_model, q.dtype, q.device)
    whole = newton_pull(field, x, q)
    parts = torch.cat([newton_pull(field, x[i:i + 100], q[i:i + 100])
                       for i in range(0, len(q), 100)])
    torch.testing.assert_close(whole, parts, atol=1e-13, rtol=0)
