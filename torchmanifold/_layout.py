"""The two memory layouts of the solvers' per-row algebra, and their primitive operations.

The planning kernels (:mod:`torchmanifold._bases`, :mod:`torchmanifold.planning.steps`, the
features of :class:`~torchmanifold.planning.frames.TangentField`) compute, for every row s of a
batch (a segment, a waypoint, a state), small vectors (D, d or K entries), stacks of them (a
basis) and small matrices. Each kernel is written once, in terms of the operations of a
:class:`Layout`; the layout decides only where the small axes and the rows lie in memory and
how a short contraction runs:

- :data:`ROWS`, rows first: a vector per row is (*rows, n), a stack of k vectors (*rows, n, k)
  (vector j = [..., :, j], the columns of a matrix), a small matrix (*rows, p, q). Products of
  the small axes are batched matrix products: a few operations of any size, the fastest for
  small batches.
- :data:`COLS`, rows last (a structure of arrays): a vector per row is (n, *rows), a stack
  (k, n, *rows) (vector j = [j]), a small matrix (p, q, *rows). A short contraction is a chain
  of fused multiply-adds over contiguous rows (:func:`contract`): more operations, each a
  vectorised loop over all rows, where a batched product of S tiny matrices is bound by its
  few-element inner loops: for thousands of rows this layout wins.

Per-row scalars are (*rows) in both. :func:`~torchmanifold.planning.layout.layout_for` picks the
layout of a solver step from its number of rows.
"""
from __future__ import annotations

import torch

from ._ops import matmul, matvec, rmatvec, row_dot, scaled_eye
from ._scratch import Scratch, Slot, slots  # noqa: F401  (the layouts' buffers)

#: contractions over at most this many terms run as a chain of fused multiply-adds
CHAIN_TERMS = 4


def contract(a: torch.Tensor, b: torch.Tensor, dim: int, out=None) -> torch.Tensor:
    """Σ over ``dim`` of a·b (broadcasting): over a short axis as a chain of fused
    multiply-adds that allocates only the result (a broadcast product of the full size would
    be a temporary as large as the inputs, and fresh memory costs page faults at this size);
    ``out``: a buffer of the result's size, or a :class:`Slot`."""
    n = max(a.shape[dim], b.shape[dim])
    if isinstance(out, Slot):
        shape = torch.broadcast_shapes(a.shape, b.shape)
        out = out.get(shape[:dim] + shape[dim + 1:], a)
    if n > CHAIN_TERMS:
        return torch.sum(a * b, dim, out=out)
    a, b = a.unbind(dim) if a.shape[dim] == n else [a.squeeze(dim)] * n, \
        b.unbind(dim) if b.shape[dim] == n else [b.squeeze(dim)] * n
    out = torch.mul(a[0], b[0], out=out)
    for x, y in zip(a[1:], b[1:]):
        out.addcmul_(x, y)
    return out


class Layout:
    """Where the small axes and the rows of the per-row algebra lie (see the module
    docstring). ``n`` is a vector's length, ``k`` a stack's count; ``out`` arguments take a
    :class:`Slot` (used by :data:`COLS`, ignored by :data:`ROWS`)."""

    name = ""

    def __repr__(self) -> str:
        return f"Layout({self.name!r})"


