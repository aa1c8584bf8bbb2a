"""Piecewise fields (an interior piece and a piece per limit face) on a planted kink.

The planted set is the plane z = x up to the bound z <= 1, continued along the bound:
{(x, y, min(x, 1))}, x ∈ [−1, 2], y ∈ [−1, 1] — two half-planes meeting at a kink, the shape of
a skill whose optimum saturates a joint limit. The closest point of the union is known exactly.
"""
import warnings

import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold.fit import combine_pieces
from torchmanifold.manifold.pieces import check_layout, face_split, piece_mask, piece_of

LOWER = torch.tensor([-10.0, -10.0, -10.0], dtype=torch.float64)
UPPER = torch.tensor([10.0, 10.0, 1.0], dtype=torch.float64)


def kink_states(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = -1.0 + 3.0 * torch.rand(n, generator=g, dtype=torch.float64)
    y = -1.0 + 2.0 * torch.rand(n, generator=g, dtype=torch.float64)
    return torch.stack([x, y, x.clamp(max=1.0)], 1)


def closest(p: torch.Tensor) -> torch.Tensor:
    """The closest point of the planted set to each of (B, 3) points."""
    u = ((p[:, 0] + p[:, 2]) / 2).clamp(max=1.0)              # on the half-plane z = x <= 1
    inner = torch.stack([u, p[:, 1], u], 1)
    face = torch.stack([p[:, 0].clamp(min=1.0), p[:, 1], torch.ones_like(u)], 1)   # z = 1, x >= 1
    take = (face - p).norm(dim=1) < (inner - p).norm(dim=1)
    return torch.where(take[:, None], face, inner)


def fit(q, faces="auto", **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", tm.manifold.limits.JointLimitWarning)
        return tm.fit_manifold(q, 2, 10, lower=LOWER, upper=UPPER, seed=0, faces=faces, **kw)


@pytest.fixture(scope="module")
def fitted():
    q = kink_states(240, 0)
    g = torch.Generator().manual_seed(1)
    inside = q[(q[:, 0] > -0.7) & (q[:, 0] < 1.7) & (q[:, 1].abs() < 0.7)][:40]
    states = inside + 0.05 * torch.randn(inside.shape, generator=g, dtype=torch.float64)
    return q, fit(q), fit(q, faces=False), states


def test_the_fit_finds_the_face(fitted):
    q, model, single, _ = fitted
    on_face = int((q[:, 2] >= 1.0 - 1e-6).sum())
    assert model.piecewise and not single.piecewise
    assert model.piece_sides.tolist() == [[0, 0, 1]]
    assert model.num_kernels == 20 and model.kernel_piece.tolist() == [-1] * 10 + [0] * 10
    pieces = model.meta["pieces"]
    assert [p["states"] for p in pieces] == [q.shape[0] - on_face, on_face]
    assert pieces[1]["sides"] == [0, 0, 1] and pieces[1]["joints"] == {"q2": 1}
    assert torch.equal(model.anchors, q)             # every training state, in order
    assert torch.equal(model.upper, UPPER)


def test_each_piece_has_its_own_field(fitted):
    q, model, _, _ = fitted
    split = face_split(q, LOWER, UPPER, min_states=11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        inner = tm.fit_manifold(q[split.interior], 2, 10, lower=LOWER, upper=UPPER, seed=0)
        face = tm.fit_manifold(q[split.faces[0]], 2, 10, lower=LOWER, upper=UPPER, seed=0,
                               faces=False)
    x_in, x_face = q[split.interior[:7]], q[split.faces[0][:7]]
    assert torch.allclose(model(x_in), inner(x_in), rtol=1e-12, atol=1e-12)
    assert torch.allclose(model(x_face), face(x_face), rtol=1e-12, atol=1e-12)
    assert bool((piece_of(x_face, model.layout, LOWER, UPPER) == 0).all())
    assert bool((piece_of(x_in, model.layout, LOWER, UPPER) == -1).all())
    # on the face the tangent space lies in it: no z component
    assert float(model(x_face)[:, 2].abs().max()) < 1e-6


def test_projection_finds_the_closest_point_of_the_union(fitted):
    _, model, single, states = fitted
    truth = closest(states)
    res = tm.projection(model, states)
    assert bool(res.converged.all())
    assert bool(res.at_limit.any()) and bool((~res.at_limit).any())
    assert bool((res.q[:, 2] <= 1.0).all())
    err = (res.q - truth).norm(dim=1)
    one = (tm.project(single, states) - truth).norm(dim=1)
    rmse, rmse_one = float(err.pow(2).mean().sqrt()), float(one.pow(2).mean().sqrt())
    assert rmse < 1e-6                  # each piece is a plane, fitted exactly
    assert rmse_one > 1e-3              # one smooth field rounds the kink off


def test_projection_is_idempotent_and_batched_equals_single(fitted):
    _, model, _, states = fitted
    p = tm.project(model, states)
    assert float((tm.project(model, p) - p).abs().max()) < 1e-8
    singles = torch.cat([tm.project(model, s[None]) for s in states[:6]])
    assert torch.allclose(singles, p[:6], atol=1e-10)


def test_geodesic_along_the_kink_stays_on_the_union(fitted):
    q, model, _, _ = fitted
    start = torch.tensor([[-0.5, -0.5, -0.5], [0.0, 0.3, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[1.8, 0.5, 1.0], [1.5, -0.4, 1.0]], dtype=torch.float64)
    res = tm.geodesic(model, start, goal, num_points=20)
    assert bool(res.converged.all())
    path = res.path.reshape(-1, 3)
    off = (path - closest(path)).norm(dim=1)
    assert bool((path[:, 2] <= 1.0).all())
    # on the union, but for the waypoint next to the kink (the segment across it is not on
    # either piece): it may sit a little way along the face's continuation
    kink = (path[:, 0] - 1.0).abs().reshape(2, 20).argmin(1)
    near = torch.zeros(2, 20, dtype=torch.bool)
    near[torch.arange(2), kink] = True
    assert float(off[~near.flatten()].max()) < 1e-6
    seg = (res.path[:, 1:] - res.path[:, :-1]).norm(dim=-1).mean()
    assert float(off.max()) < 0.1 * float(seg)


def test_save_load_and_state_dict_round_trip(fitted, tmp_path):
    _, model, single, states = fitted
    again = tm.TangentSpaceModel.load(model.save(tmp_path / "m.pt"))
    assert again.piecewise and torch.equal(again.kernel_piece, model.kernel_piece)
    assert torch.equal(again(states), model(states))
    fresh = tm.TangentSpaceModel(model.centres, model.sigma, 2, model.anchors, lower=LOWER,
                                 upper=UPPER)
    fresh.load_state_dict(model.state_dict())
    assert fresh.piecewise and torch.equal(fresh(states), model(states))


def test_small_faces_join_the_interior():
    q = kink_states(120, 2)
    split = face_split(q, LOWER, UPPER, min_states=10_000)
    assert split.faces == [] and split.interior.numel() == 120
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # K = 60: the face (~40 states) is too small for a piece of its own
        model = tm.fit_manifold(q, 2, 60, lower=LOWER, upper=UPPER, seed=0)
    assert not model.piecewise and "pieces" not in model.meta


def test_faces_off_unbounded_or_all_on_a_face_fit_one_field():
    q = kink_states(120, 3)
    assert not fit(q, faces=False).piecewise
    on_face = q[q[:, 2] >= 1.0][:30]
    assert not fit(torch.cat([on_face, q[:5]])).piecewise     # 5 states off the face: too few
    assert not tm.fit_manifold(q, 2, 10, seed=0).piecewise         # no limits


def test_bad_input(fitted):
    q, model, _, _ = fitted
    with pytest.raises(ValueError, match="faces"):
        fit(q, faces="yes")
    with pytest.raises(ValueError, match="kernel_piece, sides"):
        check_layout([-1, 0], None, 2, 3)
    with pytest.raises(ValueError, match="kernel_piece"):
        check_layout([-1, 1], [[0, 0, 1]], 2, 3)
    with pytest.raises(ValueError, match="every piece"):
        check_layout([-1, -1], [[0, 0, 1]], 2, 3)
    with pytest.raises(ValueError, match="sides"):
        check_layout([-1, 0], [[0, 0, 0]], 2, 3)
    with pytest.raises(ValueError, match="joint limits"):
        tm.TangentSpaceModel(model.centres, model.sigma, 2, model.anchors,
                             kernel_piece=model.kernel_piece, piece_sides=model.piece_sides)
    with pytest.raises(ValueError, match="joint limits"):
        m = tm.TangentSpaceModel(model.centres, model.sigma, 2, model.anchors, lower=LOWER,
                                 upper=UPPER, kernel_piece=model.kernel_piece,
                                 piece_sides=model.piece_sides)
        m.set_limits(None, None)
    with pytest.raises(ValueError, match="faces"):
        combine_pieces(model, [], model.piece_sides)
    assert piece_mask(q[:3], model.layout, LOWER, UPPER).shape == (3, 20)
