"""The oracle's adaptive search (``search="adaptive"`` of :func:`~.oracle.solve_batch`) and its
audit.

The full search runs every spread start of every target. The adaptive one spends them in
blocks: each target first runs its initial guesses and one block of its spread starts; then,
round after round, the current optima of its nearest solved targets warm-start it
(continuation: the optimum moves smoothly with the target, so a neighbour's optimum lies in the
basin of the target's own), each neighbour again whenever its optimum changed; a target whose
best optimum is not yet reached by :data:`AGREE` independent starts (its own starts, or the
optima of distinct neighbours) runs its next block, until its spread starts are spent.

The audit re-solves a random share of the targets with the full search (every spread start,
no early stop, plus the same continuation) and flags those where it found a cheaper state by
more than :data:`AUDIT_TOL` · (1 + |J|). Its extra starts run in the same batches as the
adaptive search's, and an audited target keeps the best state of both searches.
"""
from __future__ import annotations

import math

import torch

from .oracle_settings import OracleSettings
from .oracle_sqp import OracleSolution, _sqp, best_of, spread_starts

#: the spread starts are spent in this many blocks
BLOCKS = 8
#: independent starts that must reach a target's best optimum before it stops
AGREE = 2
#: continuation and block rounds at most
MAX_ROUNDS = 16
#: the audit re-solves at least this many targets of a batch (all of a smaller batch)
AUDIT_MIN = 8
#: the full search's state is cheaper when below J − AUDIT_TOL · (1 + |J|)
AUDIT_TOL = 1e-6


def audit_count(b: int, fraction: float) -> int:
    """Targets of a batch of B the audit re-solves: ceil(fraction · B), at least
    :data:`AUDIT_MIN` (at most B); none for fraction 0."""
    if fraction <= 0 or b == 0:
        return 0
    return min(b, max(AUDIT_MIN, math.ceil(fraction * b)))


