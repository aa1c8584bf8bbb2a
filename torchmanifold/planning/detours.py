"""Smooth detours: a path that clears the obstacles, smoothed on the manifold subject to the
clearance (after Algorithm 2 has cleared it; §IV-B2's curvature smoothing, done as an
optimisation with the clearance as a constraint).

Over tangential moves q_i + U_i a_i of the interior waypoints (U_i orthonormal tangent bases;
endpoints fixed) it minimises, per query,

    F = ½ (T−1)/L₀² Σ_s ||Δ_s||² + ½ w (T−1)³/L₀² Σ_i ||Δ²_i||²
        + ½ μ Σ_rows ω max(0, (1 + η) r − h)² / u²

— err_length (Σ||Δ||², shortest and evenly spaced), the discrete acceleration
Δ²_i = q_{i+1} − 2q_i + q_{i−1} (which spreads every turn over several waypoints) and a one-sided
penalty on the clearance rows of :mod:`.clearance` (every segment's distance to every obstacle
point, or every sampled pose's link capsules to every shape) that starts a buffer η inside the
clearance r. The scalings make F independent of T (a path of length L₀ sampled at any T gives
the same numbers) and of the state units. Each iteration is one Levenberg–Marquardt step on
the Gauss–Newton model ((T−2)d unknowns, one dense solve per query), each waypoint's move capped
at half the mean segment length, made a box step within the joint limits, followed by the
err_M step that keeps the waypoints on the learnt manifold (:func:`.steps.bounded_manifold_step`).
A step is accepted when it lowers F and, for a path that was clear, keeps the whole continuous
path clear (:func:`.clearance.is_clear`) — so a clear path stays clear, and the clearance acts as
a hard constraint; otherwise the damping grows and the step is retried (and a step that left the
clearance doubles that query's μ; a path not yet clear that has converged gets a ten times
stiffer μ and goes on). A query stops when a step gains less than tol relative, its
moves vanish, or the damping runs away.
"""
from __future__ import annotations

import torch

from .._ops import row_dot
from .clearance import is_clear, term_list
from .frames import TangentField, tangent_frames
from .steps import bounded_manifold_step


def _operators(t: int, dtype, device) -> torch.Tensor:
    """(T−1, T) first and (T−2, T) second differences, as (L1ᵀL1, L2ᵀL2): (2, T, T)."""
    eye = torch.eye(t, dtype=dtype, device=device)
    l1 = eye[1:] - eye[:-1]
    l2 = eye[2:] - 2.0 * eye[1:-1] + eye[:-2]
    return torch.stack([l1.T @ l1, l2.T @ l2])


