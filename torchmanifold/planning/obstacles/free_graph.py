"""Initial paths through free training states: the side choice of a detour.

Algorithm 2 bends a geodesic around an obstacle on the side its forces push it to. In fk mode
with all links that side can be wrong: the tip goes round the sphere where a link then sweeps
through it, and no push of the waypoints brings the path across to the other side. Here the
side is chosen globally instead: over the model's training states (its anchors, which lie on
the learnt manifold), per query,

1. a neighbour graph of the anchors in state space (:func:`~torchmanifold.manifold.graph.neighbourhood_graph`,
   k nearest, grown until connected; built once per model and cached);
2. the **free** nodes — anchors within the joint limits whose robot (every term of
   :mod:`.clearance`: all link capsules in fk mode, the distance to every obstacle point in
   points mode) keeps (1 + η) × the clearance — and the free edges, whose chord keeps it at
   τ = ¼, ½, ¾;
3. the start and the goal joined to their k nearest free anchors by free chords, and the
   shortest path between them over the free graph, for all queries at once
   (:func:`~torchmanifold.manifold.graph.shortest_paths`: Bellman–Ford on the path's device);
4. the polyline start → anchors → goal resampled to T waypoints evenly by arc length.

:func:`free_graph_detours` takes it onto the manifold by err_M steps and relaxes it with
Algorithm 2 and the detour smoothing from there (which shortens it subject to the clearance);
the obstacle solver (:mod:`.solver`) keeps it where it ends clear and the direct detour did
not.
"""
from __future__ import annotations

import math

import torch

from ..._paths import resample_path
from ...manifold.graph import follow, shortest_paths
from ..trajectory import path_length
from .avoid import avoid, retract
from .clearance import is_clear, required_of, subset, term_list
from .detours import smooth_with

#: Points checked on every chord (besides its ends).
CHORD_SAMPLES = (0.25, 0.5, 0.75)


def anchor_edges(model, k: int = 6) -> tuple[torch.Tensor, torch.Tensor]:
    """The anchors' neighbour graph, cached on the model: ((E, 2) int64 pairs, (E,) lengths)
    on the anchors' device."""
    from ...manifold.graph import neighbourhood_graph

    cache = model.__dict__.setdefault("_free_graph_cache", {})
    key = (int(k), str(model.anchors.device), model.anchors.data_ptr(), model.anchors.shape[0],
           model.anchors.dtype)
    if key not in cache:
        anchors = model.anchors.detach()
        graph = neighbourhood_graph(anchors, k=min(k, anchors.shape[0] - 1))
        e = graph.edges.to(anchors.device)
        cache[key] = (e, (anchors[e[:, 1]] - anchors[e[:, 0]]).norm(dim=-1))
    return cache[key]


def free_states(term, x: torch.Tensor, idx: torch.Tensor, factor: float,
                chunk: int = 512) -> torch.Tensor:
    """(b, n, D) states -> (b, n) bool: every term's clearance at least factor × its
    requirement (in chunks of states, to bound the (b, chunk, M, D) distance tables)."""
    ok = torch.ones(x.shape[:2], dtype=torch.bool, device=x.device)
    for t in term_list(term):
        req = factor * required_of(t, idx, x)[:, None]
        parts = [t.state_clearance(x[:, lo:lo + chunk], idx) for lo in range(0, x.shape[1], chunk)]
        ok &= torch.cat(parts, 1) >= req
    return ok


def _chords_free(term, a: torch.Tensor, b: torch.Tensor, idx: torch.Tensor, factor: float):
    """(bq, E, D) chord ends (or (E, D) shared) -> (bq, E) bool: the chord's samples free."""
    tau = torch.tensor(CHORD_SAMPLES, dtype=a.dtype, device=a.device)
    pts = a[..., None, :] + tau[:, None] * (b - a)[..., None, :]          # (…, E, S, D)
    if pts.dim() == 3:
        pts = pts.expand(len(idx), -1, -1, -1)
    bq, e, s, dim = pts.shape
    return free_states(term, pts.reshape(bq, e * s, dim), idx, factor).reshape(bq, e, s).all(-1)


