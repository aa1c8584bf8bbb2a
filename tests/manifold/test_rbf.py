"""The RBF layer (:class:`RBFFeatures`) and the model built on it; checkpoints written before the
layer existed (format 2: buffers ``centres``/``sigma``) still load and compute the same field."""
from pathlib import Path

import pytest
import torch

from torchmanifold.manifold.model import FORMAT_VERSION, TangentSpaceModel
from torchmanifold.manifold.objective import build_problem
from torchmanifold.manifold.rbf import RBFFeatures, rbf_features

DATA = Path(__file__).with_name("data")


def test_layer_is_the_gaussian_of_the_paper():
    g = torch.Generator().manual_seed(0)
    centres = torch.randn(6, 4, generator=g, dtype=torch.float64)
    layer = RBFFeatures(centres, 0.7)
    x = torch.randn(9, 4, generator=g, dtype=torch.float64)
    expected = torch.exp(-torch.cdist(x, centres) ** 2 / (2 * 0.7 ** 2))
    torch.testing.assert_close(layer(x), expected, rtol=1e-12, atol=1e-14)
    assert list(dict(layer.named_parameters())) == []              # buffers only
    assert set(dict(layer.named_buffers())) == {"centres", "sigma"}
    # dtype and device follow the input; .to moves the buffers
    assert layer(x.float()).dtype == torch.float32
    assert layer.to(torch.float32).centres.dtype == torch.float32
    # differentiable in x (the planners need dH/dx), finite where x sits on a centre
    xc = centres[:3].clone().requires_grad_(True)
    layer64 = RBFFeatures(centres, 0.7)
    assert torch.autograd.gradcheck(lambda v: layer64(v), (torch.randn(3, 4, dtype=torch.float64,
                                                                        requires_grad=True),))
    layer64(xc).sum().backward()
    assert torch.isfinite(xc.grad).all()
    with pytest.raises(ValueError, match="sigma"):
        RBFFeatures(centres, 0.0)
    with pytest.raises(ValueError, match="centres"):
        RBFFeatures(torch.zeros(3), 1.0)


def test_model_and_solvers_use_the_one_function():
    g = torch.Generator().manual_seed(1)
    states = torch.randn(30, 3, generator=g, dtype=torch.float64)
    centres, sigma = states[:5].clone(), torch.tensor(0.9, dtype=torch.float64)
    model = TangentSpaceModel(centres, sigma, 2, states,
                              theta=torch.randn(3, 2, 5, generator=g, dtype=torch.float64))
    assert isinstance(model.rbf, RBFFeatures)
    torch.testing.assert_close(model.features(states), rbf_features(states, centres, sigma),
                               rtol=0, atol=0)
    # the problem's features at the edge midpoints are the same layer's output
    edges = torch.tensor([[0, 1], [1, 2], [2, 3]])
    problem = build_problem(states, edges, centres, sigma)
    mid = 0.5 * (states[edges[:, 0]] + states[edges[:, 1]])
    torch.testing.assert_close(problem.features, model.rbf(mid), rtol=0, atol=0)
    assert model.centres is model.rbf.centres and model.sigma is model.rbf.sigma


def test_format2_checkpoint_and_state_dict_still_load():
    """Files written by the code before the RBF layer (format 2; made with that code)."""
    ref = torch.load(DATA / "state_dict_format2.pt", weights_only=True)
    assert "centres" in ref["state_dict"] and "rbf.centres" not in ref["state_dict"]
    # the checkpoint file
    old = TangentSpaceModel.load(DATA / "model_format2.pt")
    with torch.no_grad():
        torch.testing.assert_close(old(ref["x"]), ref["tangent"], rtol=0, atol=0)
    assert old.meta == {"robot": "arm3"} and old.bounded and old.mean_edge_length == 0.1
    # a bare state dict into a fresh model of the same shapes
    fresh = TangentSpaceModel(torch.zeros(5, 3, dtype=torch.float64), 1.0, 2,
                              torch.zeros(20, 3, dtype=torch.float64))
    fresh.load_state_dict(ref["state_dict"])
    with torch.no_grad():
        torch.testing.assert_close(fresh(ref["x"]), ref["tangent"], rtol=0, atol=0)
    torch.testing.assert_close(fresh.sigma, torch.tensor(1.3, dtype=torch.float64))
    # saved again, it is a current-format checkpoint with the layer's keys
    ckpt = old.checkpoint()
    assert ckpt["format_version"] == FORMAT_VERSION == 3
    assert {"rbf.centres", "rbf.sigma"} <= set(ckpt["state_dict"])
    again = TangentSpaceModel.from_checkpoint(ckpt)
    with torch.no_grad():
        torch.testing.assert_close(again(ref["x"]), ref["tangent"], rtol=0, atol=0)
