import copy

import pytest
import torch

import torchmanifold as tm

from .conftest import plane_model, unit_sphere_cap


def test_plane_projection_is_the_orthogonal_projection():
    model, a = plane_model()
    g = torch.Generator().manual_seed(0)
    q = torch.randn(20, 3, generator=g, dtype=torch.float64)
    res = tm.projection(model, q)
    # the plane through the anchors (the origin's plane, spanned by a)
    assert torch.allclose(res.q, q @ a @ a.T, atol=1e-9)
    assert torch.allclose(res.distance, (q - q @ a @ a.T).norm(dim=1), atol=1e-9)
    assert bool(res.converged.all())


def test_sphere_projection_is_radial(sphere_model):
    g = torch.Generator().manual_seed(1)
    on = unit_sphere_cap(30, seed=11, min_z=0.5)
    q = on * (1 + 0.15 * (2 * torch.rand(len(on), 1, generator=g, dtype=torch.float64) - 1))
    res = tm.projection(sphere_model, q)
    assert bool(res.converged.all()) and not bool(res.extrapolation.any())
    assert float((res.q - on).norm(dim=1).max()) < 5e-3
    assert torch.allclose(res.distance, (q.norm(dim=1) - 1).abs(), atol=5e-3)
    # the on-manifold path from the anchor ends at the projection
    assert torch.equal(res.path[:, -1], res.q) and torch.equal(res.path[:, 0], res.start)


def _noisy(states: torch.Tensor, n: int, noise: float = 0.1) -> torch.Tensor:
    """n random rows of states plus N(0, noise²) joint noise (seed 0)."""
    g = torch.Generator().manual_seed(0)
    i = torch.randint(0, len(states), (n,), generator=g)
    return states[i] + noise * torch.randn(n, states.shape[1], generator=g, dtype=torch.float64)


def _check_idempotent_and_on_the_oracle(model, skill, q, min_scored: int,
                                        on_device=None) -> torch.Tensor:
    """Projection converges, is idempotent, and lands on the oracle's solutions (with
    ``on_device``: computed on the test's device, equal to the CPU's); returns the RMSE against
    the oracle."""
    res = tm.projection(model, q)
    assert bool(res.converged.all())
    if on_device is not None:        # on the test's device: off the CPU, equal to the CPU's
        on_device(lambda x: tm.project(copy.deepcopy(model).to(x.device), x), q)
    again = tm.projection(model, res.q)
    # the anchor is the projection's own nearest training state, so re-projection stays put
    assert torch.allclose(again.q, res.q, atol=1e-10)
    assert bool((again.distance < 1e-3 * res.distance).all())
    sol = skill.solve(skill.task(res.q))
    keep = sol.ok & ~res.extrapolation
    assert int(keep.sum()) >= min_scored
    rmse = (res.q - sol.q)[keep].pow(2).mean().sqrt()
    assert float(rmse) < 0.01
    return rmse


def test_projection_is_idempotent_and_matches_the_oracle(arm3_data, on_device):
    skill, grid, train = arm3_data
    model = tm.fit_manifold(train, d=2, num_kernels=10, seed=0)
    q = _noisy(grid.q, 40)
    rmse = _check_idempotent_and_on_the_oracle(model, skill, q, min_scored=35,
                                               on_device=on_device)
    # projecting brings states far closer to the oracle's manifold than they were
    before = (q - skill.solve(skill.task(q)).q).pow(2).mean().sqrt()
    assert float(rmse) < 0.1 * float(before)
    # manifold distance: 0 on the data, the projection distance elsewhere
    res = tm.projection(model, q)
    assert float(tm.manifold_distance(model, train.q[:10]).max()) < 1e-12
    assert torch.allclose(tm.manifold_distance(model, q), res.distance)
    assert torch.equal(tm.project(model, q), res.q)


def test_batched_equals_one_by_one_and_given_starts(sphere_model):
    q = unit_sphere_cap(6, seed=12, min_z=0.5) * 1.1
    batch = tm.projection(sphere_model, q)
    for i in range(6):
        one = tm.projection(sphere_model, q[i])
        assert torch.allclose(one.q[0], batch.q[i], atol=1e-12)
    # from a given on-manifold start (the last tracked state) rather than the nearest anchor
    res = tm.projection(sphere_model, q, start=batch.q)
    assert torch.allclose(res.q, batch.q, atol=1e-6)


