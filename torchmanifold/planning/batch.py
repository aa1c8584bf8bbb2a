"""The queries of a batched iteration that are still running (and, re-exported from
:mod:`torchmanifold._device`, when a solver may branch on its data).

Every solver here iterates all queries at once and lets the converged ones leave the batch, so
that the later iterations work on fewer rows; :class:`ActiveBatch` is that bookkeeping.

See :mod:`torchmanifold._device` for the policy of branching on the data.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import torch

from .._device import any_rows, branches_on_data, sync_free  # noqa: F401  (the solvers' policy)


class ActiveBatch:
    """Rows of a batch of B queries still iterating.

    Args:
        b: B; device: where the row indices live.

    Attributes:
        idx: (B',) indices into the full batch of the rows still iterating.
    """

    def __init__(self, b: int, device=None):
        self.idx = torch.arange(b, device=device)
        self.size = b

    def __len__(self) -> int:
        return self.size

    @property
    def empty(self) -> bool:
        """No query is left."""
        return self.size == 0

    def leave(self, done: torch.Tensor, *tensors):
        """The rows ``done`` leave the batch (one host read: which rows).

        Args:
            done: (B',) bool over the current rows.
            tensors: per-row tensors of the current rows (None passes through).

        Returns:
            The tensors without the rows that left (a tuple, in order).
        """
        keep = (~done).nonzero().squeeze(-1)
        self.idx = self.idx[keep]
        self.size = int(keep.shape[0])
        return tuple(None if t is None else t[keep] for t in tensors)


def released(*tensors):
    """The tensors, those made under ``torch.inference_mode`` cloned into normal ones (None
    passes through): a solver runs its iterations in inference mode, which spares every
    operation autograd's bookkeeping, and hands back tensors its caller may use under autograd
    and change in place."""
    return tuple(t.clone() if t is not None and t.is_inference() else t for t in tensors)


#: queries a batched entry point solves at a time (:func:`in_chunks`): its working memory then
#: stays bounded however large the batch, and a chunk this large keeps the batched kernels busy
CHUNK_QUERIES = 4096


def in_chunks(solve: Callable, b: int, *inputs):
    """``solve(*inputs)`` for a batch of b queries, CHUNK_QUERIES rows at a time.

    Args:
        solve: the solver of a batch: its tensor inputs (rows first) -> a dataclass whose
            tensor fields hold one row per query (other fields, e.g. its settings, are taken
            from the first chunk).
        b: B, the rows of every tensor input (None inputs pass through).

    Returns:
        The dataclass of the whole batch: each chunk's rows written into tensors allocated
        once (no list of parts concatenated at the end).
    """
    if b <= CHUNK_QUERIES:
        return solve(*inputs)
    out = {}
    first = None
    for lo in range(0, b, CHUNK_QUERIES):
        hi = min(b, lo + CHUNK_QUERIES)
        part = solve(*(x if x is None else x[lo:hi] for x in inputs))
        if first is None:
            first = part
            for f in dataclasses.fields(part):
                v = getattr(part, f.name)
                if isinstance(v, torch.Tensor) and v.dim() > 0 and v.shape[0] == hi - lo:
                    out[f.name] = v.new_empty((b, *v.shape[1:]))
        for name, whole in out.items():
            whole[lo:hi] = getattr(part, name)
    return dataclasses.replace(first, **out)


__all__ = ["CHUNK_QUERIES", "ActiveBatch", "any_rows", "branches_on_data", "in_chunks",
           "released", "sync_free"]
