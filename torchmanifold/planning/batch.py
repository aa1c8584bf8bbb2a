"""The queries of a batched iteration that are still running, and when a solver may branch on
its data.

Every solver here iterates all queries at once and lets the converged ones leave the batch, so
that the later iterations work on fewer rows; :class:`ActiveBatch` is that bookkeeping.

A branch on the data (``if bool(mask.any()):``) costs nothing on the CPU and saves the work of
the branch not taken, but on an accelerator it is a host synchronisation that stalls the queue.
:func:`any_rows` is the one place the solvers ask: on the CPU it answers from the data, on any
other device it answers True without looking, and the solver takes the general branch, which is
exact for every row (e.g. the joint-limit path for a batch with no waypoint on a limit). The
only host transfer left in an iteration is its convergence check. :func:`sync_free` forces the
accelerator's policy on the CPU, so that the tests can check it (``tests/sync.py``).
"""
from __future__ import annotations

import contextlib
import threading

import torch

_POLICY = threading.local()


@contextlib.contextmanager
def sync_free(enabled: bool = True):
    """Within the block, the solvers never branch on their data, whatever the device (the policy
    of an accelerator). Used to test the sync-free paths on the CPU."""
    old = getattr(_POLICY, "forced", False)
    _POLICY.forced = enabled
    try:
        yield
    finally:
        _POLICY.forced = old


def branches_on_data(x: torch.Tensor) -> bool:
    """Whether a solver may branch on the values of x (a host read): on the CPU, unless
    :func:`sync_free` is in force."""
    return x.device.type == "cpu" and not getattr(_POLICY, "forced", False)


def any_rows(mask: torch.Tensor | None) -> bool:
    """``bool(mask.any())`` where a host read is free (:func:`branches_on_data`); True without
    reading it elsewhere (the caller's general branch must then be exact for every row); False
    for None."""
    if mask is None:
        return False
    if not branches_on_data(mask):
        return True
    return bool(mask.any())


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
