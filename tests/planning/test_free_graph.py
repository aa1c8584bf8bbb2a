"""The side choice of a detour (planning/obstacles/free_graph.py): the batched shortest path over free
training states against scipy's Dijkstra on a planted plane, and an arm3 query of the obstacle
study whose direct detour takes a link through the disc while the free graph finds the clear
side."""
import math

import numpy as np
import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning.obstacles.clearance import PointTerm
from torchmanifold.planning.obstacles.free_graph import (anchor_edges, free_chains,
                                                         free_graph_paths, free_states)
from torchmanifold.planning.obstacles import ObstacleSettings, Sphere

from .conftest import plane_model

torch.set_num_threads(1)


def sharpest_turn(path: torch.Tensor) -> torch.Tensor:
    d = path[:, 1:] - path[:, :-1]
    cos = (d[:, 1:] * d[:, :-1]).sum(-1) / (d[:, 1:].norm(dim=-1) * d[:, :-1].norm(dim=-1))
    return torch.rad2deg(torch.acos(cos.clamp(-1.0, 1.0))).amax(-1)


def test_free_graph_paths_are_the_shortest_free_paths_batched():
    """Planted plane, 50 anchors, a different cloud of obstacle points per query: every
    anchor the path visits is free, and its length through them equals scipy's Dijkstra over
    the free graph (free nodes, free chords, the ends joined to their 6 nearest free anchors)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    model, a = plane_model()
    anchors = model.anchors
    g = torch.Generator().manual_seed(4)
    b = 4
    pick = torch.randperm(50, generator=g)[:2 * b]
    start, goal = anchors[pick[:b]] + 0.01, anchors[pick[b:]] - 0.01
    mid = 0.5 * (start + goal)
    pts = mid[:, None] + (0.3 * torch.randn(b, 6, 2, generator=g, dtype=torch.float64)) @ a.T
    r = torch.full((b,), 0.2, dtype=torch.float64)
    term = PointTerm(pts, torch.ones(b, 6, dtype=torch.bool), r, 2.0)
    idx = torch.arange(b)
    paths, found = free_graph_paths(model, term, start, goal, idx, 40, factor=1.0)
    assert torch.equal(paths[:, 0], start) and torch.equal(paths[:, -1], goal)
    chain, cost, found_c = free_chains(model, term, start, goal, idx, factor=1.0)
    assert torch.equal(found, found_c)
    edges, length = anchor_edges(model, 6)
    n = len(anchors)
    node_free = free_states(term, anchors.expand(b, -1, -1), idx, 1.0)
    tau = torch.tensor([0.25, 0.5, 0.75], dtype=torch.float64)
    for q in range(b):
        # the oracle: scipy on the same free graph, start = node n, goal = node n + 1
        ok = node_free[q]
        e = edges.numpy()
        a0, a1 = anchors[edges[:, 0]], anchors[edges[:, 1]]
        chord = a0[:, None] + tau[:, None] * (a1 - a0)[:, None]
        c_free = (torch.cdist(chord.reshape(-1, 3), pts[q]).amin(-1) >= 0.2).reshape(-1, 3).all(-1)
        keep = (ok[edges[:, 0]] & ok[edges[:, 1]] & c_free).numpy()
        rows, cols, w = list(e[keep, 0]), list(e[keep, 1]), list(length.numpy()[keep])
        for end, node in ((start[q], n), (goal[q], n + 1)):
            dist = (anchors - end).norm(dim=-1).masked_fill(~ok, math.inf)
            near = dist.topk(6, largest=False)
            for v, dv in zip(near.indices.tolist(), near.values.tolist()):
                seg = end + tau[:, None] * (anchors[v] - end)
                if math.isfinite(dv) and bool((torch.cdist(seg, pts[q]).amin(-1) >= 0.2).all()):
                    rows.append(node), cols.append(v), w.append(dv)
        adj = coo_matrix((w, (rows, cols)), shape=(n + 2, n + 2))
        best = dijkstra(adj, directed=False, indices=n)[n + 1]
        assert bool(found[q]) == bool(np.isfinite(best))
        if not found[q]:
            continue
        assert float(cost[q]) == pytest.approx(best, rel=1e-9)
        # the chain is that path: free anchors, its polyline as long as the cost
        poly = torch.cat([start[q, None], anchors[chain[q]], goal[q, None]])
        assert bool(ok[chain[q]].all())
        assert float((poly[1:] - poly[:-1]).norm(dim=-1).sum()) == pytest.approx(best, rel=1e-9)
        # resampled onto T = 40 waypoints along that polyline (corners cut, never longer)
        assert float((paths[q, 1:] - paths[q, :-1]).norm(dim=-1).sum()) <= best * (1 + 1e-12)
    assert bool(found.any())
    # float32 follows the input: the same chains, a float32 path
    term32 = PointTerm(pts.float(), torch.ones(b, 6, dtype=torch.bool), r.float(), 2.0)
    model32 = model.to(torch.float32)
    chain32, _, found32 = free_chains(model32, term32, start.float(), goal.float(), idx,
                                      factor=1.0)
    paths32, _ = free_graph_paths(model32, term32, start.float(), goal.float(), idx, 40,
                                  factor=1.0)
    assert paths32.dtype == torch.float32 and torch.equal(found32, found)
    assert torch.equal(chain32[found], chain[found])


# query 42 of the full obstacle study on arm3_weighted (fk mode, all links): Algorithm 2 takes
# the tip round the side of the disc where the middle link then crosses it
ARM3_START = [1.1632032992197685, 1.2624970944474199, 0.33067202045224703]
ARM3_GOAL = [0.13562747459811672, 1.115978539310209, 2.081087083059329]
ARM3_DISC = ([-0.05761399133870797, 0.5926879595851914], 0.07175923639268762)


def test_free_graph_finds_the_clear_side_where_the_direct_detour_does_not():
    skill = tm.load_skill("arm3_weighted")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    start = torch.tensor([ARM3_START], dtype=torch.float64)
    goal = torch.tensor([ARM3_GOAL], dtype=torch.float64)
    disc = Sphere(torch.tensor([ARM3_DISC[0]], dtype=torch.float64),
                  torch.tensor([ARM3_DISC[1]], dtype=torch.float64))
    spec = tm.Obstacles(shapes=disc, task=skill, mode="fk")
    kw = dict(num_points=20, obstacles=spec)
    direct = tm.geodesic(model, start, goal, num_points=20, obstacles=spec.replace(
        settings=ObstacleSettings(free_graph=False)))
    assert not bool(direct.clear) and float(direct.min_clearance) < 0   # a link in the disc
    assert not bool(direct.free_graph)
    res = tm.geodesic(model, start, goal, **kw)
    assert bool(res.clear) and bool(res.free_graph)
    assert float(res.min_clearance) >= float(res.clearance)
    assert torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal)
    assert bool(((res.path >= model.lower) & (res.path <= model.upper)).all())
    # waypoints on the learnt manifold: the RMSE against the oracle within a bound of twice the free geodesic's
    from torchmanifold.experiments.geodesic_accuracy import waypoint_rmse

    free = tm.geodesic(model, start, goal, num_points=20)
    rmse = waypoint_rmse(skill, res.path, torch.Generator().manual_seed(0))[0]
    free_rmse = waypoint_rmse(skill, free.path, torch.Generator().manual_seed(0))[0]
    assert float(rmse) <= 2 * float(free_rmse) + 1e-3
    task = skill.task(res.path[0])[None]
    assert float(sharpest_turn(res.path)) <= 30 and float(sharpest_turn(task)) <= 30
    assert float(res.length / free.length) < 1.3
    # the tip passes the disc on the other side: the two tip paths' winding angles about its
    # centre differ by a full turn (both run from the same start to the same goal)

    def winding(path):
        x = skill.task(path[0]) - torch.tensor(ARM3_DISC[0], dtype=torch.float64)
        cross = x[:-1, 0] * x[1:, 1] - x[:-1, 1] * x[1:, 0]
        return float(torch.atan2(cross, (x[:-1] * x[1:]).sum(-1)).sum())

    assert abs(abs(winding(direct.path) - winding(res.path)) - 2 * math.pi) < 0.1


@pytest.mark.parametrize("field, value", [("free_graph", 1), ("graph_neighbours", 0),
                                          ("graph_neighbours", True), ("smooth_task_turn", -0.1),
                                          ("smooth_task_turn", math.inf)])
def test_settings_of_the_side_choice_and_the_task_turn_are_checked(field, value):
    with pytest.raises(ValueError, match=field):
        ObstacleSettings(**{field: value})


def test_an_unconstrained_result_has_no_free_graph_field():
    model, a = plane_model()
    start = (a @ torch.tensor([-1.0, 0.0], dtype=torch.float64))[None]
    goal = (a @ torch.tensor([1.0, 0.0], dtype=torch.float64))[None]
    free = tm.geodesic(model, start, goal, num_points=8)
    assert not isinstance(free, tm.ConstrainedGeodesicResult)
    assert getattr(free, "free_graph", None) is None
    far = tm.geodesic(model, start, goal, num_points=8, obstacles=start + 10.0)
    assert not bool(far.free_graph.any()) and bool(far.clear.all())
