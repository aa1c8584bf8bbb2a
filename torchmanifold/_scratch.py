"""Buffers for the big per-row tables of a solver step in the rows-last layout
(:data:`torchmanifold._layout.COLS`), kept over the iterations of one solve."""
from __future__ import annotations

import torch


class Scratch:
    """Buffers for the big per-row tables of a solver step, kept over the iterations of one
    solve: allocating them afresh each iteration costs page faults (the C allocator hands
    memory of this size back to the system when it is freed). A buffer serves any request up
    to its size (the batch shrinks as queries converge)."""

    def __init__(self):
        self.buffers: dict = {}

    def get(self, name: str, shape, like: torch.Tensor) -> torch.Tensor:
        """A contiguous (shape) tensor of like's dtype and device (uninitialised)."""
        numel = 1
        for n in shape:
            numel *= n
        buf = self.buffers.get(name)
        if buf is None or buf.numel() < numel or buf.dtype != like.dtype \
                or buf.device != like.device:
            buf = self.buffers[name] = like.new_empty(numel)
        return buf[:numel].view(shape)


class Slot:
    """A named buffer of a :class:`Scratch` whose shape the operation decides."""

    def __init__(self, scratch: Scratch, name: str):
        self.scratch, self.name = scratch, name

    def get(self, shape, like: torch.Tensor) -> torch.Tensor:
        return self.scratch.get(self.name, tuple(shape), like)


class _Slots:
    """``slots.get(name)``: a :class:`Slot` of a scratch."""

    def __init__(self, scratch: Scratch):
        self.scratch = scratch

    def get(self, name: str) -> Slot:
        return Slot(self.scratch, name)


_NO_SLOTS: dict = {}          # .get(name) -> None, without a Python call


def slots(scratch: Scratch | None):
    """An object whose ``get(name)`` is a :class:`Slot` of ``scratch`` (None without one)."""
    return _NO_SLOTS if scratch is None else _Slots(scratch)


__all__ = ["Scratch", "Slot", "slots"]
