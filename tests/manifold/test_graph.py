import numpy as np
import pytest
import torch

from torchmanifold.manifold.graph import GraphNotConnectedError, neighbourhood_graph
from torchmanifold.manifold.objective import smoothness_matrix


def _components(n, edges):
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    for i, j in edges.tolist():
        parent[find(i)] = find(j)
    return len({find(i) for i in range(n)})


def test_knn_graph_grows_until_connected():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(30, 2, generator=g, dtype=torch.float64)
    b = torch.randn(30, 2, generator=g, dtype=torch.float64) + torch.tensor([6.0, 0.0], dtype=torch.float64)
    graph = neighbourhood_graph(torch.cat([a, b]), k=3)
    assert _components(60, graph.edges) == 1
    assert graph.size > 3                       # k had to grow to bridge the clusters
    assert bool((graph.edges[:, 0] < graph.edges[:, 1]).all())
    assert len(torch.unique(graph.edges, dim=0)) == len(graph.edges)


def test_mean_length_is_measured_in_state_space():
    x = torch.linspace(0, 1, 11, dtype=torch.float64)[:, None]
    states = torch.cat([x, 3 * x], dim=1)
    graph = neighbourhood_graph(x, states=states, k=1)
    i, j = graph.edges.T
    task_len = (x[j] - x[i]).norm(dim=1)
    assert graph.mean_length == pytest.approx(float(task_len.mean()) * 10 ** 0.5, rel=1e-9)


def test_temporal_links_always_present():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(40, 3, generator=g, dtype=torch.float64)
    traj = torch.arange(40) // 10
    graph = neighbourhood_graph(x, k=2, traj=traj)
    edges = {tuple(e) for e in graph.edges.tolist()}
    for t in range(40 - 1):
        if traj[t] == traj[t + 1]:
            assert (t, t + 1) in edges


def test_radius_graph_connected():
    x = torch.cat([torch.linspace(0, 1, 20), torch.linspace(3, 4, 20)]).double()[:, None]
    graph = neighbourhood_graph(x, radius=0.06)
    assert graph.mode == "radius" and graph.size >= 2.0
    assert _components(40, graph.edges) == 1