class RowsFirst(Layout):
    """:data:`ROWS`: small axes last, batched matrix products."""

    name = "rows"

    #: indices of rows (B, T) without the first T, without the last T
    LATER, EARLIER = (slice(None), slice(1, None)), (slice(None), slice(None, -1))

    # vectors ----------------------------------------------------------------
    #: per-row a·b: vectors -> scalars (a, b)
    dot = staticmethod(row_dot)

    def scale(self, v, s):
        """s v: a vector times a per-row scalar."""
        return v * s[..., None]

    def comp(self, v, i):
        """Component i of a vector (a view)."""
        return v[..., i]

    def comps(self, v):
        return v.unbind(-1)

    def join(self, comps):
        """Components -> a vector."""
        return torch.stack(comps, -1)

    def part(self, v, sl):
        """Components ``sl`` of a vector (a view)."""
        return v[..., sl]

    def bcast(self, s):
        """A per-row scalar shaped to broadcast against vectors."""
        return s[..., None]

    def pad_front(self, v, k: int):
        """k zero components, then v."""
        return torch.cat([v.new_zeros(*v.shape[:-1], k), v], -1)

    # stacks and small matrices ------------------------------------------------
    def unstack(self, h):
        """A stack's vectors (contiguous)."""
        return h.transpose(-1, -2).contiguous().unbind(-2)

    def stack(self, vs):
        return torch.stack(vs, -1)

    def count(self, h) -> int:
        """A stack's number of vectors."""
        return h.shape[-1]

    def copy(self, h):
        """A copy of a stack with each vector contiguous."""
        return h.transpose(-1, -2).clone(memory_format=torch.contiguous_format).transpose(-1, -2)

    def entries(self, m):
        """A small matrix's entries per row as nested lists, [i][j] (views)."""
        return [row.unbind(-1) for row in m.unbind(-2)]

    def sub(self, h, comps, vecs):
        """Components ``comps`` of the vectors ``vecs`` of a stack (slices or an index, a
        view)."""
        return h[..., comps, vecs]

    def coords(self, u, v, out=None):
        """Uᵀ v: a stack and a vector -> k coordinates (broadcasting over the rows)."""
        return rmatvec(u, v)

    def combine(self, u, a, out=None):
        """U a = Σ_j a_j u_j: a stack and k coefficients -> a vector (broadcasting over the
        rows)."""
        return matvec(u, a)

    def coords_each(self, u, v, out=None):
        """:meth:`coords` of one stack per row (u: the stacks of :meth:`inner` (·, 2)) and
        vectors over an inner rows axis j: the stack is not copied per j."""
        return matmul(v, u.squeeze(-3))

    def combine_each(self, u, a, out=None):
        """:meth:`combine` of one stack per row (:meth:`inner` (·, 2)) with coefficients over
        an inner rows axis j."""
        return matmul(a, u.squeeze(-3).transpose(-1, -2))

    def combine_shared(self, u, a, out=None):
        """:meth:`combine` of stacks over an inner rows axis j with one coefficient vector
        per row (a: :meth:`inner` (·, 1))."""
        j, n, k = u.shape[-3:]
        return matmul(u.reshape(*u.shape[:-3], j * n, k), a.transpose(-1, -2)).reshape(
            *u.shape[:-3], j, n)

    def gram(self, a, b, out=None):
        """aᵀ b: two stacks -> the (ka, kb) matrix of their vectors' products."""
        return matmul(a.transpose(-1, -2), b)

    def outer(self, v, c):
        """The stack of vectors c_j v."""
        return v[..., :, None] * c[..., None, :]

    def add_outer_(self, m, v, c, value: float = 1.0):
        """m += value · :meth:`outer` (v, c), in place (a product and a sum, unfused)."""
        return m.sub_(self.outer(v, c).mul_(-value))

    def mask(self, h, m):
        """A stack's vectors times the vector m, component by component."""
        return h * m[..., :, None]

    def scale_rows(self, m, s):
        """Row i of a small matrix times component i of s."""
        return m * s[..., :, None]

    def diag(self, v):
        """The diagonal matrix of a vector."""
        return torch.diag_embed(v)

    def add_eye_(self, m):
        m.diagonal(dim1=-2, dim2=-1).add_(1.0)
        return m

    def eye(self, k: int, rows, like, value: float = 1.0):
        """value × the k × k identity per row (read only: an expanded view of a cached one
        here)."""
        return scaled_eye(k, value, like.dtype, like.device).expand(*rows, k, k)

    def swap(self, x):
        """A stack as vectors over an inner rows axis j (vector j), and back: (…, n, k) <->
        (…, k, n) here, (k, n, …) <-> (n, k, …) in :data:`COLS`."""
        return x.transpose(-1, -2)

    def matrix(self, h):
        """A stack as the small matrix whose column j is its vector j."""
        return h

    def solve_small(self, m, v):
        """m x = v per row (LAPACK, ``solve_ex``; rows with a singular m come out non-finite
        or arbitrary)."""
        return torch.linalg.solve_ex(m, v)[0]

    def solve_block_tridiagonal(self, diag, upper, rhs, ridge: float = 0.0):
        """:func:`~torchmanifold._linalg.solve_block_tridiagonal` of systems over the last
        rows axis: diag, upper: (k, k) per row, rhs: (k,) per row, rows (B, n) (upper (B, n−1))."""
        from ._linalg import solve_block_tridiagonal
        return solve_block_tridiagonal(diag, upper, rhs, ridge=ridge)

    def stack_to_rows(self, h):
        """A stack in :data:`ROWS`' form."""
        return h

    def directions(self, moves, t: int):
        """Per segment s of (B, T) paths the c moving directions of waypoint s, then the c of
        waypoint s+1 (0 where fixed), as vectors over rows (S, 2c) (:data:`COLS`: (2c, S)),
        S = B(T−1). moves: the stacks of c vectors at the moving waypoints 1 … n, rows (B, n)."""
        b, n, dim, c = moves.shape
        vt = moves.transpose(-1, -2)                                     # (B, n, c, D)
        w = moves.new_zeros(b, t - 1, 2 * c, dim)
        w[:, 1:, :c] = vt[:, :t - 2]
        w[:, :n, c:] = vt
        return w.reshape(-1, 2 * c, dim)

    # rows ---------------------------------------------------------------------
    def rows_of(self, x, small: int):
        """x's rows shape (``small`` small axes)."""
        return x.shape[:x.dim() - small]

    def flat(self, x, small: int):
        """The rows of x flattened to one axis."""
        return x.reshape(-1, *x.shape[x.dim() - small:])

    def unflat(self, x, small: int, rows):
        return x.reshape(*rows, *x.shape[x.dim() - small:])

    def inner(self, x, small: int):
        """x with a new rows axis of size 1 after its own rows (broadcasts over
        directions s, j laid out as (S, J) here and (J, S) in :data:`COLS`)."""
        return x.unsqueeze(x.dim() - small)

    def pick(self, x, sl, *small):
        """x over rows (B, T) sliced along T and, in one indexing, its small axes."""
        return x[(slice(None), sl) + small]

    # constants and matrices applied to every row ------------------------------
    def apply(self, m, v, bias=None, alpha: float = 1.0, out=None):
        """bias + alpha M v per row: (p, n) constant M, vectors of n -> vectors of p."""
        flat = v if v.dim() == 2 else v.reshape(-1, v.shape[-1])
        if bias is None:
            r = flat @ m.T if alpha == 1.0 else alpha * (flat @ m.T)
        else:
            r = torch.addmm(bias, flat, m.T, alpha=alpha)
        return r if v.dim() == 2 else r.reshape(*v.shape[:-1], m.shape[0])

    def const(self, c, rows: int = 1):
        """A constant (n,) vector (or a scalar) broadcast as a vector."""
        return c

    def from_path(self, path):
        """A rows-first (..., D) tensor (paths (B, T, D), states (B, D)) in this layout."""
        return path

    def to_path(self, x):
        """A vector per row in this layout -> rows first, (..., D)."""
        return x