class _Objective:
    """F of the module docstring for a batch of paths, its value and Gauss–Newton model."""

    def __init__(self, term, ref_length: torch.Tensor, t: int, acceleration: float,
                 penalty: float, buffer: float, dtype, device):
        ops = _operators(t, dtype, device)
        scale = (t - 1) / ref_length.clamp_min(torch.finfo(dtype).tiny) ** 2     # (B,)
        self.a_full = (scale[:, None, None] * ops[0]
                       + (acceleration * (t - 1) ** 2) * scale[:, None, None] * ops[1])
        self.term, self.buffer = term, buffer
        self.mu = torch.full(ref_length.shape, float(penalty), dtype=dtype, device=device)
        self.t = t

    def rows(self, path, idx):
        return [tm.rows(path, idx) for tm in term_list(self.term)]

    def _violations(self, rows, idx):
        out = []
        for r in rows:
            thr = ((1.0 + self.buffer) * r.required)[:, None, None]
            v = (thr - r.h).clamp_min(0.0) / r.scale[:, None, None]
            v = torch.where(torch.isfinite(v), v, torch.zeros_like(v))
            w = (self.mu[idx] * r.weight / (self.t - 1))[:, None, None]     # (b, 1, 1)
            out.append((v, w))
        return out

    def value(self, path, idx, rows) -> torch.Tensor:
        a = self.a_full[idx]
        quad = 0.5 * torch.einsum("bij,bid,bjd->b", a, path, path)
        pen = sum(0.5 * (w * v.pow(2)).sum((1, 2)) for v, w in self._violations(rows, idx))
        return quad + pen

    def model(self, path, idx, rows, bases):
        """Gauss–Newton normal matrix and gradient over the interior tangent coordinates:
        ((b, n d, n d), (b, n d)), n = T − 2."""
        b, t, dim = path.shape
        d = bases.shape[-1]
        n = t - 2
        zero = bases.new_zeros(b, 1, dim, d)
        u = torch.cat([zero, bases, zero], 1)                            # (b, T, D, d)
        a = self.a_full[idx]
        h = torch.einsum("bij,bidk,bjdl->bikjl", a, u, u)                # (b, T, d, T, d)
        g = torch.einsum("bidk,bid->bik", u, torch.einsum("bij,bjd->bid", a, path))
        for r, (v, w) in zip(rows, self._violations(rows, idx)):
            act = (v > 0).to(path.dtype)
            gs = r.grad / r.scale[:, None, None, None]                   # ∂h/∂q per row, scaled
            gs = torch.where(torch.isfinite(gs), gs, torch.zeros_like(gs)) * act[..., None]
            # ρ = √w v, ∂ρ/∂q_s = −√w (1 − t) ∇h/u, ∂ρ/∂q_{s+1} = −√w t ∇h/u
            ja = torch.einsum("bsrd,bsdk->bsrk", gs, u[:, :-1]) * (1.0 - r.t)[..., None]
            jb = torch.einsum("bsrd,bsdk->bsrk", gs, u[:, 1:]) * r.t[..., None]
            w = w[..., None]
            haa = w * torch.einsum("bsrk,bsrl->bskl", ja, ja)
            hab = w * torch.einsum("bsrk,bsrl->bskl", ja, jb)
            hbb = w * torch.einsum("bsrk,bsrl->bskl", jb, jb)
            s = torch.arange(t - 1, device=path.device)
            h[:, s, :, s, :] += haa.permute(1, 0, 2, 3)       # advanced dims come first
            h[:, s, :, s + 1, :] += hab.permute(1, 0, 2, 3)
            h[:, s + 1, :, s, :] += hab.transpose(-1, -2).permute(1, 0, 2, 3)
            h[:, s + 1, :, s + 1, :] += hbb.permute(1, 0, 2, 3)
            ga = -w[..., 0] * torch.einsum("bsrk,bsr->bsk", ja, v)
            gb = -w[..., 0] * torch.einsum("bsrk,bsr->bsk", jb, v)
            g[:, :-1] += ga
            g[:, 1:] += gb
        h = h[:, 1:-1, :, 1:-1, :].reshape(b, n * d, n * d)
        return h, g[:, 1:-1].reshape(b, n * d)