def free_chains(model, term, start: torch.Tensor, goal: torch.Tensor, idx: torch.Tensor, *,
                factor: float = 1.05, neighbours: int = 6, limits=None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The shortest free paths as anchor chains (steps 1–3 of the module docstring).

    Args:
        model: the TangentSpaceModel; term: the obstacle term (:mod:`.clearance`) whose queries
            ``idx`` are planned; start, goal: (b, D); idx: (b,) the queries' numbers in term;
        factor: the free states keep factor × the clearance; neighbours: k of the graph and of
            the start's and goal's links; limits: optional joint limits (their ``lower`` and
            ``upper``): anchors outside them are not free (chords between free ones stay inside
            the box).

    Returns:
        ((b, L) anchor indices from the start's side to the goal's, padded by repeats; (b,) the
        path's length start → anchors → goal (inf: none found); (b,) bool found).
    """
    anchors = model.anchors.to(start)
    n, dim = anchors.shape
    bq = start.shape[0]
    edges, length = anchor_edges(model, neighbours)
    edges, length = edges.to(start.device), length.to(start)
    node_free = free_states(term, anchors.expand(bq, -1, -1), idx, factor)      # (b, N)
    if limits is not None:
        inside = ((anchors >= limits.lower.to(anchors)) & (anchors <= limits.upper.to(anchors)))
        node_free &= inside.all(-1)[None]
    edge_free = _chords_free(term, anchors[edges[:, 0]], anchors[edges[:, 1]], idx, factor)
    edge_free &= node_free[:, edges[:, 0]] & node_free[:, edges[:, 1]]           # (b, E)
    # the ends' links: their k nearest free anchors by a free chord
    k = min(neighbours, n)
    inf = torch.tensor(math.inf, dtype=start.dtype, device=start.device)

    def links(end):
        dist = torch.cdist(end[:, None], anchors.expand(bq, -1, -1))[:, 0]      # (b, N)
        dist = torch.where(node_free, dist, inf)
        near = dist.topk(k, dim=1, largest=False)
        ok = torch.isfinite(near.values)
        ok &= _chords_free(term, end[:, None].expand(-1, k, -1), anchors[near.indices], idx,
                           factor)
        return near.indices, torch.where(ok, near.values, inf)

    s_idx, s_len = links(start)
    g_idx, g_len = links(goal)
    # shortest paths from the start's links over the free edges, both ways
    src = torch.cat([edges[:, 0], edges[:, 1]])
    dst = torch.cat([edges[:, 1], edges[:, 0]])
    w = torch.where(torch.cat([edge_free, edge_free], 1), torch.cat([length, length])[None], inf)
    dist = torch.full((bq, n), math.inf, dtype=start.dtype, device=start.device)
    dist.scatter_reduce_(1, s_idx, s_len, reduce="amin")
    dist, pred = shortest_paths(src, dst, w, dist)
    total = dist.gather(1, g_idx) + g_len                                # (b, k)
    best, pick = total.min(1)
    found = torch.isfinite(best)
    nodes = follow(pred, g_idx.gather(1, pick[:, None])[:, 0])   # from the goal's anchor back
    return nodes.flip(1), best, found                                    # start side first


def free_graph_paths(model, term, start: torch.Tensor, goal: torch.Tensor, idx: torch.Tensor,
                     num_points: int, *, factor: float = 1.05, neighbours: int = 6, limits=None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """Shortest paths over the free training states (see the module docstring), resampled.

    Args:
        as :func:`free_chains`; num_points: T.

    Returns:
        ((b, T, D) paths with the exact ends — the straight line where none was found, (b,) bool
        found).
    """
    chain, _, found = free_chains(model, term, start, goal, idx, factor=factor,
                                  neighbours=neighbours, limits=limits)
    anchors = model.anchors.to(start)
    poly = torch.cat([start[:, None], anchors[chain], goal[:, None]], 1)
    line = torch.cat([start[:, None], goal[:, None]], 1)
    poly = torch.where(found[:, None, None], poly, line[:, :1].expand(-1, poly.shape[1], -1))
    poly[:, -1] = goal
    out = resample_path(poly, num_points)
    return out, found


def clearance_margin(term, path: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """(b,) the smallest continuous clearance less its requirement over every term."""
    return torch.stack([t.path_clearance(path, idx) - required_of(t, idx, path)
                        for t in term_list(term)]).amin(0)


def free_graph_detours(model, field, problem, term, sel: torch.Tensor, path: torch.Tensor,
                       path0: torch.Tensor, cap: torch.Tensor, limits=None,
                       projection_steps: int = 5):
    """Re-plan the queries sel from the free graph: the shortest free path, err_M steps onto
    the manifold, Algorithm 2 (:mod:`.avoid`), the smoothing (:mod:`.detours`).

    Args:
        model: the TangentSpaceModel; field: its tangent field; problem: the
            :class:`~.problem.ObstacleProblem`; term: its obstacle term for all B queries;
            sel: (s,) the queries; path: (B, T, D) their current paths; path0: (B, T, D) the
            unconstrained ones; cap: (B,) the cap of the obstacle moves; limits: or None.

    Returns:
        ((s,) bool: the new path is better than path[sel] — clear where it was not, or a larger
        clearance; (s', T, D) those paths, (s',) their Algorithm 2 and (s',) smoothing
        iterations), s' = better.sum().
    """
    st = problem.settings
    t = path.shape[1]
    local = torch.arange(len(sel), device=path.device)
    sub = subset(term, sel)
    init, found = free_graph_paths(model, sub, path0[sel, 0], path0[sel, -1], local, t,
                                   factor=1.0 + st.smooth_buffer, neighbours=st.graph_neighbours,
                                   limits=limits)
    init, _ = retract(field, init, projection_steps, limits)   # the chords onto the manifold
    cand, _, _, iters = avoid(field, init, sub, cap[sel], st, limits)
    smooth = torch.zeros_like(iters)
    if st.smooth_iter > 0:
        cand, smooth = smooth_with(field, st, sub, cand, path_length(path0[sel]), limits,
                                   problem.task_point)
    new_clear = is_clear(sub, cand, local)
    old_clear = is_clear(sub, path[sel], local)
    better = found & ((new_clear & ~old_clear) | (~old_clear & ~new_clear
                                                  & (clearance_margin(sub, cand, local)
                                                     > clearance_margin(sub, path[sel], local))))
    return better, cand[better], iters[better], smooth[better]


__all__ = ["anchor_edges", "clearance_margin", "free_chains", "free_graph_detours",
           "free_graph_paths", "free_states"]
