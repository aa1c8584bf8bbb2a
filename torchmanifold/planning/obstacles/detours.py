"""Smooth detours: a path that clears the obstacles, smoothed on the manifold subject to the
clearance (after Algorithm 2 has cleared it; §IV-B2's curvature smoothing, done as an
optimisation with the clearance as a constraint).

Over tangential moves q_i + U_i a_i of the interior waypoints (U_i orthonormal tangent bases;
endpoints fixed) it minimises, per query,

    F = ½ (T−1)/L₀² Σ_s ||Δ_s||² + ½ w (T−1)³/L₀² Σ_i ||Δ²_i||²
        + ½ w_x (T−1) Σ_i Σ_p ||n(δ_{i,p}) − n(δ_{i−1,p})||²
        + ½ μ Σ_rows ω max(0, (1 + η) r − h)² / u²

— err_length (Σ||Δ||², shortest and evenly spaced), the discrete acceleration
Δ²_i = q_{i+1} − 2q_i + q_{i−1} (which spreads every turn over several waypoints), the **turn in
task space** where the model has a task map x(q) (the skill's task point; (S, P, m) maps: every
robot point p), and a one-sided penalty on the clearance rows of :mod:`.clearance` (every
segment's distance to every obstacle point, or every sampled pose's link capsules to every
shape) that starts a buffer η inside the clearance r.

The task-space term acts on the task segments δ_i = x(q_{i+1}) − x(q_i) through their softened
directions n(δ) = δ / √(||δ||² + ε²), ε = 0.1 × the path's mean task segment when the smoothing
starts: ||n(δ_i) − n(δ_{i−1})|| = 2 sin(θ_i/2) for the task-space turn θ_i at waypoint i between
segments longer than ε, and it counts a near-stop of the task point (a segment shorter than ε,
where the direction is undefined) as a turn too. Joint-space smoothness alone does not bound
it: where the task map nearly folds along the path (|J q̇| / |q̇| falls to a few per cent of its
mean) a smooth joint-space path makes the task point turn sharply (kuka_tray: 57° on an
unconstrained geodesic whose joint-space turns stay below 9°). Unlike a task-space acceleration
it does not ask for an even task-space speed, which would fight err_length's even joint-space
spacing wherever the Jacobian's gain varies along the path. The scalings make F independent of T
(a path of length L₀ sampled at any T gives the same numbers) and of the state and task units.

Each iteration is one Levenberg–Marquardt step on the Gauss–Newton model ((T−2)d unknowns, one
dense solve per query; the task term's Jacobian through the task map's, by autograd), each
waypoint's move capped at half the mean segment length, made a box step within the joint
limits, followed by the err_M step that keeps the waypoints on the learnt manifold
(:func:`~torchmanifold.planning.steps.bounded_manifold_step`).
A step is accepted when it lowers F and, for a path that was clear, keeps the whole continuous
path clear (:func:`.clearance.is_clear`) — so a clear path stays clear, and the clearance acts as
a hard constraint; otherwise the damping grows and the step is retried (and a step that left the
clearance doubles that query's μ; a path not yet clear that has converged gets a ten times
stiffer μ and goes on). A query stops when a step gains less than tol relative, its
moves vanish, or the damping runs away.
"""
from __future__ import annotations

import torch

from ..._ops import row_dot
from .clearance import is_clear, term_list
from ..frames import TangentField, tangent_frames
from ..ik import _task_points
from .avoid import retract
from .settings import ObstacleSettings

#: ε of the task-space directions, relative to the path's mean task segment.
SOFTENING = 0.1


def _operators(t: int, dtype, device) -> torch.Tensor:
    """(T−1, T) first and (T−2, T) second differences, as (L1ᵀL1, L2ᵀL2): (2, T, T)."""
    eye = torch.eye(t, dtype=dtype, device=device)
    l1 = eye[1:] - eye[:-1]
    l2 = eye[2:] - 2.0 * eye[1:-1] + eye[:-2]
    return torch.stack([l1.T @ l1, l2.T @ l2])


