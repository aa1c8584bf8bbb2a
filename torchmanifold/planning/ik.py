"""Manifold inverse kinematics: states on the learnt manifold whose task points reach given
targets (``tm.manifold_ik``; also how task-space obstacle samples become state-space obstacle
points, :mod:`.obstacles`).

Each target x starts from the training state a whose task point is nearest to it. The state q
is the end of a short path of T waypoints from a that is kept on the learnt manifold by the
midpoint rule: each segment lies in the tangent space at its midpoint. Per iteration, with the
task point f(q) and its Jacobian J at the end,

1. orthonormal bases U_k of the tangent spaces at the segments' midpoints (held for the step);
2. the path aimed at a chord step δ is w_{k+1} = w_k + U_k U_kᵀ δ, affine in δ; with
   δ = (q − a) / (T − 1) + U_last c its end moves over the tangent space, and c is the damped
   Gauss–Newton step on ||f(end) − x||² of that affine end, (AᵀA + λI)⁻¹ Aᵀ (x − f(q) − J Δ),
   A = J ∂end/∂c, Δ the end's move at c = 0, capped at ℓ (the training data's mean
   neighbour distance);
3. where the step takes coordinates of the end to or past a joint limit, they are held on it
   and the step is solved again over the rest (an active set: the tangent moves projected onto
   the face, the convention of :mod:`~torchmanifold.manifold.limits`); the end's move is a box
   step within the limits (:meth:`~torchmanifold.manifold.limits.JointLimits.move`).

The first iteration, where the path is collapsed at a, uses the anchors' own Jacobians and
bases (computed once per model and task map). A target has converged when ||f(q) − x|| <= tol
and the path moved by at most ``path_tol`` in the last iteration (the midpoint bases are then
those of the path itself); converged targets leave the batch. A target beyond the joint limits
(or the manifold's reach) is reached only as far as they allow: its residual stays above tol
(``ok`` False), flagged ``at_limit`` where q lies on a bound; after ``max_iter`` steps its path
is settled onto the manifold (steps with the chord held, until it moves by at most
``path_tol``), so that q lies on the manifold like a reached one.

The task map's Jacobian is analytic where the map is a robot's tip position (a Skill whose task
is ``robot.position``, :class:`~.task_maps.TaskMap`), else taken by autograd. What depends on
the model and the task map only (the anchors' task points, Jacobians and bases) is computed
once and kept on the model, made again when its tensors change.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .._checks import as_float_tensor
from ..manifold.limits import JointLimits
from ..manifold.model import TangentSpaceModel
from .batch import ActiveBatch
from .frames import TangentField
from .task_maps import TaskMap, _task_points, link_points, task_jacobian  # noqa: F401  (re-exported)

#: the default tol per dtype (task units)
DEFAULT_TOL = {torch.float64: 1e-6, torch.float32: 1e-4}


@dataclass
class ManifoldIKResult:
    """States on the learnt manifold for B targets.

    Attributes:
        q: (B, D) the states, within the model's joint limits.
        ok: (B,) bool, residual <= tol: the target was reached.
        residual: (B,) ||task(q) − x|| (task units).
        iterations: (B,) int64, Gauss–Newton steps taken (0: the nearest training state
            already reached the target; max_iter: not converged).
        at_limit: (B,) bool, q lies on one of the model's joint limits (a target beyond them is
            reached only as far as the limits allow).
        start: (B, D) the training state each on-manifold path started from (the one whose
            task point is nearest the target). The learnt field is not exactly integrable, so
            ``tm.manifold_distance(model, q, start=start)`` is the distance to the manifold
            through that state; the default start of ``manifold_distance`` (q's nearest
            training state) may lie on a slightly different one.
    """

    q: torch.Tensor
    ok: torch.Tensor
    residual: torch.Tensor
    iterations: torch.Tensor
    at_limit: torch.Tensor
    start: torch.Tensor


class _Prepared:
    """What the solver needs of a model and task map at one dtype and device."""

    def __init__(self, model: TangentSpaceModel, task: TaskMap, dtype, device):
        self.task = task
        self.field = TangentField(model, dtype, device)
        self.anchors = model.anchors.detach().to(dtype=dtype, device=device)
        with torch.no_grad():
            xa = task(self.anchors)
        if not isinstance(xa, torch.Tensor) or xa.dim() != 2 or xa.shape[0] != len(self.anchors):
            shape = tuple(xa.shape) if isinstance(xa, torch.Tensor) else type(xa).__name__
            raise ValueError(f"task: expected a map (S, D) -> (S, m), it returned {shape} for "
                             f"S = {len(self.anchors)} states")
        self.anchor_points = xa.detach().to(dtype)
        self.anchor_points_t = self.anchor_points.T.contiguous()                 # (m, N)
        self.anchor_sq = self.anchor_points.pow(2).sum(-1)                       # (N,)
        with torch.no_grad():      # the first iteration's values: at the anchors themselves
            self.anchor_jacobians = task.value_and_jacobian(self.anchors)[1].to(dtype)
            self.anchor_bases = _bases_t(self.field.tangent(self.anchors))      # (N, d, D)
        self.limits = JointLimits.of(model, self.anchors)
        ell = model.mean_edge_length
        self.ell = ell if math.isfinite(ell) and ell > 0 else 1.0
        self._gains: dict[float, torch.Tensor] = {}
        self._fractions: dict[int, torch.Tensor] = {}

    def fractions(self, t: int) -> torch.Tensor:
        """(T, 1): the waypoints' positions 0 … 1 along a straight path of T."""
        f = self._fractions.get(t)
        if f is None:
            f = self._fractions[t] = torch.linspace(0.0, 1.0, t, dtype=self.anchors.dtype,
                                                    device=self.anchors.device)[:, None]
        return f

    def gain(self, damping: float) -> torch.Tensor:
        """(N, D, m): the first step's map from a residual at an anchor to the move of the end,
        U (AᵀA + λI)⁻¹ Aᵀ with A = J U (the anchor's Jacobian and tangent basis)."""
        g = self._gains.get(damping)
        if g is None:
            u = self.anchor_bases.transpose(-1, -2)                          # (N, D, d)
            am = self.anchor_jacobians @ u                                  # (N, m, d)
            amt = am.transpose(-1, -2)
            normal = amt @ am
            diag = normal.diagonal(dim1=-2, dim2=-1)
            diag.add_(damping * (1.0 + diag.mean(-1, keepdim=True)))
            g = self._gains[damping] = u @ _spd_solve(normal, amt)
        return g