def test_float32(sphere_model):
    q = unit_sphere_cap(5, seed=13, min_z=0.5) * 1.1
    r64 = tm.projection(sphere_model, q)
    model32 = copy.deepcopy(sphere_model).float()        # a copy: the fixture is shared
    r32 = tm.projection(model32, q.float())
    assert sphere_model.centres.dtype == torch.float64
    assert r32.q.dtype == torch.float32 and bool(r32.converged.all())
    assert torch.allclose(r32.q.double(), r64.q, atol=1e-4)


def test_centre_distance_is_the_nearest_rbf_centre(sphere_model):
    q = unit_sphere_cap(5, seed=14) * 1.3
    expected = torch.cdist(q, sphere_model.centres).min(dim=1).values
    assert torch.allclose(tm.centre_distance(sphere_model, q), expected, atol=1e-10)


@pytest.mark.parametrize("kwargs, match", [
    ({"q": torch.zeros(2, 4, dtype=torch.float64)}, "q: expected shape"),
    ({"q": torch.full((2, 3), float("nan"), dtype=torch.float64)}, "q: expected finite"),
    ({"start": torch.zeros(3, 3, dtype=torch.float64)}, "start: expected 2 states"),
    ({"step": 0.0}, "step"),
    ({"num_points": 1}, "num_points"),
])
def test_bad_input_is_rejected(kwargs, match):
    model, _ = plane_model()
    args = {"q": torch.ones(2, 3, dtype=torch.float64)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        tm.projection(model, **args)


def test_kuka_projection_is_idempotent_and_matches_the_oracle(on_device):
    # d = 3: the dimension of kuka_tray's solution set (one optimum per 3-D position)
    skill = tm.load_skill("kuka_tray")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=3, num_kernels=20, seed=0)
    _check_idempotent_and_on_the_oracle(model, skill, _noisy(data.q, 30), min_scored=25,
                                        on_device=on_device)


def test_anchor_spacing_is_the_median_nearest_neighbour_distance():
    from torchmanifold.planning.support import anchor_spacing

    model, _ = plane_model()
    d = torch.cdist(model.anchors, model.anchors)
    d.fill_diagonal_(float("inf"))
    expected = float(d.min(1).values.median())
    assert anchor_spacing(model) == pytest.approx(expected)
    assert anchor_spacing(model) == pytest.approx(expected)            # cached
    model.anchors.mul_(2.0)                    # new anchors in place: the cache sees it
    assert anchor_spacing(model) == pytest.approx(2.0 * expected)


def test_bound_holds_the_projection_to_the_data(sphere_model):
    from torchmanifold.planning.support import anchor_spacing

    # the model knows the cap z > 0.2; the closest sphere point of the first query is at
    # z = −0.6, far beyond it, the second's inside it
    far = torch.tensor([[0.8, 0.0, -0.6], [0.3, 0.2, 0.93]], dtype=torch.float64)
    q = far * 1.2
    free = tm.projection(sphere_model, q, num_points=16)
    held = tm.projection(sphere_model, q, num_points=16, bound=1.0)
    assert held.bounded.tolist() == [True, False]
    assert free.bounded is None
    # in the data: the same closest point; beyond it: a point of the path towards it, on the
    # sphere and within one spacing of a training state
    assert torch.allclose(held.q[1], free.q[1])
    gap = torch.cdist(held.q[:1], sphere_model.anchors).min()
    assert float(gap) <= anchor_spacing(sphere_model) + 1e-12
    assert abs(float(held.q[0].norm()) - 1.0) < 1e-2
    assert float(held.q[0, 2]) > 0.1 and float(free.q[0, 2]) < -0.3
    assert any(torch.allclose(held.q[0], w) for w in free.path[0])
    assert torch.allclose(held.distance, (q - held.q).norm(dim=-1))
    with pytest.raises(ValueError, match="bound"):
        tm.projection(sphere_model, q, bound=0.0)