class _Objective:
    """F of the module docstring for a batch of paths, its value and Gauss–Newton model."""

    def __init__(self, term, ref_length: torch.Tensor, t: int, acceleration: float,
                 penalty: float, buffer: float, dtype, device, task=None, task_turn: float = 0.0,
                 path: torch.Tensor | None = None):
        ops = _operators(t, dtype, device)
        self.task = task if task is not None and task_turn > 0 else None
        self.task_weight = float(task_turn) * (t - 1)
        if self.task is not None:                # ε per query and robot point, fixed for the run
            with torch.no_grad():
                x = self.points(path)                                    # (b, T, P, m)
            seg = (x[:, 1:] - x[:, :-1]).norm(dim=-1).mean(1)            # (b, P)
            moves = seg > 1e-9 * seg.amax(-1, keepdim=True).clamp_min(torch.finfo(dtype).tiny)
            # a point that never moves has no direction: weight 0 (and any ε, kept finite)
            self.eps = torch.where(moves, SOFTENING * seg, torch.ones_like(seg))
            self.point_weight = moves.to(dtype)
        scale = (t - 1) / ref_length.clamp_min(torch.finfo(dtype).tiny) ** 2     # (B,)
        self.a_full = (scale[:, None, None] * ops[0]
                       + (acceleration * (t - 1) ** 2) * scale[:, None, None] * ops[1])
        self.term, self.buffer = term, buffer
        self.mu = torch.full(ref_length.shape, float(penalty), dtype=dtype, device=device)
        self.t = t

    def rows(self, path, idx):
        return [tm.rows(path, idx) for tm in term_list(self.term)]

    def points(self, path: torch.Tensor) -> torch.Tensor:
        """(b, T, D) -> (b, T, P, m) the task map's points at every waypoint."""
        b, t, dim = path.shape
        x = _task_points(self.task, path.reshape(b * t, dim))
        return x.reshape(b, t, x.shape[1], x.shape[2])

    def _directions(self, x: torch.Tensor, idx):
        """(b, T, P, m) -> ((b, T−1, P, m) n(δ), (b, T−1, P, 1) 1/√(||δ||² + ε²))."""
        delta = x[:, 1:] - x[:, :-1]
        inv = (row_dot(delta, delta) + self.eps[idx][:, None].pow(2)).rsqrt()[..., None]
        return delta * inv, inv

    def task_residual(self, x: torch.Tensor, idx) -> torch.Tensor:
        """(b, T, P, m) -> (b, T−2, P, m) √ω_p (n(δ_i) − n(δ_{i−1})) at the interior waypoints."""
        n, _ = self._directions(x, idx)
        return (n[:, 1:] - n[:, :-1]) * self.point_weight[idx][:, None, :, None].sqrt()

    def task_value(self, path, idx) -> torch.Tensor:
        if self.task is None:
            return path.new_zeros(path.shape[0])
        r = self.task_residual(self.points(path), idx)
        return 0.5 * self.task_weight * r.pow(2).sum((1, 2, 3))

    def task_model(self, path, idx, bases):
        """Gauss–Newton normal matrix and gradient of the task-space turn over the interior
        tangent coordinates: ((b, n d, n d), (b, n d)), n = T − 2."""
        b, t, dim = path.shape
        d = bases.shape[-1]
        with torch.enable_grad():                # the Jacobian, one backward pass per coordinate
            q = path[:, 1:-1].reshape(-1, dim).detach().requires_grad_(True)
            xi = _task_points(self.task, q)                              # (b n, P, m)
            flat = xi.reshape(xi.shape[0], -1)
            jac = torch.stack([torch.autograd.grad(flat[:, k].sum(), q,
                                                   retain_graph=k + 1 < flat.shape[1])[0]
                               for k in range(flat.shape[1])], 1)        # (b n, P m, D)
        p, m = xi.shape[1], xi.shape[2]
        with torch.no_grad():
            x = self.points(path)                                        # (b, T, P, m)
        ju = (jac.reshape(b, t - 2, p, m, dim) @ bases[:, :, None]).detach()   # (b, n, P, m, d)
        zero = ju.new_zeros(b, 1, p, m, d)
        ju = torch.cat([zero, ju, zero], 1)                              # endpoints fixed
        n, inv = self._directions(x, idx)
        eye = torch.eye(m, dtype=path.dtype, device=path.device)
        # ∂n/∂δ = (I − n nᵀ) / s, s = √(||δ||² + ε²)                      (b, T−1, P, m, m)
        dn = (eye - n[..., :, None] * n[..., None, :]) * inv[..., None]
        wp = self.point_weight[idx][:, None, :, None, None].sqrt()
        a = wp * (dn[:, 1:] @ ju[:, 2:])         # ∂r_i/∂a_{i+1} = N_i J_{i+1} U_{i+1}
        c = wp * (dn[:, :-1] @ ju[:, :-2])       # ∂r_i/∂a_{i−1} = N_{i−1} J_{i−1} U_{i−1}
        mid = -wp * ((dn[:, 1:] + dn[:, :-1]) @ ju[:, 1:-1])   # ∂r_i/∂a_i
        jr = path.new_zeros(b, t - 2, p, m, t, d)
        i = torch.arange(t - 2, device=path.device)
        jr[:, i, :, :, i + 2] = a.permute(1, 0, 2, 3, 4)           # advanced dims come first
        jr[:, i, :, :, i] = c.permute(1, 0, 2, 3, 4)
        jr[:, i, :, :, i + 1] = mid.permute(1, 0, 2, 3, 4)
        jr = jr[..., 1:-1, :].reshape(b, (t - 2) * p * m, (t - 2) * d)
        r = self.task_residual(x, idx).reshape(b, -1)
        h = self.task_weight * jr.transpose(1, 2) @ jr
        g = self.task_weight * (jr.transpose(1, 2) @ r[..., None])[..., 0]
        return h, g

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
        return quad + pen + self.task_value(path, idx)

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
        g = g[:, 1:-1].reshape(b, n * d)
        if self.task is not None:
            ht, gt = self.task_model(path, idx, bases)
            h, g = h + ht, g + gt
        return h, g


