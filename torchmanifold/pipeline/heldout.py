"""The held-out set on which the pipeline measures the learnt tangent spaces.

The error is :func:`torchmanifold.manifold.dimension.heldout_error`: the fraction of held-out
neighbour differences Δ = xʲ − xⁱ that the model's tangent space at the pair midpoint does not
explain, Σ ||(I − P(x̄)) Δ||² / Σ ||Δ||² (0 is perfect; 1: tangent spaces orthogonal to the data).

Two kinds of held-out pairs:

- ``"pool"``: skills with a fixed target pool (arm3_min_norm's 21 × 31 grid) train on a subsample;
  the pool points not used for training, linked by their own neighbourhood graph, are unseen
  states and unseen pairs.
- ``"edges"``: a random share of the training data's neighbour pairs is kept out of the fit.
- ``"between"``: demonstration skills (no oracle): each demonstration resampled by arc length
  halfway between its N' training points gives N' − 1 unseen states on the demonstrated motion;
  the pairs of consecutive ones are the demonstrated direction there.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from ..manifold.dimension import heldout_error
from ..manifold.graph import NeighbourGraph, neighbourhood_graph

KINDS = ("auto", "pool", "edges", "between", "none")


@dataclass(frozen=True)
class HeldOut:
    """Held-out neighbour pairs.

    Attributes:
        kind: ``"pool"``, ``"edges"`` or ``"none"``.
        states: (N', D) the states the pairs index (None for "none").
        edges: (E', 2) held-out pairs into ``states`` (None for "none").
        description: a short phrase for logs.
    """

    kind: str
    states: torch.Tensor | None = None
    edges: torch.Tensor | None = None
    description: str = "none"

    @property
    def num_pairs(self) -> int:
        return 0 if self.edges is None else int(self.edges.shape[0])

    @property
    def num_points(self) -> int:
        """Distinct states the held-out pairs touch."""
        return 0 if self.edges is None else int(torch.unique(self.edges).numel())

    def error(self, model) -> float:
        """Fraction of the held-out differences off the model's tangent spaces (NaN for "none")."""
        if self.edges is None or self.num_pairs == 0:
            return float("nan")
        return heldout_error(model, self.states.to(model.centres), self.edges)


def split_edges(graph: NeighbourGraph, fraction: float, seed: int
                ) -> tuple[NeighbourGraph, torch.Tensor]:
    """Keep a random share of a graph's edges out.

    Args:
        graph: the full graph (E edges).
        fraction: share held out, 0 < fraction < 1.
        seed: seed of the choice.

    Returns:
        (the graph of the E − E' training edges, (E', 2) held-out edges), with E' =
        round(fraction · E) and at least 1; the two edge sets partition the graph's edges, each
        in the graph's order. The training graph keeps the full graph's other fields (its mean
        edge length ℓ among them) and need not be connected. The same seed gives the same split.

    Raises:
        ValueError: ``fraction`` outside (0, 1), or so large that no training edge is left (the
            message names the argument and its config key ``eval.heldout_fraction``).
    """
    if not 0 < fraction < 1:
        raise ValueError(f"fraction (eval.heldout_fraction): expected a number in (0, 1), got "
                         f"{fraction!r}")
    e = graph.edges.shape[0]
    held = max(1, int(round(fraction * e)))
    if held >= e:
        raise ValueError(f"fraction (eval.heldout_fraction): holding out {held} of {e} edges "
                         f"leaves none to train on")
    perm = torch.randperm(e, generator=torch.Generator().manual_seed(seed))
    train = graph.edges[perm[held:].sort().values]
    return dataclasses.replace(graph, edges=train), graph.edges[perm[:held].sort().values]


def _unused_pool_points(pool, data) -> torch.Tensor:
    """Indices of the pool's points whose task point is not one of the training data's."""
    # exact differences: cdist's matrix-product mode leaves ~1e-8 for identical points
    dist = torch.cdist(pool.x, data.x.to(pool.x), compute_mode="donot_use_mm_for_euclid_dist")
    return torch.nonzero(dist.min(dim=1).values > 1e-12).squeeze(1)


def between_demonstrations(skill, per_demo: int) -> HeldOut:
    """The ``"between"`` held-out set of a demonstration skill trained on ``per_demo`` points per
    demonstration: (S · (per_demo − 1), D) states halfway (by arc length) between the training
    points, and their S · (per_demo − 2) consecutive pairs."""
    if per_demo < 3:
        return HeldOut("none", description="per_demo < 3: no pairs between training points")
    fine = skill.resampled(2 * per_demo - 1)        # even indices: the training points
    mid = fine[:, 1::2]                             # (S, per_demo - 1, D)
    s, t, _ = mid.shape
    start = (torch.arange(s)[:, None] * t + torch.arange(t - 1)[None]).reshape(-1)
    edges = torch.stack([start, start + 1], dim=1)
    return HeldOut("between", mid.reshape(s * t, -1), edges,
                   f"{s * t} demonstration points halfway between the training points, "
                   f"{len(edges)} consecutive pairs")


def make_heldout(kind: str, skill, data, states: torch.Tensor, graph: NeighbourGraph, *,
                 fraction: float = 0.1, seed: int = 0, neighbours: int = 6, space: str = "auto",
                 cache_dir=None, progress: bool = True) -> tuple[NeighbourGraph, HeldOut]:
    """The training graph and the held-out pairs.

    Args:
        kind: ``"auto"`` (pool when the skill has one, between for demonstrations, else edges),
            ``"pool"``, ``"edges"``, ``"between"`` or ``"none"``.
        skill: the skill (its pool, if any).
        data: the training SkillData.
        states: (N, D) training states.
        graph: their full neighbourhood graph.
        fraction: share of edges held out ("edges").
        seed: seed of the edge split.
        neighbours, space: how the held-out pool points are linked (as the training graph).

    Returns:
        (training graph, held-out set). With "pool" or "none" the training graph is ``graph``.
    """
    if kind not in KINDS:
        raise ValueError(f"eval.heldout: expected one of {KINDS}, got {kind!r}")
    demos = hasattr(skill, "demonstrations")
    if kind == "auto":
        kind = ("pool" if getattr(skill, "pool", None) is not None else
                "between" if demos else "edges")
    if kind == "none":
        return graph, HeldOut("none")
    if kind == "between":
        if not demos:
            raise ValueError(f"eval.heldout: 'between' needs a demonstration skill; "
                             f"{skill.name} has an oracle (use 'pool' or 'edges')")
        return graph, between_demonstrations(skill, int(data.meta["per_demo"]))
    if kind == "edges":
        train, held = split_edges(graph, fraction, seed)
        return train, HeldOut("edges", states, held,
                              f"{len(held)} of {graph.edges.shape[0]} neighbour pairs held out")
    if getattr(skill, "pool", None) is None:
        raise ValueError(f"eval.heldout: 'pool' needs a skill with a fixed target pool; "
                         f"{skill.name} has none (use 'edges')")
    pool = skill.pool_dataset(cache_dir=cache_dir, progress=progress)
    unused = _unused_pool_points(pool, data)
    if len(unused) < 2:
        return graph, HeldOut("none", description="every pool point is used for training")
    rest = pool.subset(unused)
    use_task = space == "task" or space == "auto"
    held_graph = neighbourhood_graph(rest.x if use_task else rest.q, states=rest.q, k=neighbours)
    return graph, HeldOut("pool", rest.q, held_graph.edges,
                          f"{len(unused)} pool points not used for training, "
                          f"{held_graph.edges.shape[0]} neighbour pairs")
