"""Fitting the tangent-space model: ``tm.fit_manifold`` (§III-C).

Two solvers minimise the same objective (``objective.py``):

- ``"als"``: the paper's alternating closed-form least squares (E-step, Θ-step), all restarts
  solved together as one batch, accelerated by a Newton step with ε eliminated and a closed-form
  gauge step (:func:`als_iteration`); the default, and fast for anything that fits in memory.
- ``"autograd"``: the same alternation in minibatches — a closed-form E-step on the batch, then an
  Adam step on Θ — inside a Lightning loop, for data too large for one solve, and able to run
  under Lightning's multi-device strategies (DDP).

Both run R random restarts (3, as in the paper) and keep the one with the smallest objective.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import torch

from .._checks import check_matrix
from .graph import NeighbourGraph, neighbourhood_graph
from .model import TangentSpaceModel
from .objective import (TangentProblem, build_problem, e_step, newton_step, random_theta,
                        rebalance, regulariser, theta_step)
from .initial import pca_theta
from .limits import data_limits
from .rbf import init_features

SOLVERS = ("als", "autograd")
INITS = ("pca", "random")


@dataclass(frozen=True)
class FitSettings:
    """Settings of :func:`fit_manifold`.

    Attributes:
        d: manifold dimension.
        num_kernels: K.
        lam: λ of Eq. 2 (the paper's 1e-3).
        restarts: random restarts, the best kept.
        max_iter: ALS iterations (or autograd epochs) at most.
        tol: converged when the objective's relative decrease over one iteration (epoch) is below it.
            ALS ends in a slow linear tail; past 1e-3 the held-out tangent accuracy of kuka_tray
            and arm3_min_norm models no longer changes (median sine to ±5e-5 over 6 seeds) while
            1e-4 takes about 50 % more iterations.
        solver: ``"als"`` or ``"autograd"``.
        seed: seed for k-means and the random initial Θ.
        init: ``"pca"`` (the first restart starts from aligned local PCA frames,
            :mod:`.initial`, the others from random Θ) or ``"random"`` (all random, the paper's).
        batch_size: edges per minibatch (autograd).
        lr: Adam learning rate (autograd).
    """

    d: int
    num_kernels: int
    lam: float = 1e-3
    restarts: int = 3
    max_iter: int = 300
    tol: float = 1e-3
    solver: str = "als"
    seed: int = 0
    init: str = "pca"
    batch_size: int = 512
    lr: float = 0.02


@dataclass
class FitHistory:
    """What fitting did, per restart.

    Attributes:
        objective: (R, iterations) objective after each iteration (epoch).
        best: index of the restart kept.
        iterations: iterations (epochs) run.
        converged: whether the tolerance was met before max_iter.
        error: the kept model's normalised data error Σ||Hε − Δ||² / Σ||Δ||².
        seconds: wall time.
    """

    objective: list[list[float]] = field(default_factory=list)
    best: int = 0
    iterations: int = 0
    converged: bool = False
    error: float = float("nan")
    seconds: float = 0.0


def _states_of(data) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """(states, task points or None, trajectory ids or None) of a SkillData or a tensor."""
    if hasattr(data, "q"):
        q = check_matrix("data.q", data.q, min_rows=1)
        x = getattr(data, "x", None)
        traj = getattr(data, "traj", None)
        return q, (None if x is None else check_matrix("data.x", x, min_rows=q.shape[0])), traj
    return check_matrix("data", data, min_rows=1), None, None


def prepare_graph(data, *, neighbours: int = 6, space: str = "auto", radius: float | None = None,
                  max_k: int = 50) -> tuple[torch.Tensor, NeighbourGraph]:
    """The states of ``data`` and their connected neighbourhood graph.

    Args:
        data: SkillData (``.q``, ``.x``, ``.traj``) or an (N, D) tensor of states.
        neighbours: initial k of the knn graph.
        space: ``"task"`` (neighbours by task point, the paper's choice), ``"state"``, or
            ``"auto"`` (task space when the data has task points).
        radius: use a radius graph from this radius instead of knn.

    Returns:
        ((N, D) states, graph).
    """
    q, x, traj = _states_of(data)
    if space not in ("auto", "task", "state"):
        raise ValueError(f"space: expected 'auto', 'task' or 'state', got {space!r}")
    if space == "task" and x is None:
        raise ValueError("space: 'task' needs data with task points (data.x)")
    points = x if (space == "task" or (space == "auto" and x is not None)) else q
    graph = neighbourhood_graph(points, states=q, k=neighbours, radius=radius, traj=traj,
                                max_k=max_k)
    return q, graph


def check_sizes(num_points: int, dim: int, d: int, num_kernels: int) -> None:
    """Reject d outside 1..D−1 and kernel counts the data cannot support."""
    if not isinstance(d, int) or not 1 <= d < dim:
        raise ValueError(f"d: expected an integer with 1 <= d < D = {dim}, got {d!r}")
    if not isinstance(num_kernels, int) or num_kernels < 2:
        raise ValueError(f"num_kernels: expected an integer >= 2, got {num_kernels!r}")
    if num_kernels > num_points:
        raise ValueError(f"num_kernels: {num_kernels} kernels need at least as many points, "
                         f"got {num_points}")


@dataclass
class ALSState:
    """The state of the alternation for R restarts.

    Attributes:
        theta: (R, D, d, K) Θ.
        eps: (R, E, d) the E-step's ε for this Θ.
        total: (R,) objective.
        data: (R,) data term Σ||Hε − Δ||².
        damping: (R,) Levenberg–Marquardt μ of the Newton step.
    """

    theta: torch.Tensor
    eps: torch.Tensor
    total: torch.Tensor
    data: torch.Tensor
    damping: torch.Tensor


def als_start(theta0: torch.Tensor, problem: TangentProblem, lam: float) -> ALSState:
    """The alternation's state at Θ0 (runs the first E-step)."""
    theta, eps, total, data = _balanced(theta0, problem, lam)
    return ALSState(theta, eps, total, data, torch.full_like(total, 1e-3))


def _balanced(theta: torch.Tensor, problem: TangentProblem, lam: float):
    """E-step, gauge step and objective at Θ: (Θ, ε, total (R,), data (R,))."""
    eps, data = e_step(theta, problem.features, problem.deltas, lam)
    theta, eps = rebalance(theta, eps, problem.smooth)
    return theta, eps, data + regulariser(theta, eps, problem.smooth, lam), data


def _keep(take: torch.Tensor, a, b):
    """Per restart, a where take else b (any trailing shape)."""
    return torch.where(take.view(-1, *([1] * (a.dim() - 1))), a, b)


def als_iteration(state: ALSState, problem: TangentProblem, lam: float) -> ALSState:
    """One iteration: a damped Newton step on Θ with ε eliminated (:func:`objective.newton_step`)
    followed by the E-step and the closed-form gauge step (:func:`rebalance`); where it does not
    lower the objective, the paper's alternation instead — the Θ-step for the current ε, then the
    E-step and the gauge step, each an exact minimisation over some of the variables. The
    damping falls after a good Newton step and rises after a bad one; the objective never
    increases.
    """
    cand = newton_step(state.theta, state.eps, problem, lam, state.damping)
    finite = torch.isfinite(cand).flatten(1).all(1)        # a failed solve: keep the point
    cand = _keep(finite, cand, state.theta)
    theta, eps, total, data = _balanced(cand, problem, lam)
    take = finite & (total < state.total)
    if not bool(take.all()):
        a_theta, a_eps, a_total, a_data = _balanced(theta_step(problem, state.eps, lam), problem, lam)
        theta, eps = _keep(take, theta, a_theta), _keep(take, eps, a_eps)
        total, data = _keep(take, total, a_total), _keep(take, data, a_data)
    damping = torch.where(take, state.damping / 3, state.damping * 4).clamp(1e-8, 1e4)
    return ALSState(theta, eps, total, data, damping)


def restart_settled(prev: torch.Tensor, total: torch.Tensor, tol: float,
                    margin: float = 0.2) -> torch.Tensor:
    """(R,) bool: restarts that need no more iterations — their objective fell by at most tol
    (relative) in the last iteration, or it is more than ``margin`` above the best restart's, so
    it can no longer be the one kept."""
    converged = (prev - total) <= tol * prev.abs()
    return converged | (total > (1.0 + margin) * total.min())


def als_update(state: ALSState, active: torch.Tensor, problem: TangentProblem, lam: float,
               tol: float, iteration: int) -> tuple[ALSState, torch.Tensor]:
    """:func:`als_iteration` on the restarts still active, and which of them remain so.

    Args:
        state: all R restarts; active: (R,) bool; iteration: 1-based count of this iteration
            (restarts far above the best are only dropped from the 10th on).

    Returns:
        (the new state of all restarts, (R,) bool still active).
    """
    prev = state.total
    idx = active.nonzero().squeeze(-1)
    sub = als_iteration(ALSState(*(getattr(state, f)[idx] for f in ALSState.__dataclass_fields__)),
                        problem, lam)
    fields = {}
    for f in ALSState.__dataclass_fields__:
        full = getattr(state, f).clone()
        full[idx] = getattr(sub, f)
        fields[f] = full
    state = ALSState(**fields)
    margin = 0.2 if iteration >= 10 else math.inf
    return state, active & ~restart_settled(prev, state.total, tol, margin)


def fit_als(problem: TangentProblem, theta0: torch.Tensor, settings: FitSettings,
            callback=None) -> tuple[torch.Tensor, FitHistory]:
    """Alternating least squares from Θ0 for all restarts at once.

    Args:
        problem: the fitting data.
        theta0: (R, D, d, K) initial Θ.
        settings: tolerance, iterations, λ.
        callback: optional ``callback(iteration, objective (R,))`` (logging).

    Returns:
        ((R, D, d, K) final Θ, history).
    """
    history = FitHistory(objective=[[] for _ in range(theta0.shape[0])])
    state = als_start(theta0, problem, settings.lam)
    active = torch.ones(theta0.shape[0], dtype=torch.bool, device=theta0.device)
    for it in range(1, settings.max_iter + 1):
        state, active = als_update(state, active, problem, settings.lam, settings.tol, it)
        for r, v in enumerate(state.total.tolist()):
            history.objective[r].append(v)
        if callback is not None:
            callback(it, state.total)
        history.iterations = it
        if not bool(active.any()):
            history.converged = True
            break
    history.best = int(torch.argmin(state.total))
    history.error = float(state.data[history.best]) / problem.scale
    return state.theta, history


def initial_theta(problem: TangentProblem, states: torch.Tensor, edges: torch.Tensor,
                  features: tuple[torch.Tensor, torch.Tensor], settings: FitSettings) -> torch.Tensor:
    """Θ0 of every restart: random (seeded by ``settings.seed``), the first from aligned local
    PCA frames when ``settings.init == "pca"``.

    Args:
        problem: the fitting problem; states: (N, D); edges: (E, 2) its connected graph;
        features: ((K, D) centres, () σ); settings: d, K, restarts, seed, init, λ.

    Returns:
        (R, D, d, K) Θ0.
    """
    if settings.init not in INITS:
        raise ValueError(f"init: expected one of {INITS}, got {settings.init!r}")
    theta0 = random_theta(settings.restarts, states.shape[1], settings.d, settings.num_kernels,
                          dtype=states.dtype, device=states.device,
                          generator=torch.Generator().manual_seed(settings.seed))
    if settings.init == "pca":
        theta0[0] = pca_theta(states, edges, *features, problem.smooth, settings.d, settings.lam)
    return theta0


def fit_manifold(data, d=2, num_kernels: int = 10, *, seed: int = 0, lam: float = 1e-3,
                 restarts: int = 3, solver: str = "als", neighbours: int = 6,
                 space: str = "auto", radius: float | None = None, max_iter: int = 300,
                 tol: float = 1e-3, init: str = "pca", batch_size: int = 512, lr: float = 0.02,
                 trainer_kwargs: dict | None = None, meta: dict | None = None,
                 lower=None, upper=None) -> TangentSpaceModel:
    """Learn the tangent-space model of the manifold the data lies on.

    Args:
        data: SkillData (states ``.q`` (N, D), task points ``.x``, trajectory ids ``.traj``) or an
            (N, D) tensor of states.
        d: manifold dimension 1 <= d < D, or ``"auto"`` to choose it by cross-validation (§III-D).
        num_kernels: K RBF kernels, 2 <= K <= N.
        seed: seed of k-means and of the random restarts.
        lam: λ of Eq. 2.
        restarts: random restarts (the best is kept).
        solver: ``"als"`` (closed-form alternation) or ``"autograd"`` (minibatch alternation with
            Adam in a Lightning loop).
        neighbours: initial k of the neighbourhood graph (grown until connected).
        space: where neighbours are sought: ``"auto"``, ``"task"`` or ``"state"``.
        radius: use a radius graph instead of knn.
        max_iter: ALS iterations / autograd epochs at most.
        tol: relative objective decrease for convergence.
        init: ``"pca"``: the first restart starts from aligned local PCA frames, the others from
            random Θ; ``"random"``: all from random Θ.
        batch_size, lr: autograd minibatch size and Adam learning rate.
        trainer_kwargs: extra ``lightning.Trainer`` arguments for the autograd solver (for
            example ``{"devices": 2, "strategy": "ddp"}``).
        meta: metadata stored in the model (robot, skill, ...).
        lower, upper: (D,) joint limits for the model (default: ``data.lower``/``data.upper``
            when the data has them, else unbounded); a warning (:class:`JointLimitWarning`)
            says when training states lie at a limit.

    Returns:
        The fitted :class:`TangentSpaceModel`, in the data's dtype (the fit itself always runs in
        float64); ``model.meta["fit"]`` holds the history and ``model.meta["dimension"]`` the
        cross-validation table when d was ``"auto"``.
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver: expected one of {SOLVERS}, got {solver!r}")
    if init not in INITS:
        raise ValueError(f"init: expected one of {INITS}, got {init!r}")
    if not isinstance(restarts, int) or restarts < 1:
        raise ValueError(f"restarts: expected a positive integer, got {restarts!r}")
    if not lam > 0:
        raise ValueError(f"lam: expected a positive number, got {lam!r}")
    started = time.perf_counter()
    data_states, graph = prepare_graph(data, neighbours=neighbours, space=space, radius=radius)
    lower, upper = data_limits(data, lower, upper, data_states)     # checked before the fit
    meta = dict(meta or {})
    check_sizes(data_states.shape[0], data_states.shape[1], 1 if d == "auto" else d, num_kernels)
    # the fit runs in float64 whatever the data's dtype: in float32 the smoothness matrix (a
    # difference of large sums) loses its positive semi-definiteness and the gauge step then
    # diverges (kuka_tray at d = 4); the model is returned in the data's dtype
    states = data_states.to(torch.float64)
    centres, sigma = init_features(states, num_kernels, seed)
    if d == "auto":
        from .dimension import select_dimension

        choice = select_dimension(states, graph, num_kernels=num_kernels, lam=lam, seed=seed,
                                  restarts=restarts, max_iter=max_iter, tol=tol,
                                  features=(centres, sigma))
        d = choice.d
        meta["dimension"] = choice.as_dict()
    check_sizes(states.shape[0], states.shape[1], d, num_kernels)
    settings = FitSettings(d=d, num_kernels=num_kernels, lam=lam, restarts=restarts,
                           max_iter=max_iter, tol=tol, solver=solver, seed=seed, init=init,
                           batch_size=batch_size, lr=lr)
    problem = build_problem(states, graph.edges, centres, sigma)
    theta0 = initial_theta(problem, states, graph.edges, (centres, sigma), settings)
    if solver == "als":
        theta, history = fit_als(problem, theta0, settings)
    else:
        from .lightning import fit_autograd

        theta, history = fit_autograd(problem, theta0, settings, trainer_kwargs or {})
    history.seconds = time.perf_counter() - started
    meta.update(graph={"mode": graph.mode, "size": graph.size, "edges": int(graph.edges.shape[0]),
                       "space": space},
                settings=asdict(settings), fit=asdict(history))
    dtype = data_states.dtype
    return TangentSpaceModel(centres.to(dtype), sigma.to(dtype), d, data_states,
                             theta=theta[history.best].to(dtype),
                             mean_edge_length=graph.mean_length, meta=meta, lower=lower, upper=upper)
