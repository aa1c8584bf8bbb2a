"""The fitting problem split over processes by its neighbour pairs (edges).

Every sum the ALS solver forms over edges — the Θ-step's normal matrix GᵀG and right-hand side
GᵀΔ, the Newton step's gradient and its products with the Schur complement, the data term, the
ε regulariser, the gauge step's Σ εεᵀ — is a sum of per-edge terms. So each process can hold a
contiguous share of the edges, form its partial sums, and one all-reduce gives every process
the full sums; the (K, K) smoothness matrix and the scale are built once from the whole graph
and kept whole. Θ is then the same on every process and equals the one-process fit up to the
rounding of the sums' order.

:class:`EdgeShard` is the injectable part: how partial sums are combined (``reduce``) and
whether this share adds the terms that are not sums over edges (``lead``: exactly one share
does, so that a reduction counts them once). :func:`distributed_shard` makes one over
``torch.distributed`` (gloo on CPU, nccl on GPU); tests inject any other reduction (threads).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import torch


@dataclass(frozen=True)
class EdgeShard:
    """One process's share of the edges and how its partial sums become the full sums.

    Attributes:
        reduce: ``reduce(t) -> t'``: the elementwise sum of ``t`` over all shares (every share
            calls it with a tensor of the same shape, in the same order; it must return the
            same values on every share, so that decisions taken from them agree).
        lead: whether this share adds the terms that are not sums over edges (one share does).
        rank, world: this share's index and the number of shares (for messages and splits).
    """

    reduce: Callable[[torch.Tensor], torch.Tensor]
    lead: bool = True
    rank: int = 0
    world: int = 1


def shard_bounds(num_edges: int, world: int) -> list[tuple[int, int]]:
    """The contiguous edge ranges [start, stop) of ``world`` shares, as equal as possible.

    Raises:
        ValueError: fewer edges than shares (a share would be empty).
    """
    if not isinstance(world, int) or world < 1:
        raise ValueError(f"world: expected a positive integer, got {world!r}")
    if num_edges < world:
        raise ValueError(f"num_edges: expected at least one edge per process ({world}), got "
                         f"{num_edges}")
    cuts = [num_edges * r // world for r in range(world + 1)]
    return list(zip(cuts[:-1], cuts[1:]))


def shard_problem(problem, shard: EdgeShard):
    """This share's part of a (whole) fitting problem: its edges' Δ and features, the whole
    smoothness matrix and scale, and the shard that combines the partial sums.

    Args:
        problem: the whole :class:`.objective.TangentProblem` (E edges).
        shard: the share (``rank`` of ``world``).

    Returns:
        a :class:`.objective.TangentProblem` of E_r ≈ E / world edges with ``shard`` set.
    """
    if problem.shard is not None:
        raise ValueError("problem: expected a whole problem, got one already sharded")
    start, stop = shard_bounds(problem.num_edges, shard.world)[shard.rank]
    return replace(problem, deltas=problem.deltas[start:stop].contiguous(),
                   features=problem.features[start:stop].contiguous(), shard=shard)


def all_reduce_sum(t: torch.Tensor, group=None) -> torch.Tensor:
    """The sum of ``t`` over the processes of ``group`` (torch.distributed), a new tensor."""
    out = t.contiguous().clone()
    torch.distributed.all_reduce(out, op=torch.distributed.ReduceOp.SUM, group=group)
    return out


def distributed_shard(group=None) -> EdgeShard | None:
    """This process's :class:`EdgeShard` over ``torch.distributed`` (the default group), or None
    when it is not initialised or has one process (then nothing is sharded)."""
    dist = torch.distributed
    if not (dist.is_available() and dist.is_initialized()):
        return None
    world = dist.get_world_size(group)
    if world == 1:
        return None
    rank = dist.get_rank(group)
    return EdgeShard(reduce=lambda t: all_reduce_sum(t, group), lead=rank == 0, rank=rank,
                     world=world)


__all__ = ["EdgeShard", "shard_bounds", "shard_problem", "all_reduce_sum", "distributed_shard"]
