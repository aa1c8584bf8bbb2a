import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold.model import FORMAT_VERSION, CheckpointError, TangentSpaceModel


def _model(dtype=torch.float64, d=2, dim=3, k=5):
    g = torch.Generator().manual_seed(0)
    centres = torch.randn(k, dim, generator=g, dtype=dtype)
    anchors = torch.randn(20, dim, generator=g, dtype=dtype)
    theta = torch.randn(dim, d, k, generator=g, dtype=dtype)
    return TangentSpaceModel(centres, 1.3, d, anchors, theta=theta, mean_edge_length=0.1,
                             meta={"robot": "arm3"})


def test_tangent_is_linear_in_rbf_features():
    m = _model()
    x = torch.randn(7, 3, dtype=torch.float64)
    f = torch.exp(-torch.cdist(x, m.centres) ** 2 / (2 * m.sigma ** 2))
    expected = torch.einsum("kaj,bj->bka", m.theta.detach(), f)
    assert torch.allclose(m(x), expected, atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_projector_is_an_orthogonal_projection(dtype):
    m = _model()
    x = torch.randn(6, 3, dtype=dtype)
    p = m.projector(x)
    assert p.dtype == dtype and p.shape == (6, 3, 3)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert torch.allclose(p @ p, p, atol=tol)
    assert torch.allclose(p, p.transpose(1, 2), atol=tol)
    assert torch.allclose(p.diagonal(dim1=1, dim2=2).sum(-1), torch.full((6,), 2.0, dtype=dtype), atol=tol)
    h = m(x)
    assert torch.allclose(p @ h, h, atol=10 * tol)


def test_follows_input_dtype_and_to():
    m = _model()
    assert m(torch.randn(2, 3, dtype=torch.float32)).dtype == torch.float32
    m32 = _model().to(torch.float32)
    assert m32.centres.dtype == torch.float32 and m32.theta.dtype == torch.float32


def test_differentiable_in_inputs_and_parameters():
    m = _model()
    x = torch.randn(4, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: m.projector(x), (x,))
    loss = m.projector(x).sum() + m(x).pow(2).sum()
    loss.backward()
    assert m.theta.grad is not None and torch.isfinite(m.theta.grad).all()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_save_load_roundtrip(tmp_path):
    m = _model()
    path = m.save(tmp_path / "sub" / "model.pt")
    back = TangentSpaceModel.load(path)
    x = torch.randn(5, 3, dtype=torch.float64)
    assert torch.allclose(back(x), m(x))
    assert back.d == 2 and back.mean_edge_length == 0.1 and back.meta["robot"] == "arm3"
    assert torch.equal(back.anchors, m.anchors)
    assert [p.name for p in tmp_path.joinpath("sub").iterdir()] == ["model.pt"]  # no temp left


def test_bad_checkpoints(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint"):
        TangentSpaceModel.load(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        TangentSpaceModel.load(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(CheckpointError, match="not a torchmanifold"):
        TangentSpaceModel.load(other)
    ckpt = _model().checkpoint()
    ckpt["format_version"] = FORMAT_VERSION + 1
    newer = tmp_path / "newer.pt"
    torch.save(ckpt, newer)
    with pytest.raises(CheckpointError, match="format version"):
        TangentSpaceModel.load(newer)
    ckpt = _model().checkpoint()
    ckpt["d"] = 7
    broken = tmp_path / "broken.pt"
    torch.save(ckpt, broken)
    with pytest.raises(CheckpointError, match="inconsistent"):
        TangentSpaceModel.load(broken)
    assert issubclass(CheckpointError, ValueError)


def test_bad_inputs():
    m = _model()
    with pytest.raises(ValueError, match=r"\(B, 3\)"):
        m(torch.randn(4, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="NaN"):
        m(torch.tensor([[0.0, float("nan"), 1.0]], dtype=torch.float64))
    with pytest.raises(ValueError, match="float32 or float64"):
        m(torch.zeros(2, 3, dtype=torch.int64))
    with pytest.raises(ValueError, match="d"):
        TangentSpaceModel(torch.randn(4, 3, dtype=torch.float64), 1.0, 3, torch.randn(5, 3, dtype=torch.float64))


def test_public_names_build_working_objects():
    # the names users import: a model built through tm computes the same field, and the
    # registry names load the paper's robot and skill with their sizes
    m = _model()
    x = torch.randn(3, 3, dtype=torch.float64)
    via_tm = tm.TangentSpaceModel(m.centres, m.sigma, 2, m.anchors, theta=m.theta.detach())
    assert torch.equal(via_tm(x), m(x))
    robot = tm.load_robot("arm3")
    assert robot.dof == 3 and tuple(robot.position(torch.zeros(1, 3, dtype=torch.float64)).shape) == (1, 3)
    assert tm.load_skill("arm3_min_norm").dim == 3


def _plane_model():
    """A plane's model (tangent plane spanned by a everywhere) with limits and metadata."""
    g = torch.Generator().manual_seed(1)
    a = torch.linalg.qr(torch.randn(3, 2, generator=g, dtype=torch.float64))[0]
    centres = torch.randn(6, 3, generator=g, dtype=torch.float64)
    anchors = (a @ torch.randn(2, 30, generator=g, dtype=torch.float64)).T
    theta = a[:, :, None].expand(3, 2, 6).clone()
    model = TangentSpaceModel(centres, 3.0, 2, anchors, theta=theta, mean_edge_length=0.3,
                              meta={"robot": "plane"}, lower=torch.full((3,), -5.0),
                              upper=torch.full((3,), 5.0))
    start = (a @ torch.randn(2, 3, generator=g, dtype=torch.float64)).T
    goal = (a @ torch.randn(2, 3, generator=g, dtype=torch.float64)).T
    return model, start, goal


def test_state_dict_restores_a_model_that_plans():
    model, start, goal = _plane_model()
    sd = model.state_dict()
    assert "_extra_state" in sd
    fresh = TangentSpaceModel(torch.zeros(6, 3, dtype=torch.float64), 1.0, 2,
                              torch.zeros(30, 3, dtype=torch.float64))
    assert fresh.lower is None and fresh.mean_edge_length != fresh.mean_edge_length   # NaN
    fresh.load_state_dict(sd)
    assert fresh.d == 2 and fresh.mean_edge_length == 0.3 and fresh.meta == {"robot": "plane"}
    assert torch.equal(fresh.lower, model.lower) and torch.equal(fresh.upper, model.upper)
    ref = tm.geodesic(model, start, goal, num_points=12)
    back = tm.geodesic(fresh, start, goal, num_points=12)
    # the same values; only the memory layout of Θ differs (rounding of the sums, 1e-16)
    assert torch.allclose(back.path, ref.path, atol=1e-14, rtol=0)
    assert torch.equal(back.converged, ref.converged)
    # a model without limits loads into one with limits and removes them, and back
    unbounded = TangentSpaceModel(model.centres, model.sigma, 2, model.anchors, theta=model.theta)
    fresh.load_state_dict(unbounded.state_dict())
    assert fresh.lower is None and fresh.upper is None
    # d must match Θ's shape
    bad = model.state_dict()
    bad["_extra_state"] = dict(bad["_extra_state"], d=1)
    with pytest.raises(ValueError, match="d = 1"):
        fresh.load_state_dict(bad)


def test_torch_save_of_the_module_round_trips_and_plans(tmp_path):
    model, start, goal = _plane_model()
    torch.save(model, tmp_path / "module.pt")
    back = torch.load(tmp_path / "module.pt", weights_only=False)
    ref = tm.geodesic(model, start, goal, num_points=12)
    res = tm.geodesic(back, start, goal, num_points=12)
    assert torch.equal(res.path, ref.path)
    assert back.meta == model.meta and torch.equal(back.upper, model.upper)
    # the checkpoint file (weights only) keeps the limits too, and float32 moves them along
    loaded = TangentSpaceModel.load(model.save(tmp_path / "model.pt"))
    assert torch.equal(loaded.lower, model.lower)
    assert loaded.float().lower.dtype == torch.float32