class _Rows:
    """Every SQP run of a search, one row each: its target t, its source (a start slot of the
    target, or ``slots + n`` for the optimum of neighbour n), whether the adaptive search counts
    it, and its result."""

    def __init__(self, target, cost, task, lower, upper, settings, slots: int):
        self.args = (cost, task, lower, upper, settings)
        self.target, self.slots = target, slots
        dev, dim = target.device, lower.shape[0]
        self.t = torch.zeros(0, dtype=torch.long, device=dev)
        self.src = torch.zeros(0, dtype=torch.long, device=dev)
        self.fast = torch.zeros(0, dtype=torch.bool, device=dev)
        self.q = torch.zeros(0, dim, dtype=target.dtype, device=dev)
        self.j = torch.zeros(0, dtype=target.dtype, device=dev)
        self.resid = torch.zeros(0, dtype=target.dtype, device=dev)
        self.good = torch.zeros(0, dtype=torch.bool, device=dev)
        self.iters = torch.zeros(0, dtype=torch.long, device=dev)

    def run(self, t, src, fast, starts) -> None:
        """Run the SQP from starts (R, D) for targets t (R,) and keep the rows."""
        if t.numel() == 0:
            return
        cost, task, lower, upper, settings = self.args
        q, j, resid, done, iters = _sqp(starts, self.target[t], cost, task, lower, upper,
                                        settings)
        good = done & (resid <= settings.residual_tol) & torch.isfinite(j)
        for name, new in (("t", t), ("src", src), ("fast", fast), ("q", q), ("j", j),
                          ("resid", resid), ("good", good), ("iters", iters)):
            setattr(self, name, torch.cat([getattr(self, name), new]))

    def best(self, mask: torch.Tensor):
        """Per target, over the good rows in mask (R,): (J (B,), row (B,), -1 where none)."""
        b = self.target.shape[0]
        j = torch.where(self.good & mask, self.j, torch.full_like(self.j, math.inf))
        # the first cheapest row of each target (rows in run order: deterministic)
        by_cost = torch.argsort(j, stable=True)
        order = by_cost[torch.argsort(self.t[by_cost], stable=True)]
        counts = torch.bincount(self.t, minlength=b)
        offsets = torch.cumsum(counts, 0) - counts
        first = torch.where(counts > 0, order[offsets.clamp_max(max(len(order) - 1, 0))]
                            if len(order) else offsets, torch.full_like(offsets, -1))
        j_best = torch.where(first >= 0, j[first.clamp_min(0)] if len(j) else
                             torch.full((b,), math.inf, dtype=j.dtype, device=j.device),
                             torch.full((b,), math.inf, dtype=j.dtype, device=j.device))
        return j_best, torch.where(torch.isfinite(j_best), first, torch.full_like(first, -1))

    def settled(self, settings: OracleSettings) -> torch.Tensor:
        """(B,) bool: the adaptive search's best optimum of each target is reached by at least
        :data:`AGREE` distinct sources."""
        b = self.target.shape[0]
        j_best, row = self.best(self.fast)
        has = row >= 0
        q_best = self.q[row.clamp_min(0)]
        jb, qb = j_best[self.t], q_best[self.t]
        same = (self.fast & self.good & has[self.t]
                & ((self.j - jb).abs() <= AUDIT_TOL * (1 + jb.abs()))
                & ((self.q - qb).norm(dim=-1) <= settings.distinct_tol))
        pairs = torch.unique(self.t[same] * (self.slots + b) + self.src[same])
        count = torch.bincount(pairs // (self.slots + b), minlength=b)
        return has & (count >= AGREE)

    def padded(self, mask: torch.Tensor):
        """The rows in mask as (B, S) tensors, S the most rows of one target (good False in
        the padding): q (B, S, D), J, residual, good, iterations."""
        b = self.target.shape[0]
        t = self.t[mask]
        idx = mask.nonzero().squeeze(-1)[torch.argsort(t, stable=True)]
        counts = torch.bincount(t, minlength=b)
        width = max(int(counts.max()) if counts.numel() else 0, 1)
        offsets = torch.cumsum(counts, 0) - counts
        ts = self.t[idx]
        pos = torch.arange(idx.numel(), device=t.device) - offsets[ts]
        out = []
        for name, fill in (("q", math.nan), ("j", math.inf), ("resid", math.inf),
                           ("good", False), ("iters", 0)):
            v = getattr(self, name)
            pad = torch.full((b, width, *v.shape[1:]), fill, dtype=v.dtype, device=v.device)
            pad[ts, pos] = v[idx]
            out.append(pad)
        return out


def _neighbour_round(rows: _Rows, tried: torch.Tensor, k: int) -> bool:
    """Warm-start every target from the current optima of its k nearest solved targets, where
    that neighbour's optimum got cheaper (by more than :data:`AUDIT_TOL` · (1 + |J|)) since it
    last did; tried (B, B) holds the neighbour's cost then (inf: never). False when there was
    none to run."""
    b = rows.target.shape[0]
    j_best, row = rows.best(torch.ones_like(rows.fast))
    found = row >= 0
    if k == 0 or int(found.sum()) < 2:
        return False
    dist = torch.cdist(rows.target, rows.target)
    dist = dist + torch.where(found, 0.0, math.inf)[None, :]
    dist.fill_diagonal_(math.inf)
    near = dist.topk(min(k, b - 1), largest=False).indices               # (B, k)
    jn = j_best[near]
    fresh = jn < tried.gather(1, near) - AUDIT_TOL * (1 + jn.abs())
    t, n = (torch.isfinite(dist.gather(1, near)) & fresh).nonzero().unbind(-1)
    if t.numel() == 0:
        return False
    nb = near[t, n]
    tried[t, nb] = j_best[nb]
    rows.run(t, rows.slots + nb, torch.ones_like(t, dtype=torch.bool), rows.q[row[nb]])
    return True


def adaptive_search(target, cost, task, lower, upper, settings: OracleSettings,
                    initial: torch.Tensor | None, generator, audit: float) -> OracleSolution:
    """:func:`~.oracle.solve_batch` with ``search="adaptive"`` (see the module docstring).

    The spread starts are the full search's (the same draws from ``generator``); the audited
    targets are then drawn from it (:func:`audit_count` of them).
    """
    b, dev = target.shape[0], target.device
    s = settings.starts
    spread = spread_starts(b, s, lower, upper, generator)
    init = (initial.to(dtype=target.dtype, device=dev)[None].expand(b, -1, -1)
            if initial is not None else spread[:, :0])
    s0 = init.shape[1]
    starts = torch.cat([init, spread], dim=1)                          # (B, S0 + S, D)
    audited = torch.zeros(b, dtype=torch.bool, device=dev)
    audited[torch.randperm(b, generator=generator)[:audit_count(b, audit)].to(dev)] = True
    block = math.ceil(s / BLOCKS) if s else 0
    rows = _Rows(target, cost, task, lower, upper, settings, s0 + s)
    # the first block for everyone, the audited targets' other spread starts beside it
    slot = torch.arange(s0 + s, device=dev)
    first = slot < s0 + block
    pick = first[None, :] | audited[:, None]                           # (B, S0 + S)
    t, src = pick.nonzero().unbind(-1)
    rows.run(t, src, first[src], starts[t, src])
    used = torch.full((b,), s0 + block, dtype=torch.long, device=dev)
    tried = torch.full((b, b), math.inf, dtype=target.dtype, device=dev)
    for _ in range(MAX_ROUNDS):
        if _neighbour_round(rows, tried, settings.neighbour_starts):
            continue
        more = ~rows.settled(settings) & (used < s0 + s)
        if not bool(more.any()):
            break
        # a target no start has solved yet (unreachable, or a small basin) takes all the rest
        _, row = rows.best(torch.ones_like(rows.fast))
        step = torch.where(row >= 0, block, s0 + s)
        nxt = more[:, None] & (slot[None, :] >= used[:, None]) \
            & (slot[None, :] < (used + step)[:, None])
        used = torch.where(more, (used + step).clamp_max(s0 + s), used)
        # an audited target has run them already: they now count for its adaptive search
        rows.fast |= nxt[rows.t, rows.src.clamp_max(s0 + s - 1)] & (rows.src < s0 + s)
        t, src = (nxt & ~audited[:, None]).nonzero().unbind(-1)
        rows.run(t, src, torch.ones_like(t, dtype=torch.bool), starts[t, src])
    sol = best_of(*rows.padded(torch.ones_like(rows.fast)), settings)
    j_fast, _ = rows.best(rows.fast)
    j_all = torch.where(sol.ok, sol.cost, torch.full_like(sol.cost, math.inf))
    cheaper = audited & torch.isfinite(j_all) & (
        ~torch.isfinite(j_fast) | (j_all < j_fast - AUDIT_TOL * (1 + j_fast.abs())))
    sol.audited, sol.audit_cheaper = audited, cheaper
    return sol
