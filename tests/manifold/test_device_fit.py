"""Fitting and the model on the device of their inputs (CUDA cases skip without a GPU)."""
import torch

import torchmanifold as tm


def _cylinder(n=200, seed=0):
    g = torch.Generator().manual_seed(seed)
    phi = torch.rand(n, generator=g, dtype=torch.float64) * 3.0
    z = torch.rand(n, generator=g, dtype=torch.float64) * 1.5
    return torch.stack([phi.cos(), phi.sin(), z], 1)


def test_model_constructor_follows_the_centres_device(device):
    centres = torch.randn(5, 3, dtype=torch.float64, device=device)
    model = tm.TangentSpaceModel(centres, 0.5, 2, centres.cpu())
    for t in (model.sigma, model.theta, model.anchors):
        assert t.device.type == device.type
    x = torch.randn(4, 3, dtype=torch.float64, device=device)
    assert model(x).shape == (4, 3, 2) and model(x).device.type == device.type


def test_forward_checks_finiteness_unless_told_not_to():
    model = tm.TangentSpaceModel(torch.randn(5, 3, dtype=torch.float64), 0.5, 2,
                                 torch.randn(6, 3, dtype=torch.float64))
    bad = torch.full((1, 3), float("nan"), dtype=torch.float64)
    try:
        model(bad)
        raised = False
    except ValueError as exc:
        raised = "x" in str(exc)
    assert raised
    model.validate_finite = False
    assert torch.isnan(model(bad)).all()


def test_fit_on_device_equals_the_cpu_fit(device, monkeypatch):
    from torchmanifold.manifold import rbf

    x = _cylinder()
    if device.type != "cpu":             # device data gets the torch k-means: so does the CPU's
        monkeypatch.setattr(rbf, "CPU_KMEANS", "torch")
    ref = tm.fit_manifold(x, d=2, num_kernels=10, seed=0)
    model = tm.fit_manifold(x.to(device), d=2, num_kernels=10, seed=0)
    assert model.theta.device.type == device.type
    torch.testing.assert_close(model.theta.detach().cpu(), ref.theta.detach(), atol=1e-7,
                               rtol=1e-6)


def test_on_device_neighbour_search_equals_the_tree():
    from torchmanifold.manifold.graph import knn

    x = _cylinder(300)
    tree = knn(x, 7, method="tree")
    search = knn(x, 7, method="search", chunk_bytes=8 * 300 * 50)     # in chunks of 50 rows
    assert (tree == search).all()
    assert (tree[:, 0] == torch.arange(300)).all()


def test_graph_of_device_points_equals_the_cpu_graph(device):
    from torchmanifold.manifold.graph import neighbourhood_graph

    x = _cylinder(200)
    ref = neighbourhood_graph(x, k=6)
    got = neighbourhood_graph(x.to(device), k=6)
    assert got.size == ref.size and (got.edges.cpu() == ref.edges).all()
