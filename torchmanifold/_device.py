"""When a solver may branch on its data (a host read).

A branch on the data (``if bool(mask.any()):``) costs nothing on the CPU and saves the work of
the branch not taken, but on an accelerator it is a host synchronisation that stalls the queue.
:func:`any_rows` is the one place the solvers ask: on the CPU it answers from the data, on any
other device it answers True without looking, and the solver takes the general branch, which is
exact for every row (e.g. the joint-limit path for a batch with no waypoint on a limit). The
only host transfer left in an iteration is its convergence check. :func:`sync_free` forces the
accelerator's policy on the CPU, so that the tests can check it (the ``host_syncs`` fixture of
``tests/conftest.py``).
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


__all__ = ["any_rows", "branches_on_data", "sync_free"]
