"""Clearance of a path of waypoints from obstacles, measured on the continuous path.

Two terms, one interface (:class:`PointTerm`, :class:`FKTerm`, and :class:`Terms` of several):

- **points** (state space): the exact distance of every *segment* q_s q_{s+1} to every obstacle
  point (:func:`~.shapes.segment_point_distance`), so that no segment jumps across an obstacle
  whose waypoints are clear; the path is clear when all of them are at least the clearance r.
- **fk** (task space, through forward kinematics): the robot is a chain of capsules along its
  links (:class:`~.links.LinkChain`; or separate points); every segment of the joint-space path
  is sampled k times (τ = j/k, k chosen so that no robot point moves more than half the check
  resolution between samples, see :meth:`FKTerm.set_resolution`) and at every sample the signed
  distance of every link capsule to every shape (:meth:`~.shapes._Shape.segment_distance`,
  exact for a pose) must be at least the margin. Between two samples a robot point moves at
  most ``resolution`` / 2 (to first order), so the true clearance is at most that below the
  reported one.

Each term gives per query the smallest clearance over the path (:meth:`path_clearance`), its
per-state clearance for Algorithm 2's forces, and constraint rows for the smoothing
(:mod:`.detours`): for every segment s and sample r of it the value h, the parameter t of the
sample on the segment and ∇h at it, so that ∂h/∂q_s = (1 − t)∇h and ∂h/∂q_{s+1} = t∇h.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

from ..._ops import row_dot
from ..ik import _task_points
from .shapes import segment_point_distance


@dataclass
class Rows:
    """Constraint rows h >= required of B' paths, per segment s and sample r.

    Attributes:
        t: (b, T−1, R) the sample's place on its segment; h: (b, T−1, R) values (inf: unused);
        grad: (b, T−1, R, D) ∇h at the sample; required: (b,) the clearance; scale: (b,) the
        unit residuals are measured in; weight: per-row weight (rows per segment normalised).
    """

    t: torch.Tensor
    h: torch.Tensor
    grad: torch.Tensor
    required: torch.Tensor
    scale: torch.Tensor
    weight: float


class PointTerm:
    """Obstacle points in state space (Algorithm 2's 𝒪), clearance r (state units)."""

    kind = "points"

    def __init__(self, points: torch.Tensor, mask: torch.Tensor, clearance: torch.Tensor,
                 beta: float):
        self.points, self.mask = points, mask                           # (B, M, D), (B, M)
        self.required = clearance                                        # (B,)
        self.radius = beta * clearance                                   # βr: the force's range
        self.scale = clearance

    # ---------------------------------------------------------------- measures
    def distances(self, x: torch.Tensor, idx: torch.Tensor):
        """x (b, n, D) -> ((b, n, M, D) x − o, (b, n, M) distances; masked points at inf)."""
        diff = x[:, :, None, :] - self.points[idx][:, None]
        dist = diff.norm(dim=-1)
        dist = torch.where(self.mask[idx][:, None], dist, torch.full_like(dist, math.inf))
        return diff, dist

    def state_clearance(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """(b, n, D) -> (b, n) the distance to the nearest obstacle point."""
        return self.distances(x, idx)[1].amin(-1)

    def segment_distances(self, path: torch.Tensor, idx: torch.Tensor):
        """(b, T, D) -> ((b, T−1, M) segment–point distances (masked: inf), (b, T−1, M) t)."""
        a, b = path[:, :-1, None], path[:, 1:, None]
        o = self.points[idx][:, None]
        dist, t = segment_point_distance(a, b, o)
        dist = torch.where(self.mask[idx][:, None], dist, torch.full_like(dist, math.inf))
        return dist, t

    def path_clearance(self, path: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """(b, T, D) -> (b,) the smallest distance of the continuous path to an obstacle point."""
        return self.segment_distances(path, idx)[0].amin((-1, -2))

    def rows(self, path: torch.Tensor, idx: torch.Tensor) -> Rows:
        dist, t = self.segment_distances(path, idx)
        a, b = path[:, :-1, None], path[:, 1:, None]
        c = a + t[..., None] * (b - a)
        diff = c - self.points[idx][:, None]
        grad = diff / dist.clamp_min(torch.finfo(path.dtype).tiny).nan_to_num(posinf=1.0)[..., None]
        return Rows(t, dist, grad, self.required[idx], self.scale[idx], 1.0)

    # ---------------------------------------------------------------- Algorithm 2's force
    def force(self, x: torch.Tensor, idx: torch.Tensor, bases: torch.Tensor, ell: torch.Tensor):
        """The mean repulsion of the points within βr: (b, n, D) (not yet projected)."""
        diff, dist = self.distances(x, idx)
        r = self.radius[idx, None, None]
        push = (r - dist).clamp_min(0.0)                                 # βr − ||q − o||, in range
        inrange = (push > 0).to(x.dtype)
        unit = diff / dist.clamp_min(torch.finfo(x.dtype).tiny)[..., None]
        total = (push[..., None] * unit).sum(-2)
        return total / inrange.sum(-1).clamp_min(1.0)[..., None]


class FKTerm:
    """Task-space shapes against the robot's points or link capsules, margin in task units.

    Args:
        shapes: Sphere/Box list; task: (S, D) -> (S, m) or (S, P, m) robot points (a
            :class:`~.links.LinkChain` is taken as capsules along its links);
        margin: the clearance; beta: the force's range is β × margin (at least ``scale``);
        scale: the residual unit of the smoothing (task units, > 0).
    """

    kind = "fk"

    def __init__(self, shapes: list, task: Callable, margin: float, beta: float, scale: float):
        self.shapes, self.task, self.margin = shapes, task, float(margin)
        self.range = beta * max(self.margin, 0.0)
        self.capsules = bool(getattr(task, "capsules", False))
        self.link_radius = getattr(task, "radius", None)
        self.unit = float(scale)
        self.samples = 1                # k samples per segment (set_resolution)

    # ---------------------------------------------------------------- measures
    def signed(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """(b, n, D) -> (b, n) the smallest signed distance of the robot (its points, or its
        link capsules less their radii) to a shape; differentiable in x."""
        b, n, dim = x.shape
        pts = _task_points(self.task, x.reshape(b * n, dim))             # (b n, P, m)
        p, m = pts.shape[1], pts.shape[2]
        if self.capsules:
            a = pts[:, :-1].reshape(b, n * (p - 1), m)
            e = pts[:, 1:].reshape(b, n * (p - 1), m)
            rad = self.link_radius.to(x).repeat(n)                       # (n (P−1),)
            sd = torch.stack([s.segment_distance(a, e, idx)[0] for s in self.shapes], 0)
            sd = sd.amin(0) - rad
        else:
            sd = torch.stack([s.signed_distance(pts.reshape(b, n * p, m), idx)
                              for s in self.shapes], 0).amin(0)
        return sd.reshape(b, n, -1).amin(-1)

    def state_clearance(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        return self.signed(x, idx)

    @property
    def required(self):
        return None

    def set_resolution(self, path: torch.Tensor, resolution: float, max_samples: int = 24) -> int:
        """Choose k, the samples per segment, so that no robot point moves more than
        resolution / 2 between samples on ``path`` (B, T, D) (twice the motion measured, as the
        path will still move). Returns k."""
        b, t, dim = path.shape
        with torch.no_grad():
            pts = _task_points(self.task, path.reshape(b * t, dim))
        pts = pts.reshape(b, t, pts.shape[1], pts.shape[2])
        move = (pts[:, 1:] - pts[:, :-1]).norm(dim=-1).amax() if t > 1 else path.new_zeros(())
        k = int(math.ceil(4.0 * float(move) / resolution)) if resolution > 0 else max_samples
        self.samples = max(1, min(max_samples, k))
        return self.samples

    def dense(self, path: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(b, T, D) -> ((b, T−1, k+1, D) the samples q_s + τ (q_{s+1} − q_s), (k+1,) τ)."""
        tau = torch.linspace(0.0, 1.0, self.samples + 1, dtype=path.dtype, device=path.device)
        a, b = path[:, :-1, None], path[:, 1:, None]
        return a + tau[:, None] * (b - a), tau

    def path_clearance(self, path: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """(b, T, D) -> (b,) the smallest signed distance over the sampled continuous path."""
        x, _ = self.dense(path)
        b = x.shape[0]
        return self.signed(x.reshape(b, -1, x.shape[-1]), idx).amin(-1)

    def rows(self, path: torch.Tensor, idx: torch.Tensor) -> Rows:
        x, tau = self.dense(path)
        b, s, r, dim = x.shape
        with torch.enable_grad():
            xg = x.detach().requires_grad_(True)
            h = self.signed(xg.reshape(b, s * r, dim), idx)
            grad = torch.autograd.grad(h.sum(), xg)[0]
        like = dict(dtype=path.dtype, device=path.device)
        return Rows(tau.expand(b, s, r), h.detach().reshape(b, s, r), grad,
                    torch.full((b,), self.margin, **like), torch.full((b,), self.unit, **like),
                    1.0 / r)

    # ---------------------------------------------------------------- Algorithm 2's force
    def force(self, x: torch.Tensor, idx: torch.Tensor, bases: torch.Tensor, ell: torch.Tensor):
        """The tangent Gauss–Newton move that zeroes max(0, range − sd) at each waypoint
        (range = β margin), capped at ℓ per step."""
        with torch.enable_grad():
            q = x.detach().requires_grad_(True)
            sd = self.signed(q, idx)                                     # (b, n)
            viol = (max(self.range, self.margin) - sd).clamp_min(0.0)
            grad = torch.autograd.grad(viol.sum(), q)[0]
        viol = viol.detach()
        g_t = (bases @ (bases.transpose(-1, -2) @ grad[..., None]))[..., 0]      # (b, n, D)
        g2 = row_dot(g_t, g_t)
        move = -(viol / g2.clamp_min(torch.finfo(x.dtype).tiny))[..., None] * g_t
        move = torch.where((g2 > 0)[..., None], move, torch.zeros_like(move))
        size = move.norm(dim=-1, keepdim=True)
        cap = ell[:, None, None]
        return move * (cap / torch.maximum(size, cap))


class Terms:
    """Several terms at once (points mode with shapes: the state-space points and the task
    point outside the shapes): clear when every term is; forces add up."""

    def __init__(self, terms: list):
        self.terms = terms
        self.kind = terms[0].kind

    def force(self, x, idx, bases, ell):
        return sum(t.force(x, idx, bases, ell) for t in self.terms)

    def state_clearance(self, x, idx):
        return self.terms[0].state_clearance(x, idx)


def term_list(term) -> list:
    return term.terms if isinstance(term, Terms) else [term]


def required_of(term, idx: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """(b,) the clearance a term requires of queries idx."""
    req = term.required
    if req is None:
        return torch.full(idx.shape, term.margin, dtype=like.dtype, device=like.device)
    return req[idx]


def is_clear(term, path: torch.Tensor, idx: torch.Tensor, poses: bool = True) -> torch.Tensor:
    """(b, T, D) -> (b,) bool: every term's continuous clearance at least its requirement
    (``poses=False``: fk terms only at the waypoints' poses — Algorithm 2's cheaper test, whose
    forces act on the waypoints; the smoothing then clears the poses between them)."""
    ok = torch.ones(path.shape[0], dtype=torch.bool, device=path.device)
    for t in term_list(term):
        if poses or t.kind == "points":
            low = t.path_clearance(path, idx)
        else:
            low = t.state_clearance(path, idx).amin(-1)
        ok = ok & (low >= required_of(t, idx, path))
    return ok


def subset(term, sel: torch.Tensor):
    """The term restricted to the queries sel (their per-query tensors; shapes index by the
    queries' original numbers, so per-query shapes are taken at sel)."""
    if isinstance(term, Terms):
        return Terms([subset(t, sel) for t in term.terms])
    if isinstance(term, PointTerm):
        out = PointTerm(term.points[sel], term.mask[sel], term.required[sel], 1.0 + 1e-9)
        out.radius, out.scale = term.radius[sel], term.scale[sel]
        return out
    return _SelectedFK(term, sel)


class _SelectedFK:
    """An FKTerm seen through a subset of its queries (idx of the subset -> the original)."""

    def __init__(self, term: FKTerm, sel: torch.Tensor):
        self._term, self._sel = term, sel
        self.kind, self.margin = term.kind, term.margin

    @property
    def required(self):
        return None

    def __getattr__(self, name):
        fn = getattr(self._term, name)
        if name in ("signed", "state_clearance", "path_clearance", "rows", "force"):
            def call(x, idx, *args):
                return fn(x, self._sel[idx], *args)
            return call
        return fn


__all__ = ["FKTerm", "PointTerm", "Rows", "Terms", "is_clear", "required_of", "subset",
           "term_list"]
