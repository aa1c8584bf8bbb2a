"""The demonstration planner's engine (torch, on the device of its inputs) against independent
references: scipy's Dijkstra for the replay search, planted fields for the walk, its host reads
(one per chunk of steps), the sync-free policy of an accelerator, and on CUDA (skipped without a
GPU) the CPU's results."""
import copy
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import torchmanifold as tm
from torchmanifold._device import sync_free
from torchmanifold._ops import argmin_reader, nearest
from torchmanifold.manifold.graph import CHECK_EVERY
from torchmanifold.planning.demonstration import DemonstrationPlanner
from torchmanifold.planning.replay import MAX_TREES, replay_nodes
from torchmanifold.planning.walk import MIN_CHUNK, WalkTables, walk

DEVICE_ATOL = 1e-9     # tests/conftest.py DEVICE_ATOL[float64]


@pytest.fixture(scope="module")
def snake():
    skill = tm.load_skill("lasa:Snake")
    data = skill.dataset(per_demo=100)
    model = tm.fit_manifold(data, d=1, num_kernels=20, seed=0, radius=1e-6 * skill.extent)
    return skill, data, model


def _starts(skill, size=0.01):
    off = torch.tensor([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=torch.float64)
    return skill.starts[0] + size * skill.extent * off


def _planted(anchors, tangents, demos, direction):
    """Walk tables of a planted field: H(q) ∝ direction everywhere (every kernel's row is it)."""
    anchors = torch.as_tensor(anchors, dtype=torch.float64)
    centres = anchors[::3].clone()
    rows = torch.as_tensor(direction, dtype=torch.float64).expand(len(centres), -1).clone()
    field_ = SimpleNamespace(centres=centres, sigma=torch.tensor(2.0, dtype=torch.float64),
                             theta_rows=rows)
    tangents = torch.as_tensor(tangents, dtype=torch.float64)
    return WalkTables.build(field_, anchors, tangents / tangents.norm(dim=1, keepdim=True),
                            torch.as_tensor(demos))


def test_walk_on_a_planted_line_steps_evenly_and_stops_within_ell():
    """Anchors every 1 along the x axis, a field along +x: each step moves by h_len exactly,
    and the walk stops at the first step within ℓ of the goal."""
    x = torch.arange(11.0, dtype=torch.float64)
    anchors = torch.stack([x, torch.zeros_like(x)], 1)
    tables = _planted(anchors, torch.tensor([[1.0, 0.0]]).expand(11, 2),
                      torch.zeros(11, dtype=torch.long), [1.0, 0.0])
    start = torch.tensor([[0.2, 0.0], [3.1, 0.0], [9.7, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[10.0, 0.0]], dtype=torch.float64).expand(3, 2)
    points, end, k = walk(tables, start, goal, h_len=0.3, ell=1.0, join_radius=2.0, cap=100)
    # the first k with 10 − (x0 + 0.3 k) <= 1
    expected = torch.tensor([int(np.ceil((9.0 - x0) / 0.3 - 1e-9)) for x0 in (0.2, 3.1)] + [0])
    assert torch.equal(end, expected)
    for b in range(3):
        walked = points[b, :int(end[b]) + 1]
        steps = torch.arange(int(end[b]) + 1, dtype=torch.float64)
        torch.testing.assert_close(walked[:, 0], start[b, 0] + 0.3 * steps, atol=1e-12, rtol=0)
        assert float(walked[:, 1].abs().max()) < 1e-12          # on the anchors' lines
    # a walk that cannot arrive within the cap: not ended (cap + 1)
    _, end, k = walk(tables, start[:1], goal[:1], h_len=0.3, ell=1.0, join_radius=2.0, cap=10)
    assert int(end[0]) == 11 and k == 10


def test_walk_keeps_its_heading_through_a_planted_head_on_demonstration():
    """Demonstration 0 along +x; demonstration 1 crosses it the other way (tangent −x) with two
    anchors just off its line: where the walk's nearest anchor becomes one of them it keeps its
    heading (the head-on rule) instead of turning round."""
    x = torch.arange(11.0, dtype=torch.float64)
    a0 = torch.stack([x, torch.zeros_like(x)], 1)
    a1 = torch.tensor([[4.5, 0.01], [5.5, 0.01]], dtype=torch.float64)
    anchors = torch.cat([a0, a1])
    tangents = torch.cat([torch.tensor([[1.0, 0.0]]).expand(11, 2),
                          torch.tensor([[-1.0, 0.0]]).expand(2, 2)])
    demos = torch.cat([torch.zeros(11, dtype=torch.long), torch.ones(2, dtype=torch.long)])
    tables = _planted(anchors, tangents, demos, [1.0, 0.0])
    start = torch.tensor([[3.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[10.0, 0.0]], dtype=torch.float64)
    points, end, _ = walk(tables, start, goal, h_len=0.5, ell=1.0, join_radius=2.0, cap=100)
    walked = points[0, :int(end[0]) + 1, 0]
    assert int(end[0]) == 12                                    # 3 -> 9: 12 steps of 0.5
    assert bool((walked[1:] > walked[:-1]).all())               # never turned round
    # the walk did pass through demonstration 1's anchors
    assert float(points[0, :int(end[0]) + 1, 1].max()) == pytest.approx(0.01, abs=1e-12)


@pytest.mark.parametrize("cross_weight", [1.0, 2.0])
def test_replay_paths_are_scipys_dijkstra_paths(snake, cross_weight):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data, method="graph", cross_weight=cross_weight)
    anchors = planner._anchors
    src, dst, w = planner._on("links", "cpu")
    n = len(anchors)
    adj = coo_matrix((w.numpy(), (src.numpy(), dst.numpy())), shape=(n, n)).tocsr()
    g = torch.Generator().manual_seed(0)
    i, j = torch.randint(0, n, (12,), generator=g), torch.randint(0, n, (12,), generator=g)
    j[:6] = j[0]                                                  # shared goals
    nodes = replay_nodes((src, dst, w), n, i, j)
    dist = dijkstra(adj, directed=True, indices=j.numpy())        # (B, N) from each goal
    length = dict(zip(zip(src.tolist(), dst.tolist()), w.tolist()))
    for b in range(len(i)):
        path = torch.unique_consecutive(nodes[b]).tolist()
        assert path[0] == int(i[b]) and path[-1] == int(j[b])
        walked = sum(length[(v, u)] for u, v in zip(path, path[1:]))   # links point goal-wards
        assert walked == pytest.approx(dist[b, int(i[b])], rel=1e-12)


def test_cached_goal_trees_give_the_paths_of_fresh_ones(snake):
    """The planner's cache of shortest-path trees (one per goal node): a second call, goals
    shared or new, and a cache emptied when full give the paths of an uncached search."""
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data, method="graph")
    links, n = planner._on("links", "cpu"), len(planner._anchors)
    g = torch.Generator().manual_seed(1)
    trees: dict = {}
    for _ in range(3):
        i, j = torch.randint(0, n, (9,), generator=g), torch.randint(0, n, (9,), generator=g)
        j[:4] = 7                                                 # a goal every call shares
        assert torch.equal(replay_nodes(links, n, i, j, trees), replay_nodes(links, n, i, j))
    assert 7 in trees and len(trees) <= 3 * 6
    full = {k: trees[7] for k in range(1000, 1000 + MAX_TREES)}   # room for no other tree
    assert torch.equal(replay_nodes(links, n, i, j, full), replay_nodes(links, n, i, j))
    assert len(full) == len(torch.unique(j))


def test_argmin_reader_matches_torch_first_of_equals():
    buffer = torch.tensor([[3.0, 1.0, 1.0, 2.0], [0.5, 0.5, 0.5, 0.5], [9.0, 8.0, 7.0, -1.0]],
                          dtype=torch.float64)
    read = argmin_reader(buffer)
    assert torch.equal(read(), torch.tensor([1, 0, 3]))
    buffer.copy_(torch.flip(buffer, [1]))                          # the values when called
    assert torch.equal(read(), buffer.argmin(1))
    with sync_free():
        assert torch.equal(argmin_reader(buffer)(), buffer.argmin(1))


def test_nearest_equals_brute_force_in_chunks_and_on_ties(monkeypatch):
    """_ops.nearest (numpy's argmin on the CPU, torch's under the sync-free policy) against
    torch.cdist: same distances, the first of equal points, one table or chunks of it."""
    import torchmanifold._ops as ops
    g = torch.Generator().manual_seed(3)
    points = torch.randn(40, 3, generator=g, dtype=torch.float64)
    points[7] = points[2]                                           # a tie: index 2 wins
    x = torch.cat([points[2:3] + 1e-3, torch.randn(50, 3, generator=g, dtype=torch.float64)])
    ref = torch.cdist(x, points)
    monkeypatch.setattr(ops, "NUMPY_ARGMIN_ENTRIES", 0)           # numpy's argmin at any size
    for chunk in (1 << 16, 200):                                    # one table; chunks of 5 rows
        monkeypatch.setattr(ops, "NEAREST_CHUNK", chunk)
        for policy in (False, True):
            with sync_free(policy):
                dist, idx = nearest(x, points)
            torch.testing.assert_close(dist, ref.min(1).values, atol=1e-12, rtol=0)
            assert torch.equal(idx, ref.argmin(1)) and int(idx[0]) == 2


def test_sync_free_walk_and_replay_equal_the_branching_ones(snake):
    """An accelerator's policy (no host read inside a chunk, the head-on branch for all rows)
    gives the CPU's motions."""
    skill, data, model = snake
    for method in ("walk", "graph"):
        planner = DemonstrationPlanner(model, data, method=method)
        ref = planner.from_start(_starts(skill), skill.goal)
        with sync_free():
            got = planner.from_start(_starts(skill), skill.goal)
        torch.testing.assert_close(got.trajectory, ref.trajectory, atol=1e-12, rtol=0)
        assert torch.equal(got.iterations, ref.iterations)


@pytest.mark.parametrize("method", ["walk", "graph"])
def test_engine_reads_the_host_once_per_chunk(host_syncs, snake, method):
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data, method=method)
    start, goal = _starts(skill)[:3], skill.goal.expand(3, 2).contiguous()
    planner.geodesics(start, goal)                      # build the cached tables
    ell = model.mean_edge_length
    with host_syncs() as s:
        if method == "walk":
            _, end, k = walk(planner._on("walk", "cpu"), start, goal, h_len=ell, ell=ell,
                             join_radius=2.0, cap=400)
        else:
            anchors = planner._anchors
            i, j = nearest(start, anchors)[1], nearest(goal, anchors)[1]
            nodes = replay_nodes(planner._on("links", "cpu"), len(anchors), i, j)
    if method == "walk":
        assert 20 < k < 400
        assert s.total <= k // MIN_CHUNK + 3, (k, s.counts)    # a check per chunk, two to start
    else:
        # Bellman–Ford's checks (every CHECK_EVERY rounds, rounds <= N), torch.unique's, and
        # one for the walk down the trees however long
        assert s.total <= len(anchors) // CHECK_EVERY + 3, s.counts
        assert s.total < nodes.shape[1] // 2, s.counts


@pytest.mark.parametrize("method", ["walk", "graph"])
def test_device_inputs_get_the_cpus_motions(device, snake, method):
    if device.type == "cpu":
        pytest.skip("the reference run is the CPU's")
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data, method=method)
    ref = planner.from_start(_starts(skill), skill.goal)
    got = DemonstrationPlanner(copy.deepcopy(model).to(device), data, method=method).from_start(
        _starts(skill).to(device), skill.goal.to(device))
    assert got.trajectory.device.type == device.type
    torch.testing.assert_close(got.trajectory.cpu(), ref.trajectory,
                               atol=DEVICE_ATOL, rtol=0)
    assert torch.equal(got.iterations.cpu(), ref.iterations)