def test_cannot_connect_is_a_clear_error():
    x = torch.cat([torch.zeros(5, 2), torch.ones(5, 2) * 100]).double() + \
        torch.randn(10, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 0.01
    with pytest.raises(GraphNotConnectedError, match="connected components"):
        neighbourhood_graph(x, k=2, max_k=3)
    with pytest.raises(GraphNotConnectedError):
        neighbourhood_graph(x, radius=0.1, max_radius=1.0)


@pytest.mark.parametrize("bad, match", [
    (torch.zeros(1, 2, dtype=torch.float64), "at least 2 rows"),
    (torch.zeros(5, dtype=torch.float64), "shape"),
    (torch.tensor([[0.0, float("nan")], [1.0, 1.0]], dtype=torch.float64), "NaN"),
    (torch.zeros(0, 3, dtype=torch.float64), "at least 2 rows"),
])
def test_bad_points(bad, match):
    with pytest.raises(ValueError, match=match):
        neighbourhood_graph(bad)


def test_bad_k():
    with pytest.raises(ValueError, match="k"):
        neighbourhood_graph(torch.rand(5, 2, dtype=torch.float64), k=0)


def test_smoothness_matrix_matches_pair_enumeration():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(25, 2, generator=g, dtype=torch.float64)
    graph = neighbourhood_graph(x, k=3)
    f = torch.rand(len(graph.edges), 4, generator=g, dtype=torch.float64)
    brute = torch.zeros(4, 4, dtype=torch.float64)
    for i in range(25):
        star = [e for e, (a, b) in enumerate(graph.edges.tolist()) if i in (a, b)]
        for u in range(len(star)):
            for v in range(u + 1, len(star)):
                diff = f[star[u]] - f[star[v]]
                brute += torch.outer(diff, diff)
    assert torch.allclose(smoothness_matrix(f, graph.edges, 25), brute, atol=1e-12)


def _random_connected_edges(gen: torch.Generator, n: int) -> torch.Tensor:
    """(E, 2) a random tree on n points plus extra edges, relabelled and shuffled, duplicates
    and both directions allowed."""
    tree = torch.stack([(torch.rand(n - 1, generator=gen) * torch.arange(1, n)).long(),
                        torch.arange(1, n)], 1)
    extra = torch.randint(0, n, (int(torch.randint(0, 3 * n, (1,), generator=gen)), 2),
                          generator=gen)
    e = torch.cat([tree, extra[extra[:, 0] != extra[:, 1]]])
    e = torch.randperm(n, generator=gen)[e]
    e = e[torch.randperm(len(e), generator=gen)]
    flip = torch.rand(len(e), generator=gen) < 0.5
    return torch.where(flip[:, None], e.flip(1), e)


def test_breadth_first_tree_in_torch_equals_scipys():
    from torchmanifold._device import sync_free
    from torchmanifold.manifold.graph import breadth_first_tree

    gen = torch.Generator().manual_seed(0)
    for _ in range(100):
        n = int(torch.randint(2, 60, (1,), generator=gen))
        edges = _random_connected_edges(gen, n)
        order, parent, sizes = breadth_first_tree(edges, n)
        with sync_free():                         # the accelerator's path, on the CPU
            t_order, t_parent, t_sizes = breadth_first_tree(edges, n)
        assert torch.equal(t_order, order) and torch.equal(t_parent, parent) and t_sizes == sizes
        # a breadth-first tree: each parent one level up, and joined to its child by an edge
        depth = torch.zeros(n, dtype=torch.long)
        depth[order] = torch.repeat_interleave(torch.arange(len(sizes)), torch.tensor(sizes))
        child = order[1:]
        assert torch.equal(depth[parent[child]], depth[child] - 1) and parent[0] == -1
        pairs = {tuple(p) for p in edges.tolist()} | {tuple(p[::-1]) for p in edges.tolist()}
        assert all((int(c), int(p)) in pairs for c, p in zip(child, parent[child]))


def test_breadth_first_tree_spans_point_0s_component_only():
    from torchmanifold._device import sync_free
    from torchmanifold.manifold.graph import breadth_first_tree

    edges = torch.tensor([[0, 1], [2, 3], [1, 4], [3, 5]])
    for forced in (False, True):
        with sync_free(forced):
            order, parent, sizes = breadth_first_tree(edges, 6)
        assert order.tolist() == [0, 1, 4] and sizes == [1, 1, 1]
        assert parent.tolist() == [-1, 0, -1, -1, 1, -1]


def test_follow_walks_each_tree_to_its_root():
    """Pointer doubling gives the walk a step-by-step loop gives: random forests (each node's
    predecessor of a smaller index, or none) and a long chain."""
    from torchmanifold.manifold.graph import follow

    def one_by_one(pred, node):
        nodes = [node]
        while bool((pred.gather(1, node[:, None])[:, 0] >= 0).any()):
            prev = pred.gather(1, node[:, None])[:, 0]
            node = torch.where(prev >= 0, prev, node)
            nodes.append(node)
        return torch.stack(nodes, 1)

    g = torch.Generator().manual_seed(0)
    for n in (1, 2, 3, 7, 64, 300):
        pred = torch.stack([torch.cat([torch.tensor([-1]), torch.stack(
            [torch.randint(-1, i, (1,), generator=g)[0] for i in range(1, n)]) if n > 1
            else torch.zeros(0, dtype=torch.long)]) for _ in range(5)])
        node = torch.randint(0, n, (5,), generator=g)
        assert torch.equal(follow(pred, node), one_by_one(pred, node))
        tree = torch.randint(0, 5, (8,), generator=g)          # walks sharing the 5 trees
        start = torch.randint(0, n, (8,), generator=g)
        assert torch.equal(follow(pred, start, tree), one_by_one(pred[tree], start))
    assert follow(pred, node[:0], tree[:0]).shape == (0, 1)
    chain = torch.arange(-1, 499)[None]
    path = follow(chain, torch.tensor([499]))
    assert torch.equal(path, torch.arange(499, -1, -1)[None])


def test_shortest_paths_equal_dijkstra():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from torchmanifold.manifold.graph import shortest_paths
    x = torch.rand(80, 2, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    e = neighbourhood_graph(x, k=3).edges
    w = (x[e[:, 1]] - x[e[:, 0]]).norm(dim=1)
    src, dst, w = torch.cat([e[:, 0], e[:, 1]]), torch.cat([e[:, 1], e[:, 0]]), torch.cat([w, w])
    sources = torch.tensor([0, 17, 79])
    dist0 = torch.full((3, 80), torch.inf, dtype=torch.float64)
    dist0[torch.arange(3), sources] = 0.0
    dist, pred = shortest_paths(src, dst, w, dist0)
    adj = coo_matrix((w.numpy(), (src.numpy(), dst.numpy())), shape=(80, 80)).tocsr()
    ref = dijkstra(adj, directed=True, indices=sources.numpy())
    np.testing.assert_allclose(dist.numpy(), ref, rtol=1e-12)
    for g_ in range(3):                       # each predecessor is one link back on a shortest path
        v = torch.arange(80)[pred[g_] >= 0]
        u = pred[g_][v]
        link = dict(zip(zip(src.tolist(), dst.tolist()), w.tolist()))
        for a, b in zip(u.tolist(), v.tolist()):
            assert dist[g_, b].item() == pytest.approx(dist[g_, a].item() + link[(a, b)], rel=1e-12)
        assert (pred[g_][sources[g_]] == -1)
