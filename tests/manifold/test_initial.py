"""The aligned local-PCA starting point of fitting (manifold/initial.py)."""
import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold.fit import init_features, prepare_graph
from torchmanifold.manifold.initial import align_frames, frames_theta, local_frames
from torchmanifold.manifold.objective import build_problem, tangents

from .test_fit import normal_sine, plane, sphere_cap


def test_local_frames_span_the_planted_tangent_planes():
    x, normal = sphere_cap(300)
    frames = local_frames(x, d=2)
    assert frames.shape == (300, 3, 2)
    eye = torch.eye(2, dtype=x.dtype).expand(300, 2, 2)
    assert torch.allclose(frames.transpose(1, 2) @ frames, eye, atol=1e-10)
    # a 6-point neighbourhood of a unit sphere is curved (and one-sided at the cap's rim): its
    # PCA plane tilts by about its radius
    sine = (normal[:, None, :] @ frames).norm(dim=-1)
    assert float(sine.median()) < 0.06 and float(sine.max()) < 0.2


def test_align_frames_makes_neighbouring_bases_agree():
    x, _ = sphere_cap(300)
    states, graph = prepare_graph(x)
    frames = local_frames(states, d=2)
    # scramble each basis by a random rotation or reflection within its own plane
    g = torch.Generator().manual_seed(1)
    rot = torch.linalg.qr(torch.randn(300, 2, 2, generator=g, dtype=x.dtype)).Q
    scrambled = frames @ rot
    aligned = align_frames(scrambled, graph.edges)
    i, j = graph.edges[:, 0], graph.edges[:, 1]

    def disagreement(f):
        return (f[i] - f[j]).norm(dim=(1, 2))

    # same planes ...
    proj = aligned @ aligned.transpose(1, 2)
    assert torch.allclose(proj, frames @ frames.transpose(1, 2), atol=1e-10)
    # ... in bases that now vary slowly from point to point
    # (what remains is the planes' own turning between neighbours, about an edge length, and
    # drift around the graph's cycles, which the spanning tree does not see)
    before, after = float(disagreement(scrambled).median()), float(disagreement(aligned).median())
    assert before > 1.0
    assert after < 0.15
    # the accelerator's path (the tree built in torch) aligns them identically
    from torchmanifold._device import sync_free

    with sync_free():
        torch.testing.assert_close(align_frames(scrambled, graph.edges), aligned, rtol=0, atol=0)


def test_frames_theta_fits_a_plane_exactly():
    x, normal = plane(200)
    states, graph = prepare_graph(x)
    centres, sigma = init_features(states, 6, 0)
    problem = build_problem(states, graph.edges, centres, sigma)
    frames = align_frames(local_frames(states, d=2), graph.edges)
    theta = frames_theta(states, frames, centres, sigma, problem.smooth, lam=1e-3)
    assert theta.shape == (3, 2, 6)
    h = tangents(theta[None], problem.features)[0]                       # (E, 3, 2)
    q = torch.linalg.qr(h).Q
    assert float((normal[:1, None, :] @ q).norm(dim=-1).max()) < 1e-6


@pytest.mark.parametrize("seed", [3, 8, 9])
def test_pca_start_reaches_a_lower_objective_in_fewer_iterations(arm3_data, seed):
    """arm3_min_norm, d = 2, K = 10. Measured: one restart from aligned PCA frames starts at an
    objective of 0.0191–0.0203 and ends at 0.0188–0.0203 in 4–10 iterations; three random
    restarts of the same seed end at best 0.13–0.22 after 19–27 iterations."""
    _, _, data = arm3_data
    rand = tm.fit_manifold(data, d=2, num_kernels=10, seed=seed, init="random")
    pca = tm.fit_manifold(data, d=2, num_kernels=10, seed=seed, init="pca", restarts=1)
    f_rand, f_pca = rand.meta["fit"], pca.meta["fit"]
    best_rand = f_rand["objective"][f_rand["best"]][-1]
    start, end = f_pca["objective"][0][0], f_pca["objective"][0][-1]
    assert f_pca["converged"] and f_pca["iterations"] <= 12
    assert f_pca["iterations"] < f_rand["iterations"]
    assert 0.017 < end <= start < 0.022              # it starts in the good basin and stays
    assert end < 0.5 * best_rand


def test_pca_init_fits_the_plane_and_rejects_unknown_inits():
    x, normal = plane(150)
    model = tm.fit_manifold(x, d=2, num_kernels=6, init="pca")
    xt, nt = plane(50, seed=2)
    assert float(normal_sine(model, xt, nt).median()) < 1e-6
    with pytest.raises(ValueError, match="init: expected"):
        tm.fit_manifold(x, d=2, num_kernels=6, init="svd")


def test_align_frames_leaves_other_components_as_they_are():
    from torchmanifold._device import sync_free

    g = torch.Generator().manual_seed(0)
    frames = torch.linalg.qr(torch.randn(6, 3, 2, generator=g, dtype=torch.float64)).Q
    edges = torch.tensor([[0, 1], [2, 3], [1, 4], [3, 5]])      # {0, 1, 4} and {2, 3, 5}
    for forced in (False, True):
        with sync_free(forced):
            out = align_frames(frames, edges)
        assert torch.equal(out[[0, 2, 3, 5]], frames[[0, 2, 3, 5]])
        assert not torch.equal(out[1], frames[1])
