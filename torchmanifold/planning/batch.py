"""The queries of a batched iteration that are still running.

Every solver here iterates all queries at once and lets the converged ones leave the batch, so
that the later iterations work on fewer rows; :class:`ActiveBatch` is that bookkeeping.
"""
from __future__ import annotations

import torch


class ActiveBatch:
    """Rows of a batch of B queries still iterating.

    Args:
        b: B; device: where the row indices live.

    Attributes:
        idx: (B',) indices into the full batch of the rows still iterating.
    """

    def __init__(self, b: int, device=None):
        self.idx = torch.arange(b, device=device)

    def __len__(self) -> int:
        return int(self.idx.numel())

    @property
    def empty(self) -> bool:
        """No query is left."""
        return self.idx.numel() == 0

    def leave(self, done: torch.Tensor, *tensors):
        """The rows ``done`` leave the batch.

        Args:
            done: (B',) bool over the current rows.
            tensors: per-row tensors of the current rows (None passes through).

        Returns:
            The tensors without the rows that left (a tuple, in order).
        """
        keep = ~done
        self.idx = self.idx[keep]
        return tuple(None if t is None else t[keep] for t in tensors)


__all__ = ["ActiveBatch"]
