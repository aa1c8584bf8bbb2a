"""Task-space obstacle shapes: balls and axis-aligned boxes, one set for all queries or one per
query, with their exact signed distance and samples of the solid (§IV-B's "no-go" regions)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .._checks import as_float_tensor, check_finite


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


@dataclass(frozen=True, eq=False)
class Sphere(_Shape):
    """A ball in task space (a disc for a 2-D task).

    Attributes:
        center: (m,) for every query, or (B, m) one per query.
        radius: a number, or (B,) one per query; > 0.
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

    def sample(self, n: int, generator: torch.Generator | None = None,
               surface_fraction: float = 0.5) -> torch.Tensor:
        """n points of the solid: a share on the surface, the rest uniform inside.

        Returns:
            (Bs, n, m) float64.
        """
        c, r = self.tensors(torch.float64, None)
        bs, m = max(c.shape[0], r.shape[0]), self.dim
        u = torch.randn(bs, n, m, generator=generator, dtype=torch.float64)
        u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        ns = int(round(surface_fraction * n))
        rad = torch.rand(bs, n, 1, generator=generator, dtype=torch.float64) ** (1.0 / m)
        rad[:, :ns] = 1.0
        return c[:, None] + r[:, None, None] * rad * u


@dataclass(frozen=True, eq=False)
class Box(_Shape):
    """An axis-aligned box in task space (a rectangle for a 2-D task).

    Attributes:
        center: (m,) or (B, m); half_extents: (m,) or (B, m), > 0.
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
        """n points of the solid (a share on the faces, face chosen by area). (Bs, n, m)."""
        c, h = self.tensors(torch.float64, None)
        bs, m = max(c.shape[0], h.shape[0]), self.dim
        u = 2.0 * torch.rand(bs, n, m, generator=generator, dtype=torch.float64) - 1.0
        ns = int(round(surface_fraction * n))
        if ns:
            hh = h.expand(bs, m)
            area = torch.stack([torch.prod(torch.cat([hh[:, :k], hh[:, k + 1:]], 1), 1)
                                for k in range(m)], 1) if m > 1 else torch.ones(bs, 1,
                                                                              dtype=torch.float64)
            face = torch.multinomial(area, ns, replacement=True, generator=generator)  # (Bs, ns)
            sign = torch.where(torch.rand(bs, ns, generator=generator) < 0.5, -1.0, 1.0)
            sel = torch.nn.functional.one_hot(face, m).to(torch.bool)
            u[:, :ns] = torch.where(sel, sign[..., None].to(u), u[:, :ns])
        return c[:, None] + h[:, None] * u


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


__all__ = ["Box", "SHAPES", "Sphere"]