class _Cache(dict):
    """A model's prepared values, kept on the model: not copied with it (``copy.deepcopy``
    gives an empty cache) and not pickled (it pickles as an empty one)."""

    def __deepcopy__(self, memo) -> "_Cache":
        return _Cache()

    def __reduce__(self):
        return (_Cache, ())


def _prepared(model: TangentSpaceModel, task: TaskMap, dtype, device) -> _Prepared:
    """The model's :class:`_Prepared` for this task map, dtype and device, kept on the model
    (at most 8) and made again when the model's tensors change."""
    tensors = (model.anchors, model.theta, model.centres, model.sigma,
               getattr(model, "lower", None), getattr(model, "upper", None))
    state = tuple((t.data_ptr(), t._version) if t is not None else None for t in tensors)
    key = (task.key, dtype, str(device), model.mean_edge_length)
    cache = model.__dict__.get("_manifold_ik_cache")
    if cache is None:
        cache = _Cache()
        object.__setattr__(model, "_manifold_ik_cache", cache)
    hit = cache.get(key)
    if hit is not None and hit[0] == state:
        return hit[1]
    prep = _Prepared(model, task, dtype, device)
    if len(cache) >= 8:
        cache.pop(next(iter(cache)))
    cache[key] = (state, prep)
    return prep


