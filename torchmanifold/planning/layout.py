"""Which memory layout a solver step runs in: the one dispatch between the two layouts of
:mod:`torchmanifold._layout`.

Every planning kernel (features, bases, frames, err_length and err_M steps, the Newton pull) is
written once over a :class:`~torchmanifold._layout.Layout`. Rows first (:data:`ROWS`), its
products are a few batched matrix products: the fewest operations, the fastest for small
batches. Rows last (:data:`COLS`), each product is a chain of multiply-adds over all rows: more
operations, each a contiguous vectorised loop, the fastest from :data:`WIDE_MIN_ROWS` rows on.
The joint-limit active set and piecewise models run rows first.
"""
from __future__ import annotations

from .._layout import COLS, ROWS, Layout, Scratch  # noqa: F401  (the solvers' layouts)

#: rows (segments, waypoints or states) from which a solver step runs rows last
WIDE_MIN_ROWS = 1024


def layout_for(field, rows: int, bounded: bool = False) -> Layout:
    """The layout of a step over ``rows`` rows of ``field`` (a TangentField): :data:`COLS`
    from :data:`WIDE_MIN_ROWS` rows on, else :data:`ROWS`; always :data:`ROWS` for a step
    that holds joint limits (``bounded``) or a piecewise model (``field.layout``)."""
    if bounded or field.layout is not None or rows < WIDE_MIN_ROWS:
        return ROWS
    return COLS


__all__ = ["COLS", "ROWS", "Scratch", "WIDE_MIN_ROWS", "layout_for"]
