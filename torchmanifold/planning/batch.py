"""The queries of a batched iteration that are still running (and, re-exported from
:mod:`torchmanifold._device`, when a solver may branch on its data).

Every solver here iterates all queries at once and lets the converged ones leave the batch, so
that the later iterations work on fewer rows; :class:`ActiveBatch` is that bookkeeping.

See :mod:`torchmanifold._device` for the policy of branching on the data.
"""
from __future__ import annotations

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


__all__ = ["ActiveBatch", "any_rows", "branches_on_data", "sync_free"]