def smooth_detours(field: TangentField, path: torch.Tensor, term, ref_length: torch.Tensor, *,
                   acceleration: float, penalty: float, buffer: float, max_iter: int,
                   limits=None, retraction_steps: int = 1, tol: float = 1e-7):
    """Smooth (B, T, D) paths subject to the clearance (see the module docstring).

    Args:
        field: the model's tangent field; term: the obstacle term (:mod:`.clearance`);
        ref_length: (B,) L₀, the unconstrained paths' lengths; acceleration: w; penalty: μ;
        buffer: η; limits: optional joint limits (every move a box step).

    Returns:
        ((B, T, D) smoothed paths, (B,) iterations with an accepted step).
    """
    b, t, dim = path.shape
    d = field.d
    idx = torch.arange(b, device=path.device)
    obj = _Objective(term, ref_length, t, acceleration, penalty, buffer, path.dtype, path.device)
    path = path.clone()
    rows = obj.rows(path, idx)
    value = obj.value(path, idx, rows)
    clear = is_clear(term, path, idx)
    lam = torch.full((b,), 1e-3, dtype=path.dtype, device=path.device)
    done = torch.zeros(b, dtype=torch.bool, device=path.device)
    accepted = torch.zeros(b, dtype=torch.long, device=path.device)
    eye = torch.eye((t - 2) * d, dtype=path.dtype, device=path.device)
    for _ in range(max_iter):
        live = (~done).nonzero().squeeze(-1)
        if live.numel() == 0:
            break
        p = path[live]
        sub = [_take(r, live) for r in rows]
        bases = tangent_frames(field, p[:, 1:-1])[..., :d]
        h, g = obj.model(p, live, sub, bases)
        diag = h.diagonal(dim1=-2, dim2=-1).mean(-1).clamp_min(torch.finfo(p.dtype).tiny)
        step = torch.linalg.solve(h + (lam[live] * diag)[:, None, None] * eye, -g[..., None])[..., 0]
        move = (bases @ step.reshape(len(live), t - 2, d, 1))[..., 0]   # (b, n, D)
        move = torch.where(torch.isfinite(move), move, torch.zeros_like(move))
        seg = (p[:, 1:] - p[:, :-1]).norm(dim=-1).mean(-1)
        size = row_dot(move, move).sqrt().clamp_min(torch.finfo(p.dtype).tiny)
        move = move * (0.5 * seg[:, None] / size).clamp(max=1.0)[..., None]
        inner = p[:, 1:-1]
        if limits is not None:
            move = limits.move(inner, move)
        cand = torch.cat([p[:, :1], inner + move, p[:, -1:]], 1)
        for _ in range(retraction_steps):
            fix = bounded_manifold_step(field, limits, cand, tangent_frames(field, cand[:, 1:-1]))
            fix = torch.where(torch.isfinite(fix).all(-1, keepdim=True), fix, torch.zeros_like(fix))
            if limits is not None:
                fix = limits.move(cand[:, 1:-1], fix)
            cand = torch.cat([cand[:, :1], cand[:, 1:-1] + fix, cand[:, -1:]], 1)
        new_rows = obj.rows(cand, live)
        new_value = obj.value(cand, live, new_rows)
        new_clear = is_clear(term, cand, live)
        lost = clear[live] & ~new_clear           # the step left the clearance: stiffen
        ok = (new_value < value[live]) & ~lost & torch.isfinite(new_value)
        gain = (value[live] - new_value) / value[live].abs().clamp_min(torch.finfo(p.dtype).tiny)
        if bool(ok.any()):
            acc = live[ok]
            path[acc] = cand[ok]
            value[acc] = new_value[ok]
            clear[acc] = new_clear[ok]
            rows = [_put(r, nr, acc, ok) for r, nr in zip(rows, new_rows)]
            accepted[acc] += 1
        lam[live] = torch.where(ok, lam[live] / 3.0, lam[live] * 4.0)
        if bool(lost.any()):                      # a stiffer penalty changes F: re-evaluate
            stiff = live[lost]
            obj.mu[stiff] = obj.mu[stiff] * 2.0
            value[stiff] = obj.value(path[stiff], stiff, [_take(r, stiff) for r in rows])
        still = row_dot(move, move).amax(-1).sqrt() <= 1e-6 * seg   # nothing left to gain
        stuck = (ok & (gain < tol)) | (lam[live] > 1e8) | still
        # a path not yet clear that has converged: the penalty is too soft to clear it
        retry = stuck & ~clear[live] & (obj.mu[live] < 1e8)
        if bool(retry.any()):
            again = live[retry]
            obj.mu[again] = obj.mu[again] * 10.0
            lam[again] = 1e-3
            value[again] = obj.value(path[again], again, [_take(r, again) for r in rows])
        done[live] = (stuck & ~retry) | (obj.mu[live] > 1e12)
    return path, accepted


def _take(rows, idx):
    """The rows of queries idx (a Rows of the full batch)."""
    from dataclasses import replace
    return replace(rows, t=rows.t[idx], h=rows.h[idx], grad=rows.grad[idx],
                   required=rows.required[idx], scale=rows.scale[idx])


def _put(rows, new, acc, ok):
    """Rows of the full batch with those of the accepted queries replaced."""
    from dataclasses import replace
    t, h, grad = rows.t.clone(), rows.h.clone(), rows.grad.clone()
    t[acc], h[acc], grad[acc] = new.t[ok], new.h[ok], new.grad[ok]
    return replace(rows, t=t, h=h, grad=grad)


__all__ = ["smooth_detours"]
