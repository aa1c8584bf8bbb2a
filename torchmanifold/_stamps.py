"""Stamps of tensors: results cached on a model for as long as its tensors stay the same.

A stamp keeps a view of the tensor, so that its storage is not freed and handed to another
tensor unnoticed, and its version counter, which every in-place change bumps.
"""
from __future__ import annotations

import torch


def cacheable(*tensors: torch.Tensor | None) -> bool:
    """Whether the tensors can be stamped: none was made in inference mode (such tensors have
    no version counter)."""
    return not any(t is not None and t.is_inference() for t in tensors)


def stamp(t: torch.Tensor | None):
    """The stamp of t (None for None); t from :func:`cacheable` tensors."""
    return None if t is None else (t.detach(), t._version)


def unchanged(t: torch.Tensor | None, kept) -> bool:
    """Whether t is the tensor whose stamp is ``kept``, unchanged since."""
    if t is None or kept is None:
        return t is None and kept is None
    view, version = kept
    return t.data_ptr() == view.data_ptr() and t._version == version and t.shape == view.shape


__all__ = ["cacheable", "stamp", "unchanged"]
