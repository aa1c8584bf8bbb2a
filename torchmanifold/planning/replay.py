"""Demonstration replay: shortest paths through the neighbourhood graph of the training data
(temporal links along each demonstration, nearest-neighbour or radius links between them), in
torch on the device of the queries (:func:`~..manifold.graph.shortest_paths`, Bellman–Ford).
"""
from __future__ import annotations

import torch

from ..manifold.graph import follow, neighbourhood_graph, shortest_paths


def replay_links(anchors: torch.Tensor, traj: torch.Tensor, *, neighbours: int,
                 radius: float | None, cross_weight: float
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The replay graph's links, both ways: ((2E,) from, (2E,) to, (2E,) lengths), on the
    anchors' device.

    Args:
        anchors: (N, D) training states; traj: (N,) their demonstration ids.
        neighbours: k of the knn links (grown until connected); radius: a radius graph from
            this radius instead (None: knn); cross_weight: factor (>= 1) on the length of the
            links between different demonstrations.
    """
    graph = neighbourhood_graph(anchors, k=neighbours, radius=radius, traj=traj)
    e = graph.edges.to(anchors.device)
    a, b = e[:, 0], e[:, 1]
    length = (anchors[b] - anchors[a]).norm(dim=-1)
    traj = traj.to(anchors.device)
    length = torch.where(traj[a] == traj[b], length, length * cross_weight)
    return torch.cat([a, b]), torch.cat([b, a]), torch.cat([length, length])


#: goal nodes whose shortest-path trees a cache keeps (it is emptied when full)
MAX_TREES = 256


def replay_nodes(links: tuple[torch.Tensor, torch.Tensor, torch.Tensor], num_nodes: int,
                 i: torch.Tensor, j: torch.Tensor, trees: dict | None = None) -> torch.Tensor:
    """Shortest paths from nodes i to nodes j through the links: the trees to the distinct
    goal nodes (each distance its predecessor's plus the link, as in Dijkstra), then every
    query down its tree.

    Args:
        links: :func:`replay_links` (on i's device); num_nodes: N.
        i, j: (B,) start and goal nodes.
        trees: a cache {goal node: (N,) predecessors} for these links, read and filled (a
            planner's goal rarely changes between calls; None: solve every tree).

    Returns:
        (B, L) the nodes from i to j, padded by repeating j.
    """
    with torch.inference_mode():            # no autograd bookkeeping in the rounds
        targets, rows = torch.unique(j, return_inverse=True)              # (G,), (B,)
        nodes = follow(goal_trees(links, num_nodes, targets, trees), i, rows)
    return nodes.clone()                    # an ordinary tensor again


def goal_trees(links: tuple[torch.Tensor, torch.Tensor, torch.Tensor], num_nodes: int,
               targets: torch.Tensor, trees: dict | None) -> torch.Tensor:
    """(G, N) each node's predecessor (its next step, the links pointing away from the goals;
    −1 at the goal) in the shortest-path trees to the (G,) distinct target nodes; those in the
    ``trees`` cache reused, the others solved at once (Bellman–Ford) and stored."""
    if trees is None:
        return to_go(links, num_nodes, targets)[1]
    keys = targets.tolist()
    if not keys:
        return torch.empty(0, num_nodes, dtype=torch.long, device=targets.device)
    missing = [k for k in keys if k not in trees]
    if missing:
        if len(trees) + len(missing) > MAX_TREES:
            trees.clear()
        solved = to_go(links, num_nodes, torch.tensor(missing, device=targets.device))[1]
        trees.update(zip(missing, solved))
    return torch.stack([trees[k] for k in keys])


def to_go(links, num_nodes: int, targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """((G, N) every node's shortest distance to, (G, N) its next step towards) each of the
    (G,) target nodes through the links (Bellman–Ford, :func:`~..manifold.graph.shortest_paths`;
    −1: the target itself, or no path)."""
    src, dst, w = links
    g = targets.shape[0]
    dist = torch.full((g, num_nodes), torch.inf, dtype=w.dtype, device=targets.device)
    dist[torch.arange(g, device=targets.device), targets] = 0.0
    return shortest_paths(src, dst, w, dist)


__all__ = ["MAX_TREES", "goal_trees", "replay_links", "replay_nodes", "to_go"]
