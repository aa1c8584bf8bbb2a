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


def replay_nodes(links: tuple[torch.Tensor, torch.Tensor, torch.Tensor], num_nodes: int,
                 i: torch.Tensor, j: torch.Tensor) -> torch.Tensor:
    """Shortest paths from nodes i to nodes j through the links: the trees to the distinct
    goal nodes at once (each distance its predecessor's plus the link, as in Dijkstra), then
    every query down its tree.

    Args:
        links: :func:`replay_links` (on i's device); num_nodes: N.
        i, j: (B,) start and goal nodes.

    Returns:
        (B, L) the nodes from i to j, padded by repeating j.
    """
    src, dst, w = links
    with torch.inference_mode():            # no autograd bookkeeping in the rounds
        targets, rows = torch.unique(j, return_inverse=True)              # (G,), (B,)
        g = targets.shape[0]
        dist = torch.full((g, num_nodes), torch.inf, dtype=w.dtype, device=i.device)
        dist[torch.arange(g, device=i.device), targets] = 0.0
        # the links point away from the goals, so a node's predecessor is its next step
        nodes = follow(shortest_paths(src, dst, w, dist)[1][rows], i)
    return nodes.clone()                    # an ordinary tensor again


__all__ = ["replay_links", "replay_nodes"]
