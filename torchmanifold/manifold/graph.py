"""Neighbourhood graph of the training data (§V-A2, §VIII-C).

The tangent-space model learns from differences between *neighbouring* points, so the graph decides
what "neighbouring" means. As in the paper, the neighbourhood (k nearest neighbours, or a radius) is
grown until the graph is one connected component; points of one demonstrated trajectory are always
linked to their successor, since consecutive samples of a motion are neighbours by construction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .._checks import check_matrix
from .._device import branches_on_data


#: rounds of Bellman–Ford between two checks of convergence in :func:`shortest_paths`
CHECK_EVERY = 4


class GraphNotConnectedError(ValueError):
    """The neighbourhood could not be grown into one connected component within its limits."""


@dataclass(frozen=True)
class NeighbourGraph:
    """Undirected neighbourhood graph.

    Attributes:
        edges: (E, 2) int64 index pairs (i < j), each undirected edge once.
        num_points: N, the number of vertices.
        mode: ``"knn"`` or ``"radius"``.
        size: the final k (knn) or radius (radius) after growing.
        mean_length: ℓ, the mean length of the edges measured in state space (the paper's average
            neighbour distance, used as the geodesic step).
    """

    edges: torch.Tensor
    num_points: int
    mode: str
    size: float
    mean_length: float


def _components(n: int, pairs: np.ndarray) -> int:
    if len(pairs) == 0:
        return n
    from scipy.sparse import coo_matrix  # scipy only when used: a lighter import torchmanifold
    from scipy.sparse.csgraph import connected_components
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(adj, directed=False)[0]


def _unique_pairs(pairs: np.ndarray) -> np.ndarray:
    pairs = np.sort(pairs, axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    return np.unique(pairs, axis=0) if len(pairs) else pairs.reshape(0, 2)


def _trajectory_pairs(traj: np.ndarray | None) -> np.ndarray:
    """Pairs (t, t+1) of consecutive samples that share a trajectory id."""
    if traj is None:
        return np.zeros((0, 2), dtype=np.int64)
    idx = np.arange(len(traj) - 1)
    same = traj[1:] == traj[:-1]
    return np.stack([idx[same], idx[same] + 1], axis=1).astype(np.int64)


def breadth_first_tree(edges: torch.Tensor, num_points: int):
    """The breadth-first tree from point 0 of an undirected graph, on the edges' device (it spans
    point 0's component: points of other components are not in it).

    On the CPU it is scipy's ``breadth_first_order``; elsewhere (or within
    :func:`torchmanifold._device.sync_free`) the same tree is built level by level in torch (one
    host read per level, its size): a point's parent is the point of the
    last level that scipy's search would reach it from first — the earliest in the order, by
    its out-edges (``edges[:, 0] → edges[:, 1]``) before its in-edges, then by index — so both
    give the same order and parents.

    Args:
        edges: (E, 2) edges of a graph on ``num_points`` points.
        num_points: N.

    Returns:
        ((R,) the R points reached, in breadth-first order, (N,) each point's parent (−1 for
        the root and for the points not reached), [the number of points at depth 0, 1, ...]),
        on the edges' device.
    """
    n, dev = num_points, edges.device
    if branches_on_data(edges):
        from scipy.sparse import coo_matrix  # scipy only when used: a lighter import
        from scipy.sparse.csgraph import breadth_first_order
        e = edges.detach().numpy()
        adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        order, parent = breadth_first_order(adj, 0, directed=False, return_predecessors=True)
        depth = np.zeros(n, dtype=np.int64)
        for v in order[1:]:                         # BFS order: the parent is already set
            depth[v] = depth[parent[v]] + 1
        parent = np.where(parent < 0, -1, parent)   # scipy marks the root and the unreached
        return (torch.as_tensor(order, dtype=torch.long), torch.as_tensor(parent, dtype=torch.long),
                np.bincount(depth[order]).tolist())
    m = edges.shape[0]
    src = torch.cat([edges[:, 0], edges[:, 1]]).long()
    dst = torch.cat([edges[:, 1], edges[:, 0]]).long()
    out_first = torch.cat([torch.zeros(m, dtype=torch.long, device=dev),
                           torch.ones(m, dtype=torch.long, device=dev)])
    never = torch.iinfo(torch.long).max
    place = torch.zeros(n, dtype=torch.long, device=dev)      # where a point sits in the order
    order = torch.zeros(n, dtype=torch.long, device=dev)
    parent = torch.full((n,), -1, dtype=torch.long, device=dev)
    reached = torch.zeros(n, dtype=torch.bool, device=dev)
    reached[0] = True
    frontier = reached.clone()
    sizes, placed = [1], 1
    while placed < n:
        # per unreached point, the first way the search reaches it: (place of the frontier
        # point, out- before in-edge, the point's index), as one sortable key
        key = torch.where(frontier[src] & ~reached[dst], (place[src] * 2 + out_first) * n + dst,
                          never)
        first = torch.full((n,), never, dtype=torch.long, device=dev)
        first.scatter_reduce_(0, dst, key, "amin")
        new = first < never
        count = int(new.sum())                      # the level's one host read
        if count == 0:                              # the rest is another component
            break
        level = torch.argsort(first)[:count]        # in the order the search reaches them
        order[placed:placed + count] = level
        place[level] = torch.arange(placed, placed + count, device=dev)
        parent = torch.where(new, order[(first // (2 * n)).clamp_max(n - 1)], parent)
        reached, frontier = reached | new, new
        sizes.append(count)
        placed += count
    return order[:placed], parent, sizes


def shortest_paths(src: torch.Tensor, dst: torch.Tensor, weight: torch.Tensor,
                   dist: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """G shortest-path problems on one set of directed links at once, on their device:
    Bellman–Ford relaxation over every link (a scatter-min per round; one host read per
    ``CHECK_EVERY`` rounds: did any distance fall — a round after convergence changes nothing),
    then each node's predecessor.

    Each distance is its predecessor's plus the link, as in Dijkstra, so the trees are
    Dijkstra's up to exact ties (the least such predecessor is taken).

    Args:
        src, dst: (L,) the links' ends.
        weight: (L,) or (G, L) their lengths (inf: no link).
        dist: (G, N) the initial distances: 0 (or an offset) at the sources, inf elsewhere.

    Returns:
        ((G, N) the shortest distances, (G, N) each node's predecessor: −1 where the initial
        distance is not improved on (the sources) and for the unreachable nodes).
    """
    g, n = dist.shape
    start = dist
    index = dst.expand(g, -1)
    # the G problems as one of G·N nodes and G·L links: flat gathers and scatters per round
    offset = (torch.arange(g, device=dist.device) * n)[:, None]
    flat_src, flat_dst = (src + offset).reshape(-1), (dst + offset).reshape(-1)
    flat_w = weight.expand(g, -1).reshape(-1)
    flat = dist.reshape(-1)
    for _ in range(0, n, CHECK_EVERY):
        last = flat
        for _ in range(CHECK_EVERY):
            flat = flat.scatter_reduce(0, flat_dst, flat.index_select(0, flat_src) + flat_w,
                                       "amin")
        if bool((flat == last).all()):          # one host read per CHECK_EVERY rounds
            break
    dist = flat.view(g, n)
    tight = torch.isfinite(dist[:, dst]) & (dist[:, src] + weight == dist[:, dst])
    pred = torch.full((g, n), n, dtype=torch.long, device=dist.device).scatter_reduce(
        1, index, torch.where(tight, src.expand(g, -1), n), "amin")
    source = torch.isfinite(start) & (start <= dist)
    return dist, torch.where(source | (pred == n), -1, pred)


def follow(pred: torch.Tensor, node: torch.Tensor, tree: torch.Tensor | None = None
           ) -> torch.Tensor:
    """Walk predecessor links: (G, N) pred (−1: stop) from (B,) nodes, walk b in tree
    ``tree[b]`` (default: in tree b, G = B) -> (B, S) the nodes visited, the first one
    included, padded by repeating the last.

    By pointer doubling (the 2^b-th predecessor of every node of every tree, b < log2 N, one
    gather each; several walks in one tree share its table), then every step of every walk at
    once from the binary digits of its index: one host read (the longest walk), however long
    the walks.
    """
    g, n = pred.shape
    b = node.shape[0]
    if tree is None:
        tree = torch.arange(g, device=pred.device)
    base = tree * n                                                            # (B,)
    local = torch.arange(n, device=pred.device)
    offset = (torch.arange(g, device=pred.device) * n)[:, None]
    # the trees as one table of G·N nodes; a stop loops onto itself
    jump = (torch.where(pred < 0, local, pred) + offset).reshape(-1)
    jumps = [jump]                                   # jumps[i]: the 2^i-th predecessor
    while (1 << len(jumps)) < n:
        jumps.append(jumps[-1].index_select(0, jumps[-1]))
    at, steps = node + base, torch.zeros_like(node)
    root = jumps[-1].index_select(0, jumps[-1].index_select(0, at)) if n > 1 else at
    for i in reversed(range(len(jumps))):      # the steps before each walk's last node
        ahead = jumps[i].index_select(0, at)
        move = ahead != root
        at = torch.where(move, ahead, at)
        steps = steps + move.long() * (1 << i)
    length = steps + (at != root).long()                                       # (B,)
    s = int(length.max()) + 1 if b else 1            # the one host read
    count = torch.minimum(torch.arange(s, device=pred.device)[None], length[:, None])  # (B, S)
    out = (node + base)[:, None].expand(b, s).contiguous()
    for i in range(len(jumps)):
        if (1 << i) >= s:
            break
        out = torch.where(((count >> i) & 1).bool(),
                          jumps[i].index_select(0, out.reshape(-1)).view(b, s), out)
    return out - base[:, None]


def knn(points: torch.Tensor, k: int, chunk_bytes: int = 1 << 26,
        method: str = "auto") -> torch.Tensor:
    """The k nearest points of every point, itself first, on the points' device.

    On the CPU a k-d tree (scipy's cKDTree, O(N log N)); on an accelerator a brute-force search
    in row chunks (a (chunk, N) distance table of at most ``chunk_bytes``, ``topk`` per row),
    which keeps the set-up of fitting on the device of its data. Ties between equally distant
    points may be broken differently by the two.

    Args:
        points: (N, D); k: neighbours per point, 1 <= k <= N (the point itself included).
        method: ``"auto"`` (by device), ``"tree"`` or ``"search"``.

    Returns:
        (N, k) int64 indices, nearest first, on the points' device.
    """
    n = points.shape[0]
    if method not in ("auto", "tree", "search"):
        raise ValueError(f"method: expected 'auto', 'tree' or 'search', got {method!r}")
    if method == "tree" or (method == "auto" and points.device.type == "cpu"):
        from scipy.spatial import cKDTree  # scipy only when used: a lighter import torchmanifold
        pts = points.detach().cpu().double().numpy()
        idx = cKDTree(pts).query(pts, k=k)[1].reshape(n, k)
        return torch.as_tensor(idx, dtype=torch.int64)
    x = points.detach()
    sq = (x * x).sum(-1)
    rows = max(1, chunk_bytes // (max(n, 1) * x.element_size()))
    out = []
    for lo in range(0, n, rows):
        part = x[lo:lo + rows]
        dist = (sq[lo:lo + rows, None] + sq[None] - 2.0 * part @ x.T).clamp_min(0.0)
        dist[torch.arange(part.shape[0], device=x.device), torch.arange(lo, lo + part.shape[0],
                                                                          device=x.device)] = -1.0
        out.append(dist.topk(k, dim=1, largest=False).indices)     # itself (-1) first
    return torch.cat(out)


def _grown_knn(x: np.ndarray, on_device: torch.Tensor, temporal: np.ndarray, k: int,
               max_k: int) -> tuple[np.ndarray, int]:
    """knn pairs (with the temporal ones) for k = k, k + 1, ... until one component:
    ((E, 2) pairs, the final k). The search runs on the points' device."""
    from scipy.spatial import cKDTree  # scipy only when used: a lighter import torchmanifold
    n = len(x)
    tree = cKDTree(x) if on_device.device.type == "cpu" else None
    size, limit = int(min(k, n - 1)), int(min(max_k, n - 1))
    while True:
        if tree is not None:
            _, nbr = tree.query(x, k=size + 1)  # the first hit is the point itself
        else:                                   # the search on the data's device
            nbr = knn(on_device, size + 1).cpu().numpy()
        pairs = np.stack([np.repeat(np.arange(n), size), nbr[:, 1:].reshape(-1)], axis=1)
        pairs = _unique_pairs(np.concatenate([pairs, temporal]))
        comps = _components(n, pairs)
        if comps == 1:
            return pairs, size
        if size >= limit:
            raise GraphNotConnectedError(
                f"neighbourhood graph: still {comps} connected components with k={size} "
                f"(max_k={max_k}); the data has separate clusters — raise max_k, use a radius, "
                f"or learn one manifold per cluster")
        size += 1


def _grown_radius(x: np.ndarray, temporal: np.ndarray, radius: float, growth: float,
                  max_radius: float | None) -> tuple[np.ndarray, float]:
    """Radius pairs (with the temporal ones), the radius grown by ``growth`` until one
    component: ((E, 2) pairs, the final radius)."""
    from scipy.spatial import cKDTree  # scipy only when used: a lighter import torchmanifold
    tree = cKDTree(x)
    size = float(radius)
    diameter = float(np.linalg.norm(x.max(0) - x.min(0)))
    limit = float(max_radius) if max_radius is not None else diameter * 1.0001
    while True:
        found = tree.query_pairs(size, output_type="ndarray").astype(np.int64)
        pairs = _unique_pairs(np.concatenate([found.reshape(-1, 2), temporal]))
        comps = _components(len(x), pairs)
        if comps == 1:
            return pairs, size
        if size >= limit:
            raise GraphNotConnectedError(
                f"neighbourhood graph: still {comps} connected components at radius {size:.4g} "
                f"(max_radius={limit:.4g}); raise max_radius or use knn")
        size = min(size * growth, limit)


def neighbourhood_graph(points, *, states=None, k: int = 6, radius: float | None = None,
                        traj=None, max_k: int = 50, growth: float = 1.25,
                        max_radius: float | None = None) -> NeighbourGraph:
    """Build the neighbourhood graph, growing it until it is one connected component.

    Args:
        points: (N, n) coordinates in which neighbours are sought: task space (the paper's choice
            for the arm and the KUKA) or state space.
        states: (N, D) states used for the mean edge length ℓ; defaults to ``points``.
        k: initial number of nearest neighbours (knn mode).
        radius: if given, use a radius graph starting at this radius instead of knn.
        traj: (N,) integer trajectory ids; consecutive points with the same id are always linked.
        max_k: largest k tried before giving up (knn mode).
        growth: factor by which the radius grows per round (radius mode).
        max_radius: largest radius tried (radius mode); defaults to the data's diameter.

    Returns:
        The connected graph.

    Raises:
        GraphNotConnectedError: when the limits are reached and the graph still has several
            components.
        ValueError: on bad input (shapes, NaN, fewer than 2 points, k < 1).
    """
    on_device = check_matrix("points", points, min_rows=2, dtype=torch.float64)
    x = on_device.cpu().numpy()
    n = len(x)
    s = x if states is None else check_matrix("states", states, min_rows=n,
                                              dtype=torch.float64).cpu().numpy()
    if len(s) != n:
        raise ValueError(f"states: expected {n} rows like points, got {len(s)}")
    t = None
    if traj is not None:
        t = torch.as_tensor(traj).cpu().numpy()
        if t.shape != (n,):
            raise ValueError(f"traj: expected shape ({n},), got {tuple(t.shape)}")
    if radius is None and (not isinstance(k, (int, np.integer)) or k < 1):
        raise ValueError(f"k: expected a positive integer, got {k!r}")
    if radius is not None and not radius > 0:
        raise ValueError(f"radius: expected a positive number, got {radius!r}")
    if growth <= 1:
        raise ValueError(f"growth: expected a factor > 1, got {growth}")

    temporal = _trajectory_pairs(t)
    if radius is None:
        pairs, size = _grown_knn(x, on_device, temporal, k, max_k)
        mode = "knn"
    else:
        pairs, size = _grown_radius(x, temporal, radius, growth, max_radius)
        mode = "radius"

    lengths = np.linalg.norm(s[pairs[:, 1]] - s[pairs[:, 0]], axis=1)
    keep = lengths > 0  # duplicate points carry no tangent information
    if not keep.any():
        raise ValueError("points: all neighbouring states coincide; no tangent can be learnt")
    pairs = pairs[keep]
    return NeighbourGraph(edges=torch.as_tensor(pairs, dtype=torch.int64), num_points=n,
                          mode=mode, size=size, mean_length=float(lengths[keep].mean()))