def _check(model, targets, tol, max_iter, num_points, path_tol, damping
           ) -> tuple[torch.Tensor, float]:
    """The boundary checks of :func:`manifold_ik`: (targets, tol)."""
    if not isinstance(model, TangentSpaceModel):
        raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
    targets = as_float_tensor("targets", targets)
    if targets.dim() != 2:
        raise ValueError(f"targets: expected shape (B, m), got {tuple(targets.shape)}; for one "
                         f"target pass x[None]")
    if not bool(torch.isfinite(targets).all()):
        raise ValueError("targets: expected finite values, found NaN/Inf entries")
    if tol is None:
        tol = DEFAULT_TOL[targets.dtype]
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not (0 < tol < math.inf):
        raise ValueError(f"tol: expected a positive finite number, got {tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise ValueError(f"max_iter: expected an integer >= 1, got {max_iter!r}")
    if isinstance(num_points, bool) or not isinstance(num_points, int) or num_points < 2:
        raise ValueError(f"num_points: expected an integer >= 2, got {num_points!r}")
    if isinstance(path_tol, bool) or not isinstance(path_tol, (int, float)) \
            or not (0 < path_tol <= math.inf):
        raise ValueError(f"path_tol: expected a positive number (inf: no path check), got "
                         f"{path_tol!r}")
    if isinstance(damping, bool) or not isinstance(damping, (int, float)) \
            or not (0 <= damping < math.inf):
        raise ValueError(f"damping: expected a finite number >= 0, got {damping!r}")
    return targets, float(tol)


def manifold_ik(model: TangentSpaceModel, task, targets: torch.Tensor, *,
                tol: float | None = None, max_iter: int = 40, num_points: int = 4,
                path_tol: float = 1e-4, damping: float = 1e-6) -> ManifoldIKResult:
    """States on the learnt manifold whose task points reach the targets (inverse kinematics
    restricted to the skill's manifold).

    A damped Gauss–Newton iteration over the manifold's tangent coordinates from the training
    state whose task point is nearest each target, along a short path held on the manifold by
    the midpoint rule (see the module docstring). Batched: all targets iterate at once and leave
    the batch when reached; the result of a target does not depend on the others in the batch
    (to rounding).

    Args:
        model: a fitted :class:`~torchmanifold.TangentSpaceModel` (D, d).
        task: the task map: a :class:`~torchmanifold.Skill` (its ``task``), ``skill.task``, or
            a callable (S, D) -> (S, m) differentiable by autograd. A Skill whose task is its
            robot's tip position gets an analytic Jacobian. The anchors' task points and
            Jacobians are kept per model and map: pass the same callable object from call to
            call (a new lambda each call computes them again).
        targets: (B, m) task points, float32 or float64 (the states come in this dtype, on its
            device); B = 0 gives empty results.
        tol: a target is reached when ||task(q) − x|| <= tol (task units); None: 1e-6 for
            float64, 1e-4 for float32.
        max_iter: Gauss–Newton steps at most (>= 1).
        num_points: T, the waypoints of the on-manifold path from the start, both ends
            included (>= 2; more: closer to the manifold through the start, slower).
        path_tol: a target has converged only when, besides, no waypoint moved by more than
            path_tol (state units) in the last step, so that the path's tangent bases are its
            own (inf: the residual alone decides).
        damping: λ of the step, relative to 1 + the mean diagonal of AᵀA (>= 0).

    Returns:
        :class:`ManifoldIKResult`: q (B, D) within the model's joint limits, ok (B,) =
        residual <= tol, residual (B,), iterations (B,), at_limit (B,), start (B, D).

    Raises:
        ValueError: naming the argument: ``model`` not a TangentSpaceModel; ``targets`` not
            float32/float64 (B, m) with the task map's m (an array-like becomes float64), or
            NaN/Inf; ``tol`` not a positive number; ``max_iter`` not an integer >= 1;
            ``num_points`` not an integer >= 2; ``path_tol`` not positive; ``damping``
            negative; ``task`` not returning (S, m) task points.
        TypeError: ``task`` neither a Skill nor a callable.
    """
    targets, tol = _check(model, targets, tol, max_iter, num_points, path_tol, damping)
    prep = _prepared(model, TaskMap.of(task), targets.dtype, targets.device)
    m = prep.anchor_points.shape[1]
    if targets.shape[1] != m:
        raise ValueError(f"targets: expected {m} columns, one per task coordinate (shape (B, "
                         f"{m})), got shape {tuple(targets.shape)}")
    with torch.no_grad():
        return _solve(prep, targets, tol, max_iter, float(damping), num_points, path_tol)


def _solve(prep: _Prepared, x: torch.Tensor, tol: float, max_iter: int, damping: float,
           num_points: int, path_tol: float) -> ManifoldIKResult:
    """The iteration of :func:`manifold_ik` on checked targets x (B, m)."""
    b, dim = x.shape[0], prep.anchors.shape[1]
    out_q = x.new_empty(b, dim)
    out_res = x.new_empty(b)
    out_it = torch.zeros(b, dtype=torch.long, device=x.device)
    # the nearest task point: argmin |x_a|² − 2 x·x_a (|x|² is the same for every anchor)
    near = torch.addmm(prep.anchor_sq, x, prep.anchor_points_t, alpha=-2.0).argmin(-1) \
        if b else out_it
    a = start = prep.anchors[near]                                      # (B, D), a copy
    path = a[:, None].expand(b, num_points, dim)                        # (B, T, D)
    goal, r, jac = x, x - prep.anchor_points[near], None
    moved = x.new_zeros(b)
    batch = ActiveBatch(b, x.device)
    for it in range(max_iter + 1):
        if batch.empty:
            break
        if it:
            fq, jac = prep.task.value_and_jacobian(path[:, -1])
            r = goal - fq
        res = r.norm(dim=-1)
        done = (res <= tol) & (moved <= path_tol)
        finished = len(batch) if it == max_iter else int(done.sum())
        if finished == len(batch):                                      # all that are left
            if it == max_iter:                          # not converged: onto the manifold
                path, res = _settle(prep, path, goal, res, moved, path_tol)
            out_q[batch.idx], out_res[batch.idx], out_it[batch.idx] = path[:, -1], res, it
            break
        if finished:
            rows = batch.idx[done]
            out_q[rows], out_res[rows], out_it[rows] = path[done, -1], res[done], it
            path, goal, r, jac, a, near = batch.leave(done, path, goal, r, jac, a, near)
        if it == 0:
            new = _first_step(prep, a, (prep.gain(damping)[near] @ r[..., None])[..., 0],
                              num_points)
        else:
            new = _step(prep, path, r, jac, damping)
        moved = (new - path).abs().flatten(1).amax(-1)
        path = new
    at_limit = (prep.limits.at(out_q).any(-1) if prep.limits is not None
                else torch.zeros(b, dtype=torch.bool, device=x.device))
    return ManifoldIKResult(q=out_q, ok=out_res <= tol, residual=out_res, iterations=out_it,
                            at_limit=at_limit, start=start)


def _settle(prep: _Prepared, path: torch.Tensor, goal: torch.Tensor, res: torch.Tensor,
            moved: torch.Tensor, path_tol: float, sweeps: int = 10
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Paths (S, T, D) of targets that did not converge, whose last steps moved them (their
    midpoint bases lag behind): steps without the Gauss–Newton move (the chord held) until no
    waypoint moves by more than path_tol (``sweeps`` at most), and their residuals (S,) to the
    goals (S, m) (``res`` where nothing moved)."""
    if not bool((moved > path_tol).any()):
        return path, res
    for _ in range(sweeps):
        new = _step(prep, path, None, None, 0.0)
        moved = (new - path).abs().flatten(1).amax(-1)
        path = new
        if not bool((moved > path_tol).any()):
            break
    return path, (goal - prep.task(path[:, -1])).norm(dim=-1)


def _first_step(prep: _Prepared, a: torch.Tensor, move: torch.Tensor, t: int) -> torch.Tensor:
    """The first iteration from the anchors a (S, D), where the path is collapsed and every
    segment's tangent space is the anchor's: the end moves by ``move`` (S, D) along it (capped
    at (T − 1) ℓ, within the joint limits), the waypoints evenly along the move -> (S, T, D)."""
    cap = (t - 1) * prep.ell
    move = move * (cap / move.norm(dim=-1, keepdim=True).clamp_min(cap))
    if prep.limits is not None and not _inside(prep, a + move):
        move = prep.limits.move(a, move)
    return a[:, None] + prep.fractions(t) * move[:, None]


def _inside(prep: _Prepared, q: torch.Tensor) -> bool:
    """Every state strictly inside the joint limits (farther than their atol from a bound),
    where a box step is the move itself (one host read)."""
    return bool(((q > prep.limits.inner_lower) & (q < prep.limits.inner_upper)).all())


def _bases_t(h: torch.Tensor) -> torch.Tensor:
    """Orthonormal bases of span h, transposed: (S, D, d) -> (S, d, D) rows Uᵀ = L⁻¹ hᵀ with
    hᵀh = L Lᵀ (a Cholesky factor)."""
    ht = h.transpose(-1, -2)
    gram = ht @ h
    gram.diagonal(dim1=-2, dim2=-1).mul_(1.0 + 1e-12)     # positive definite for rank d
    low = torch.linalg.cholesky_ex(gram)[0]
    return torch.linalg.solve_triangular(low, ht, upper=False)


def _spd_solve(a: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """a⁻¹ rhs for symmetric positive definite (S, k, k) a and (S, k, 1) rhs."""
    low = torch.linalg.cholesky_ex(a)[0]
    y = torch.linalg.solve_triangular(low, rhs, upper=False)
    return torch.linalg.solve_triangular(low.transpose(-1, -2), y, upper=True)


def _step(prep: _Prepared, path: torch.Tensor, r, jac, damping: float) -> torch.Tensor:
    """One Gauss–Newton step on the paths (S, T, D) from the starts, with residuals
    r = x − f(end) (S, m) and Jacobians (S, m, D) at their ends -> the new (S, T, D) paths
    (``jac`` None: the chord held, c = 0).

    With the tangent bases U_k at the segments' midpoints held, the segments of the path are
    the chord step δ projected onto them, w_{k+1} = w_k + U_k U_kᵀ δ (so each lies in the
    tangent space at its midpoint once the bases are those of the new path); δ = (end − start)
    / (T − 1) + U_lastᵀ c moves over the last segment's tangent space, and c is the damped
    Gauss–Newton step of the task residual at the path's end, which is affine in c."""
    s, t, dim = path.shape
    mids = 0.5 * (path[:, 1:] + path[:, :-1])                          # (S, T-1, D)
    ut = _bases_t(prep.field.tangent(mids.reshape(-1, dim))).reshape(s, t - 1, -1, dim)
    start, q = path[:, 0], path[:, -1]
    chord = (q - start) * (1.0 / (t - 1))                              # (S, D)
    coef = (ut * chord[:, None, None]).sum(-1, keepdim=True)            # (S, T-1, d, 1)
    if jac is None:                                         # the chord held: no Gauss–Newton
        rest = start[:, None] + (ut.transpose(-1, -2) @ coef)[..., 0].cumsum(1)
        return _with_end(prep, path, rest)
    last = ut[:, -1].transpose(-1, -2)                                   # (S, D, d)
    coef = torch.cat([coef, (ut.reshape(s, -1, dim) @ last).reshape(s, t - 1, -1,
                                                                     last.shape[-1])],
                     -1)                                                 # (S, T-1, d, 1+d)
    seg = (ut.transpose(-1, -2) @ coef).cumsum(1)                       # (S, T-1, D, 1+d)
    am = jac @ seg[:, -1, :, 1:]                                         # (S, m, d)
    amt = am.transpose(-1, -2)
    normal = amt @ am
    diag = normal.diagonal(dim1=-2, dim2=-1)
    diag.add_(damping * (1.0 + diag.mean(-1, keepdim=True)))
    drift = (start - q)[..., None] + seg[:, -1, :, :1]                   # (S, D, 1)
    rhs = amt @ (r[..., None] - jac @ drift)
    rest = _moved_path(prep, start, seg, _spd_solve(normal, rhs)[..., 0])
    if prep.limits is not None and not _inside(prep, rest[:, -1]):
        # the coordinates this step takes to or past a bound are held on it and the step is
        # solved again over the rest (the tangent moves projected onto the face, as the
        # box step does): an active-set Gauss–Newton step along the face
        end = rest[:, -1]
        upper = end >= prep.limits.inner_upper
        hold = upper | (end <= prep.limits.inner_lower)                         # (S, D)
        bound = torch.where(upper, prep.limits.upper, prep.limits.lower)
        free = (~hold).to(end.dtype)[..., None]
        am = jac @ (seg[:, -1, :, 1:] * free)                            # (S, m, d)
        amt = am.transpose(-1, -2)
        normal = amt @ am
        diag = normal.diagonal(dim1=-2, dim2=-1)
        diag.add_(damping * (1.0 + diag.mean(-1, keepdim=True)))
        drift = torch.where(hold[..., None], (bound - q)[..., None], drift)
        c = _spd_solve(normal, amt @ (r[..., None] - jac @ drift))[..., 0]
        rest = _moved_path(prep, start, seg, c)
        rest[:, -1] = torch.where(hold, bound, rest[:, -1])
    return _with_end(prep, path, rest)


def _moved_path(prep: _Prepared, start: torch.Tensor, seg: torch.Tensor, c: torch.Tensor
                ) -> torch.Tensor:
    """The waypoints after the start (S, T-1, D) of the path swept with the step c (S, d),
    capped at ℓ; ``seg`` (S, T-1, D, 1+d): the sweep at c = 0 and its sensitivity to c."""
    c = c * (prep.ell / c.norm(dim=-1, keepdim=True).clamp_min(prep.ell))
    return start[:, None] + seg[..., 0] + (seg[..., 1:] * c[:, None, None]).sum(-1)


def _with_end(prep: _Prepared, path: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
    """The new path: the start of ``path`` (S, T, D), then ``rest`` (S, T-1, D), its end's move
    as a box step within the joint limits."""
    start, q, end = path[:, 0], path[:, -1], rest[:, -1]
    if prep.limits is not None and not _inside(prep, end):
        end = q + prep.limits.move(q, end - q)
        rest = torch.cat([rest[:, :-1], end[:, None]], 1)
    return torch.cat([start[:, None], rest], 1)


__all__ = ["DEFAULT_TOL", "ManifoldIKResult", "TaskMap", "link_points", "manifold_ik",
           "task_jacobian"]
