"""Task-space obstacle shapes: balls and axis-aligned boxes, one set for all queries or one per
query, with their exact signed distance — of points, and of segments (a robot link as a capsule,
:meth:`_Shape.segment_distance`) — and samples of the solid (§IV-B's "no-go" regions)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..._checks import as_float_tensor, check_finite

#: golden-section iterations of the segment–box distance (the bracket shrinks by 0.618 each)
SEGMENT_ITERATIONS = 48


def segment_point_distance(a: torch.Tensor, b: torch.Tensor, o: torch.Tensor
                           ) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact distance of points to segments, broadcast over leading dimensions.

    Args:
        a, b: (..., D) segment ends; o: (..., D) points.

    Returns:
        ((...) distances, (...) the parameter t in [0, 1] of the closest point a + t (b − a)).
    """
    ab = b - a
    den = (ab * ab).sum(-1)
    t = ((o - a) * ab).sum(-1) / den.clamp_min(torch.finfo(ab.dtype).tiny)
    t = torch.where(den > 0, t.clamp(0.0, 1.0), torch.zeros_like(t))
    return (a + t[..., None] * ab - o).norm(dim=-1), t


def _tensor(name: str, value, dtype=torch.float64, device=None) -> torch.Tensor:
    """A shape's numbers as a finite float tensor of the solver's dtype and device."""
    return check_finite(name, as_float_tensor(name, value, dtype=dtype, device=device).detach())


