"""The walk on a manifold learnt from demonstrations (d = 1): steps along the learnt tangent
field, each projected back from its nearest training state (§IV-C), in torch on the device of
the starts (see :class:`~.demonstration.DemonstrationPlanner` for what the walk does and why).

The loop is written for small batches, where the cost of an operation is its dispatch (it runs
in inference mode, its results returned as ordinary tensors): every
step is a fixed, short sequence of batched operations on precomputed tables (:class:`WalkTables`)
and reads nothing back to the host; the stop rules are applied to the recorded points every few
steps (a chunk), where one host read tells whether any walk is still going. Positions are kept
in homogeneous coordinates [q, 1], so that the nearest-anchor scores ||a||² − 2a·p are one
matrix product and the projection a + u uᵀ(p − a) one multiply-add from a table row.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .._device import branches_on_data
from .._ops import argmin_reader, row_dot
from .trajectory import resample_path

HEAD_ON = 0.9        # cos of the angle beyond which another demonstration's tangent is head-on
MIN_CHUNK = 4        # fewest and most steps between two checks of the stop rules
MAX_CHUNK = 32


@dataclass(frozen=True)
class WalkTables:
    """What the walk needs of the model and the training data, on one device (float64).

    With E = D + 1 (homogeneous coordinates), N training states (anchors), K kernels:

    Attributes:
        weights: (E, K) w_k = (c_k − m)/σ² (m the centres' mean), a zero last row: the RBF
            exponents of q are q·w_k + b_k up to a constant per query.
        theta: (K, E) the learnt field's rows, a zero last column: H(q) ∝ exp(...) @ theta.
        search: (E, N) [−2 aᵀ; ||a||²]: the nearest-anchor scores of [p, 1] (argmin).
        rows: (N, R) per anchor [c (E) | u (E) | bias (K) | demonstration id | lo | hi], with
            u = [u, 0] the unit learnt tangent oriented along its demonstration, c = [a −
            u (u·a), 1] (the projection from a of [p, 1] is c + u (u·p)), bias the exponents'
            b_k − max_k(a·w_k + b_k): exponents near a neither overflow nor underflow, and
            [lo, hi] = u·a ∓ the support radius: u·p is clamped to it, so that the projection
            is never farther than the support radius from a.
    """

    weights: torch.Tensor
    theta: torch.Tensor
    search: torch.Tensor
    rows: torch.Tensor

    @classmethod
    def build(cls, field_, anchors: torch.Tensor, tangents: torch.Tensor,
              demos: torch.Tensor, support: float = math.inf) -> "WalkTables":
        """Tables of a d = 1 field.

        Args:
            field_: the model's :class:`~.frames.TangentField` (float64, on the anchors'
                device); anchors: (N, D) float64; tangents: (N, D) unit oriented tangents
                (the projections' directions u);
            demos: (N,) int64 demonstration ids; support: the support radius (data units).
        """
        n, dt = anchors.shape[0], anchors.dtype
        centres = field_.centres
        sigma2 = field_.sigma * field_.sigma
        mean = centres.mean(0)
        rel = centres - mean
        feat_w = rel.T / sigma2                                                 # (D, K)
        feat_b = -(mean @ rel.T + 0.5 * (rel * rel).sum(-1)) / sigma2           # (K,)
        bias = feat_b - (anchors @ feat_w + feat_b).amax(-1, keepdim=True)      # (N, K)
        zero_row = anchors.new_zeros(n, 1)
        u = torch.cat([tangents, zero_row], 1)                                  # (N, E)
        c = torch.cat([anchors - tangents * (anchors * tangents).sum(1, keepdim=True),
                       zero_row + 1.0], 1)
        along = (anchors * tangents).sum(1, keepdim=True)                       # u·a
        rows = torch.cat([c, u, bias, demos.to(dt)[:, None], along - support, along + support], 1)
        search = torch.cat([-2.0 * anchors.T, (anchors * anchors).sum(1)[None]], 0)
        return cls(torch.cat([feat_w, feat_w.new_zeros(1, feat_w.shape[1])], 0).contiguous(),
                   torch.cat([field_.theta_rows, field_.theta_rows.new_zeros(
                       field_.theta_rows.shape[0], 1)], 1).contiguous(),
                   search.contiguous(), rows.contiguous())


class _Walk:
    """One batched walk: its state and its loop (see :func:`walk`)."""

    def __init__(self, tables: WalkTables, start: torch.Tensor, goal: torch.Tensor,
                 h_len: float, ell: float, join_radius: float, cap: int,
                 own: torch.Tensor | None = None):
        self.t = tables
        b, dim = start.shape
        self.b, self.dim = b, dim
        self.e = e = dim + 1
        self.k = tables.weights.shape[1]
        self.split = [e, e, self.k, 1, 1, 1]
        self.ones = torch.ones(e, 1, dtype=torch.float64, device=start.device)   # (E, 1)
        self.ell2, self.join2 = ell * ell, (join_radius * ell) ** 2
        self.step_len, self.join = h_len, join_radius * ell
        self.cap = cap
        self.branch_free = not branches_on_data(start)   # no host reads inside the chunks
        one = start.new_ones(b, 1, dtype=torch.float64)
        self.goal = torch.cat([goal.detach().double(), one], 1)[:, None]        # (B, 1, E)
        q = torch.cat([start.detach().double(), one], 1)                         # (B, E)
        self.scores = q.new_empty(b, tables.search.shape[1])    # the nearest-anchor scores
        self.nearest = argmin_reader(self.scores)
        # a walk restricted to one demonstration: +inf on every other demonstration's anchors
        self.mask = None if own is None else torch.where(
            tables.rows[:, -3][None] == own.to(tables.rows)[:, None], 0.0, torch.inf)
        self._score(q)
        j = self.nearest()
        self.points = [q]                         # q_0..q_k, (B, E) each
        self.slots = torch.arange(1, MAX_CHUNK + 1, device=start.device)  # a chunk's steps
        self.buffers = [tables.rows.new_empty(b, tables.rows.shape[1]) for _ in range(2)]
        self.views = [buf.split(self.split, 1) for buf in self.buffers]   # [c, u, bias, demo,
        #                                                                    lo, hi]
        self.cur = 0                              # the buffer of the current anchors' rows
        torch.index_select(tables.rows, 0, j, out=self.buffers[0])
        self.orient = self.views[0][1]            # the direction that orients the next step
        rem = row_dot(self.goal[:, 0] - q, self.goal[:, 0] - q)
        self.prev = rem
        self.active = rem > self.ell2
        self.end = torch.where(self.active, cap + 1, 0)

    def _score(self, p: torch.Tensor) -> None:
        """The nearest-anchor scores of the (B, E) points p into ``self.scores``."""
        torch.mm(p, self.t.search, out=self.scores)
        if self.mask is not None:
            self.scores.add_(self.mask)

    def steps(self, n: int) -> None:
        """n steps of every walk: along the oriented field, to its nearest anchor's line (the
        loop's hot path: locals only, no host read where the host may not branch; products
        of the (B, E) rows with shared matrices, row sums as products with ones — batched
        products of tiny matrices cost more per call; the anchors' rows gathered into two
        buffers in turn, whose column views are made once)."""
        t, h_len, ones, buffers, views = self.t, self.step_len, self.ones, self.buffers, self.views
        points, nearest, follow = self.points, self.nearest, self.mask is not None
        q, orient, cur = points[-1], self.orient, self.cur
        c, u, bias, demo, lo, hi = views[cur]
        for _ in range(n):
            h = torch.addmm(bias, q, t.weights).exp_() @ t.theta                # ∝ H(q), (B, E)
            size = torch.linalg.vector_norm(h, dim=1, keepdim=True)
            if follow:       # kept to a demonstration: along u where H(q) is off it
                h = torch.where(((h * u) @ ones).abs_() < HEAD_ON * size, u * size, h)
            # p = q + h_len h/||h||, its sign that of h·orient
            norm = torch.copysign(size, (h * orient) @ ones)
            p = torch.addcdiv(q, h, norm, value=h_len)
            self._score(p)
            j = nearest()                             # nearest anchor (the first of equals)
            prev_demo, cur = demo, 1 - cur
            torch.index_select(t.rows, 0, j, out=buffers[cur])
            c, u, bias, demo, lo, hi = views[cur]
            # §IV-C from a, no farther from a than the support radius
            q_next = torch.addcmul(c, u, ((u * p) @ ones).clamp_(lo, hi))
            if self.branch_free or not torch.equal(demo, prev_demo):
                # another demonstration's tangent pointing head-on back along the last step
                # (one that crosses this one the other way): the next step keeps the heading
                changed = demo != prev_demo
                back = q_next - q
                head_on = (u * back) @ ones < -HEAD_ON * torch.linalg.vector_norm(
                    back, dim=1, keepdim=True)
                orient = torch.where(changed & head_on, back, u)
            else:
                orient = u
            q = q_next
            points.append(q)
        self.orient, self.cur = orient, cur

    def check(self, base: int) -> float:
        """The stop rules on the points after ``base``, the walks' ends recorded: the largest
        squared distance to go of the walks still going (0: none is; one host read)."""
        pts = torch.stack(self.points[base + 1:], 1)                              # (B, c, E)
        diff = pts - self.goal
        rem = row_dot(diff, diff)                                                 # (B, c)
        before = torch.cat([self.prev[:, None], rem[:, :-1]], 1)
        stop = ((rem <= self.ell2) | ((rem > before) & (rem <= self.join2))) & self.active[:, None]
        c = rem.shape[1]
        first = torch.where(stop, self.slots[:c], c + 1).amin(1)
        ended = first <= c                               # a stop in the chunk (while active)
        self.end = torch.where(ended, base + first, self.end)
        self.active, self.prev = self.active & ~ended, rem[:, -1]
        return self.left2()

    def left2(self) -> float:
        """The largest squared distance to go of the walks still going (0: none is)."""
        if self.b == 0:
            return 0.0
        return float(torch.where(self.active, self.prev, 0.0).amax())

    def run(self) -> tuple[torch.Tensor, torch.Tensor, int]:
        k, left2 = 0, self.left2()
        while left2 > 0 and k < self.cap:
            # the loop ends when the last walk stops, within join_radius × ℓ of its goal and
            # about a step per h_len away: no check before (checks find the stops of all the
            # steps since the last one; they only set how often the host is read)
            ahead = (math.sqrt(left2) - self.join) / self.step_len
            chunk = min(self.cap - k, max(MIN_CHUNK, min(MAX_CHUNK, int(ahead))))
            self.steps(chunk)
            left2 = self.check(k)
            k += chunk
        return torch.stack(self.points, 1)[..., :self.dim], self.end, k


def walk(tables: WalkTables, start: torch.Tensor, goal: torch.Tensor, *, h_len: float,
         ell: float, join_radius: float, cap: int, own: torch.Tensor | None = None
         ) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Walks from start to goal along the learnt field (d = 1), all at once, on start's device.

    Per step, for every walk: H(q) normalised to length ``h_len`` and oriented like the
    (oriented) tangent of q's anchor — or like the last step where that anchor is on another
    demonstration than the one before and points head-on back along it (cos < −``HEAD_ON``);
    the point p reached, projected from its nearest anchor a: q ← a + u uᵀ(p − a), its offset
    along u clamped to the support radius (``WalkTables.rows``). A walk
    stops at the first step within ℓ of its goal, or where its distance to the goal grows
    again within ``join_radius`` × ℓ; one still going after ``cap`` steps is not converged.
    With ``own``, walk b projects only from the anchors of demonstration ``own[b]``: it follows
    that demonstration instead of hopping to whichever is nearest; it steps along its anchor's
    u instead of H(q) where the two are more than arccos ``HEAD_ON`` apart (|cos| <
    ``HEAD_ON``): such a walk cannot hop to a demonstration H(q) fits better, and stepping
    across its own one it stalls at the support limit. Built for ``own``, the tables' u is the
    demonstration's own direction where the learnt tangent is that far off it
    (:meth:`~.demonstration.DemonstrationPlanner.walk`).

    Args:
        tables: :class:`WalkTables` on start's device.
        start, goal: (B, D) on-manifold starts and goals.
        h_len: the step length; ell: ℓ; join_radius: in ℓ; cap: most steps.
        own: None (every anchor), or (B,) int64 demonstration ids (those of
            ``WalkTables.build``'s ``demos``), each with at least one anchor.

    Returns:
        ((B, k + 1, D) float64 points q_0..q_k (a walk's points after its end step are not
        part of it), (B,) int64 end step (0: the start is within ℓ; cap + 1: not arrived), k).
    """
    with torch.inference_mode():            # no autograd bookkeeping in the hot loop
        points, end, k = _Walk(tables, start, goal, h_len, ell, join_radius, cap, own).run()
    return points.clone(), end.clone(), k   # ordinary tensors again


def joined(points: torch.Tensor, end: torch.Tensor, k: int, cap: int, target: torch.Tensor,
           num_points: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Walks (B, k + 1, D) cut at their end step, joined to their targets where they arrived
    (end <= cap) and resampled: ((B, T, D) in target's dtype, (B,) converged, (B,) steps)."""
    converged = end <= cap
    steps = end.clamp_max(k)
    # [q_0..q_k, target]: slot i is q_i up to the end step, then the exact target for a walk
    # that arrived, or its last point repeated for one that did not
    points = torch.cat([points.to(target), target[:, None]], 1)                 # (B, k + 2, D)
    slot = torch.arange(k + 2, device=points.device)[None]                       # (1, L)
    after = torch.where(converged, k + 1, steps)[:, None]
    pick = torch.where(slot <= steps[:, None], slot, after)                      # (B, L)
    polyline = points.gather(1, pick[..., None].expand(-1, -1, points.shape[-1]))
    return resample_path(polyline, num_points), converged, steps


__all__ = ["HEAD_ON", "MAX_CHUNK", "MIN_CHUNK", "WalkTables", "joined", "walk"]