def smooth_detours(field: TangentField, path: torch.Tensor, term, ref_length: torch.Tensor, *,
                   acceleration: float, penalty: float, buffer: float, max_iter: int,
                   limits=None, retraction_steps: int = 1, tol: float = 1e-7, task=None,
                   task_turn: float = 0.0):
    """Smooth (B, T, D) paths subject to the clearance (see the module docstring).

    Args:
        field: the model's tangent field; term: the obstacle term (:mod:`.clearance`);
        ref_length: (B,) L₀, the unconstrained paths' lengths; acceleration: w; penalty: μ;
        buffer: η; limits: optional joint limits (every move a box step).
        task: optional task map (S, D) -> (S, m) or (S, P, m), differentiable: the task-space
            turn term acts on its points; task_turn: its weight w_x (0: none).

    Returns:
        ((B, T, D) smoothed paths, (B,) iterations with an accepted step).
    """
    b, t, dim = path.shape
    idx = torch.arange(b, device=path.device)
    obj = _Objective(term, ref_length, t, acceleration, penalty, buffer, path.dtype, path.device,
                     task, task_turn, path)
    path = path.clone()
    rows = obj.rows(path, idx)
    value = obj.value(path, idx, rows)
    clear = is_clear(term, path, idx)
    lam = torch.full((b,), 1e-3, dtype=path.dtype, device=path.device)
    done = torch.zeros(b, dtype=torch.bool, device=path.device)
    accepted = torch.zeros(b, dtype=torch.long, device=path.device)
    for _ in range(max_iter):
        live = (~done).nonzero().squeeze(-1)
        if live.numel() == 0:
            break
        p = path[live]
        cand, move, seg = _candidate(field, obj, p, live, [_take(r, live) for r in rows],
                                     lam[live], limits, retraction_steps)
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


def _candidate(field: TangentField, obj: _Objective, p: torch.Tensor, live: torch.Tensor,
               rows: list, lam: torch.Tensor, limits, retraction_steps: int):
    """One damped Gauss–Newton (Levenberg–Marquardt) step of the queries live from paths p
    (b, T, D): each waypoint's move capped at half the mean segment length, a box step within
    the limits, then the err_M steps. Returns ((b, T, D) candidates, (b, T−2, D) the tangent
    moves, (b,) the mean segment lengths)."""
    b, t, _ = p.shape
    d = field.d
    bases = tangent_frames(field, p[:, 1:-1])[..., :d]
    h, g = obj.model(p, live, rows, bases)
    diag = h.diagonal(dim1=-2, dim2=-1).mean(-1).clamp_min(torch.finfo(p.dtype).tiny)
    eye = torch.eye((t - 2) * d, dtype=p.dtype, device=p.device)
    step = torch.linalg.solve(h + (lam * diag)[:, None, None] * eye, -g[..., None])[..., 0]
    move = (bases @ step.reshape(b, t - 2, d, 1))[..., 0]               # (b, n, D)
    move = torch.where(torch.isfinite(move), move, torch.zeros_like(move))
    seg = (p[:, 1:] - p[:, :-1]).norm(dim=-1).mean(-1)
    size = row_dot(move, move).sqrt().clamp_min(torch.finfo(p.dtype).tiny)
    move = move * (0.5 * seg[:, None] / size).clamp(max=1.0)[..., None]
    inner = p[:, 1:-1]
    if limits is not None:
        move = limits.move(inner, move)
    cand = torch.cat([p[:, :1], inner + move, p[:, -1:]], 1)
    cand, _ = retract(field, cand, retraction_steps, limits)
    return cand, move, seg


def smooth_with(field: TangentField, settings: ObstacleSettings, term, path: torch.Tensor,
                ref_length: torch.Tensor, limits=None, task=None):
    """:func:`smooth_detours` with the smoothing fields of :class:`~.settings.ObstacleSettings`
    (``smooth_acceleration``, ``smooth_penalty``, ``smooth_buffer``, ``smooth_iter``,
    ``retraction_steps``, ``smooth_task_turn``): ((b, T, D), (b,))."""
    return smooth_detours(field, path, term, ref_length, acceleration=settings.smooth_acceleration,
                          penalty=settings.smooth_penalty, buffer=settings.smooth_buffer,
                          max_iter=settings.smooth_iter, limits=limits,
                          retraction_steps=settings.retraction_steps, task=task,
                          task_turn=settings.smooth_task_turn)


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


__all__ = ["smooth_detours", "smooth_with"]
