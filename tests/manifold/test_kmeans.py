"""k-means of the RBF centres: scikit-learn's on CPU data (unchanged), :func:`torch_kmeans` on
any other device (and on the CPU on request); its objective against scikit-learn's, planted
clusters, one host read per iteration, and the same centres on every device."""
import pytest
import torch

from torchmanifold.manifold import rbf
from torchmanifold.manifold.rbf import kmeans_centres, torch_kmeans


def _inertia(x, c):
    return float(torch.cdist(x, c).pow(2).amin(1).sum())


def _sklearn_inertia(x, k, seed=0):
    from sklearn.cluster import KMeans
    return float(KMeans(n_clusters=k, n_init=10, random_state=seed).fit(x.numpy()).inertia_)


def _blobs(n_per=50, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    means = torch.tensor([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 5.0]],
                         dtype=dtype)
    x = torch.cat([m + 0.3 * torch.randn(n_per, 3, generator=g, dtype=dtype) for m in means])
    return x, x.reshape(4, n_per, 3).mean(1)


def _cloud(n=600, dim=4, seed=1, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, dim, generator=g, dtype=dtype) * torch.linspace(0.5, 2.0, dim,
                                                                          dtype=dtype)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("k", [5, 12])
def test_objective_within_a_few_percent_of_scikit_learn(dtype, k):
    x = _cloud(dtype=dtype)
    ours = _inertia(x, torch_kmeans(x, k, seed=0))
    ref = _sklearn_inertia(x.double(), k)
    assert ours <= 1.03 * ref, (ours, ref)
    assert ours >= 0.97 * ref, (ours, ref)     # not a different objective


def test_planted_clusters_are_recovered():
    x, means = _blobs()
    c = torch_kmeans(x, 4, seed=3)
    order = torch.cdist(means, c).argmin(1)
    assert sorted(order.tolist()) == [0, 1, 2, 3]
    torch.testing.assert_close(c[order], means, atol=1e-12, rtol=0)   # the clusters' means


def test_empty_and_degenerate_inputs():
    x = _cloud(n=8, dim=2)
    c = torch_kmeans(x, 8, seed=0)            # K = N: every point its own centre
    assert torch.cdist(x, c).amin(1).max() < 1e-12
    c1 = torch_kmeans(x, 1, seed=0)
    torch.testing.assert_close(c1[0], x.mean(0), atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="num_kernels"):
        torch_kmeans(x, 9)


def test_iterations_read_the_host_once(host_syncs):
    x = _cloud()
    for max_iter in (1, 6):
        with host_syncs() as s:
            torch_kmeans(x, 12, seed=0, max_iter=max_iter)
        assert s.total <= max_iter, (max_iter, s.counts)


def test_cpu_data_keeps_scikit_learns_centres(monkeypatch):
    from sklearn.cluster import KMeans
    x = _cloud(n=200, dim=3)
    ref = KMeans(n_clusters=6, n_init=10, random_state=2).fit(x.numpy()).cluster_centers_
    assert torch.equal(kmeans_centres(x, 6, seed=2), torch.as_tensor(ref))
    monkeypatch.setattr(rbf, "CPU_KMEANS", "torch")
    assert torch.equal(kmeans_centres(x, 6, seed=2), torch_kmeans(x, 6, seed=2))


def test_device_data_gets_the_torch_kmeans_with_the_cpus_centres(device):
    if device.type == "cpu":
        pytest.skip("CPU data gets scikit-learn's k-means (test_cpu_data_keeps_...)")
    x = _cloud()
    ref = torch_kmeans(x, 10, seed=0)
    got = kmeans_centres(x.to(device), 10, seed=0)
    assert got.device.type == device.type
    torch.testing.assert_close(got.cpu(), ref, atol=1e-9, rtol=0)