class RowsLast(Layout):
    """:data:`COLS`: small axes first, chains of multiply-adds over contiguous rows."""

    name = "cols"

    LATER, EARLIER = (Ellipsis, slice(1, None)), (Ellipsis, slice(None, -1))

    def dot(self, a, b):
        return contract(a, b, 0)

    def scale(self, v, s):
        return v * s

    def comp(self, v, i):
        return v[i]

    def comps(self, v):
        return v.unbind(0)

    def join(self, comps):
        return torch.stack(comps, 0)

    def part(self, v, sl):
        return v[sl]

    def bcast(self, s):
        return s

    def pad_front(self, v, k: int):
        return torch.cat([v.new_zeros(k, *v.shape[1:]), v])

    def unstack(self, h):
        return h.unbind(0)

    def stack(self, vs):
        return torch.stack(vs, 0)

    def count(self, h) -> int:
        return h.shape[0]

    def copy(self, h):
        return h.clone(memory_format=torch.contiguous_format)

    def entries(self, m):
        return [row.unbind(0) for row in m.unbind(0)]

    def sub(self, h, comps, vecs):
        return h[vecs, comps]

    def coords(self, u, v, out=None):
        return contract(u, v[None], 1, out)

    def combine(self, u, a, out=None):
        return contract(u, a[:, None], 0, out)

    def coords_each(self, u, v, out=None):
        return self.coords(u, v, out)

    def combine_each(self, u, a, out=None):
        return self.combine(u, a, out)

    def combine_shared(self, u, a, out=None):
        return self.combine(u, a, out)

    def gram(self, a, b, out=None):
        return contract(a[:, None], b[None], 2, out)

    def outer(self, v, c):
        return c[:, None] * v[None]

    def add_outer_(self, m, v, c, value: float = 1.0):
        return m.addcmul_(c[:, None], v[None], value=value)

    def mask(self, h, m):
        return h * m[None]

    def scale_rows(self, m, s):
        return m * s[:, None]

    def diag(self, v):
        return torch.diag_embed(v.movedim(0, -1), dim1=0, dim2=1)

    def add_eye_(self, m):
        m.diagonal(dim1=0, dim2=1).add_(1.0)
        return m

    def eye(self, k: int, rows, like, value: float = 1.0):
        m = like.new_zeros(k, k, *rows)
        m.diagonal(dim1=0, dim2=1).fill_(value)
        return m

    def swap(self, x):
        return x.transpose(0, 1)

    def matrix(self, h):
        return h.transpose(0, 1)

    def solve_small(self, m, v):
        x = torch.linalg.solve_ex(m.movedim((0, 1), (-2, -1)), v.movedim(0, -1))[0]
        return x.movedim(-1, 0)

    def solve_block_tridiagonal(self, diag, upper, rhs, ridge: float = 0.0):
        from ._linalg import solve_block_tridiagonal_cols
        return solve_block_tridiagonal_cols(diag, upper, rhs, ridge=ridge)

    def stack_to_rows(self, h):
        return h.permute(*range(2, h.dim()), 1, 0)

    def directions(self, moves, t: int):
        c, dim, b, n = moves.shape
        vt = moves.transpose(0, 1)                                       # (D, c, B, n)
        w = moves.new_zeros(dim, 2, c, b, t - 1)
        w[:, 0, :, :, 1:] = vt[..., :t - 2]
        w[:, 1, :, :, :n] = vt
        return w.reshape(dim, 2 * c, -1)

    def rows_of(self, x, small: int):
        return x.shape[small:]

    def flat(self, x, small: int):
        return x.reshape(*x.shape[:small], -1)

    def unflat(self, x, small: int, rows):
        return x.reshape(*x.shape[:small], *rows)

    def inner(self, x, small: int):
        return x.unsqueeze(small)

    def pick(self, x, sl, *small):
        return x[small + (slice(None), sl)]

    def apply(self, m, v, bias=None, alpha: float = 1.0, out=None):
        flat = v.reshape(v.shape[0], -1)
        shape = (m.shape[0], flat.shape[1])
        buf = out.get(shape, v) if isinstance(out, Slot) else None
        if bias is None:
            r = torch.mm(m, flat, out=buf)
            if alpha != 1.0:
                r.mul_(alpha)
        else:
            r = torch.addmm(bias[:, None], m, flat, alpha=alpha, out=buf)
        return r.view(m.shape[0], *v.shape[1:])

    def const(self, c, rows: int = 1):
        return c.reshape(c.shape + (1,) * rows) if c.dim() else c

    def from_path(self, path):
        return path.movedim(-1, 0).contiguous()

    def to_path(self, x):
        return x.movedim(0, -1)


ROWS = RowsFirst()
COLS = RowsLast()

__all__ = ["CHAIN_TERMS", "COLS", "Layout", "ROWS", "Scratch", "Slot", "contract", "slots"]