class _Shape:
    """What every task-space shape has: a ``center`` (m,) or (B, m) and :meth:`tensors`."""

    @property
    def dim(self) -> int:
        """m, the task dimension."""
        return _tensor("center", self.center).shape[-1]

    def batch(self) -> int:
        """Bs: 1 for one shape, B for per-query shapes."""
        return max(t.shape[0] for t in self.tensors(torch.float64, None))

    @property
    def device(self) -> torch.device:
        """Where the shape's centre lives (CPU for lists and numbers)."""
        c = self.center
        return c.device if isinstance(c, torch.Tensor) else torch.device("cpu")

    def _draw_device(self, generator: torch.Generator | None) -> torch.device:
        # samples are drawn where the generator lives (CPU by default: the same seed gives the
        # same samples on every device) and moved to the shape's device once
        return generator.device if generator is not None else torch.device("cpu")

    def segment_distance(self, a: torch.Tensor, b: torch.Tensor,
                         idx: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Signed distance of segments to the shape (of their closest point; negative when the
        segment enters the shape) — a robot link as a capsule of radius 0.

        The signed distance of a convex shape is convex along a segment, so its minimum over
        t ∈ [0, 1] is found by golden-section search (exact for a sphere, in closed form). The
        parameter t is found without gradients; the distance at it carries them (the envelope
        theorem: d min_t f(t, q)/dq = ∂f/∂q at the minimiser).

        Args:
            a, b: (b, P, m) segment ends; idx: (b,) the queries of per-query shapes.

        Returns:
            ((b, P) signed distances, (b, P) the closest points' t).
        """
        with torch.no_grad():
            lo = torch.zeros(a.shape[:-1], dtype=a.dtype, device=a.device)
            hi = torch.ones_like(lo)
            g = 0.5 * (5.0 ** 0.5 - 1.0)
            ad, bd = a.detach(), b.detach()
            at = lambda t: self.signed_distance(ad + t[..., None] * (bd - ad), idx)  # noqa: E731
            x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
            f1, f2 = at(x1), at(x2)
            for _ in range(SEGMENT_ITERATIONS):
                left = f1 <= f2                      # the minimum lies in [lo, x2]
                hi = torch.where(left, x2, hi)
                lo = torch.where(left, lo, x1)
                new = torch.where(left, hi - g * (hi - lo), lo + g * (hi - lo))
                fn = at(new)
                x1, f1, x2, f2 = (torch.where(left, new, x2), torch.where(left, fn, f2),
                                  torch.where(left, x1, new), torch.where(left, f1, fn))
            t = 0.5 * (lo + hi)
            ends = torch.stack([torch.zeros_like(t), torch.ones_like(t), t], -1)
            vals = torch.stack([at(ends[..., 0]), at(ends[..., 1]), at(t)], -1)
            t = ends.gather(-1, vals.argmin(-1, keepdim=True))[..., 0]
        return self.signed_distance(a + t[..., None] * (b - a), idx), t


@dataclass(frozen=True, eq=False)
class Sphere(_Shape):
    """A ball in task space (a disc for a 2-D task).

    Attributes:
        center: (m,) for every query, or (B, m) one per query (task units).
        radius: a number, or (B,) one per query; > 0.

    The numbers may be tensors, arrays or lists; the solver reads them in its own dtype and
    device.

    Raises:
        ValueError: naming ``center`` or ``radius``: not finite numbers, a ``center`` not (m,)
            or (B, m), a ``radius`` not positive or not a number or (B,).
    """

    center: object
    radius: object

    def __post_init__(self):
        c = _tensor("center", self.center)
        r = _tensor("radius", self.radius)
        if c.dim() not in (1, 2) or c.shape[-1] < 1:
            raise ValueError(f"center: expected shape (m,) or (B, m), got {tuple(c.shape)}")
        if r.dim() > 1 or not bool((r > 0).all()):
            raise ValueError(f"radius: expected a positive number or (B,) positive numbers, "
                             f"got {self.radius!r}")

    def tensors(self, dtype, device) -> tuple[torch.Tensor, torch.Tensor]:
        """((Bs, m) centres, (Bs,) radii), Bs = 1 or B."""
        c = _tensor("center", self.center, dtype, device).reshape(-1, self.dim)
        r = _tensor("radius", self.radius, dtype, device).reshape(-1)
        return c, r

    def signed_distance(self, x: torch.Tensor, idx: torch.Tensor | None = None) -> torch.Tensor:
        """x: (b, P, m) -> (b, P), negative inside; idx: (b,) the queries of per-query shapes."""
        c, r = _select(self.tensors(x.dtype, x.device), idx)
        return (x - c[:, None]).norm(dim=-1) - r[:, None]

    def segment_distance(self, a: torch.Tensor, b: torch.Tensor,
                         idx: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """As :meth:`_Shape.segment_distance`, in closed form (segment to centre, minus r)."""
        c, r = _select(self.tensors(a.dtype, a.device), idx)
        with torch.no_grad():
            _, t = segment_point_distance(a.detach(), b.detach(), c[:, None].expand_as(a))
        return (a + t[..., None] * (b - a) - c[:, None]).norm(dim=-1) - r[:, None], t

    def sample(self, n: int, generator: torch.Generator | None = None,
               surface_fraction: float = 0.5) -> torch.Tensor:
        """n points of the solid: a share on the surface, the rest uniform inside.

        Drawn on the generator's device (CPU without one) and moved once to the shape's.

        Returns:
            (Bs, n, m) float64 on the shape's device.
        """
        dev = self._draw_device(generator)
        c, r = self.tensors(torch.float64, dev)
        bs, m = max(c.shape[0], r.shape[0]), self.dim
        u = torch.randn(bs, n, m, generator=generator, dtype=torch.float64, device=dev)
        u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        ns = int(round(surface_fraction * n))
        rad = torch.rand(bs, n, 1, generator=generator, dtype=torch.float64, device=dev) ** (1.0 / m)
        rad[:, :ns] = 1.0
        return (c[:, None] + r[:, None, None] * rad * u).to(self.device)


@dataclass(frozen=True, eq=False)
class Box(_Shape):
    """An axis-aligned box in task space (a rectangle for a 2-D task).

    Attributes:
        center: (m,) for every query, or (B, m) one per query (task units).
        half_extents: (m,) or (B, m), > 0: half the box's side along each task axis.

    Raises:
        ValueError: naming ``center`` or ``half_extents``: not finite numbers, a ``center`` not
            (m,) or (B, m), ``half_extents`` not positive or of another m than ``center``.
    """

    center: object
    half_extents: object

    def __post_init__(self):
        c = _tensor("center", self.center)
        h = _tensor("half_extents", self.half_extents)
        if c.dim() not in (1, 2):
            raise ValueError(f"center: expected shape (m,) or (B, m), got {tuple(c.shape)}")
        if h.shape[-1] != c.shape[-1] or h.dim() > 2 or not bool((h > 0).all()):
            raise ValueError(f"half_extents: expected {c.shape[-1]} positive numbers (or (B, "
                             f"{c.shape[-1]})) like center, got {self.half_extents!r}")

    def tensors(self, dtype, device) -> tuple[torch.Tensor, torch.Tensor]:
        """((Bs, m) centres, (Bs, m) half extents)."""
        c = _tensor("center", self.center, dtype, device).reshape(-1, self.dim)
        h = _tensor("half_extents", self.half_extents, dtype, device).reshape(-1, self.dim)
        return c, h

    def signed_distance(self, x: torch.Tensor, idx: torch.Tensor | None = None) -> torch.Tensor:
        """x: (b, P, m) -> (b, P), negative inside (exact box distance); idx as for Sphere."""
        c, h = _select(self.tensors(x.dtype, x.device), idx)
        q = (x - c[:, None]).abs() - h[:, None]
        outside = q.clamp_min(0.0).norm(dim=-1)
        inside = q.amax(-1).clamp_max(0.0)
        return outside + inside

    def sample(self, n: int, generator: torch.Generator | None = None,
               surface_fraction: float = 0.5) -> torch.Tensor:
        """n points of the solid (a share on the faces, face chosen by area), drawn on the
        generator's device (CPU without one) and moved once to the shape's: (Bs, n, m)."""
        dev = self._draw_device(generator)
        c, h = self.tensors(torch.float64, dev)
        bs, m = max(c.shape[0], h.shape[0]), self.dim
        u = 2.0 * torch.rand(bs, n, m, generator=generator, dtype=torch.float64, device=dev) - 1.0
        ns = int(round(surface_fraction * n))
        if ns:
            hh = h.expand(bs, m)
            area = torch.stack([torch.prod(torch.cat([hh[:, :k], hh[:, k + 1:]], 1), 1)
                                for k in range(m)], 1) if m > 1 else torch.ones(bs, 1,
                                                                              dtype=torch.float64,
                                                                              device=dev)
            face = torch.multinomial(area, ns, replacement=True, generator=generator)  # (Bs, ns)
            sign = torch.where(torch.rand(bs, ns, generator=generator, device=dev) < 0.5, -1.0, 1.0)
            sel = torch.nn.functional.one_hot(face, m).to(torch.bool)
            u[:, :ns] = torch.where(sel, sign[..., None].to(u), u[:, :ns])
        return (c[:, None] + h[:, None] * u).to(self.device)


SHAPES = (Sphere, Box)


def _select(tensors, idx):
    """Per-query shape tensors (rows > 1) at the queries idx; shared ones (1 row) as they are."""
    if idx is None:
        return tensors
    return tuple(t[idx] if t.shape[0] > 1 else t for t in tensors)


def _as_shapes(obstacles) -> list | None:
    """A shape or a sequence of shapes as a list; None for anything else."""
    if isinstance(obstacles, SHAPES):
        return [obstacles]
    if isinstance(obstacles, (list, tuple)) and obstacles and all(isinstance(o, SHAPES)
                                                                  for o in obstacles):
        return list(obstacles)
    return None


__all__ = ["Box", "SHAPES", "Sphere", "segment_point_distance"]
