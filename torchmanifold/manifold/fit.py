"""Fitting the tangent-space model: ``tm.fit_manifold`` (§III-C), the one fitting path.

1. :func:`prepare_fit` builds everything a solver needs from the data and the settings, the same
   for every solver and entry point: the connected neighbourhood graph, the k-means centres and
   bandwidth, d by cross-validation when it is ``"auto"`` (:mod:`.dimension`), the objective's
   data on the graph's edges, and Θ0 of every restart — all in float64.
2. A registered solver (:mod:`.solvers`: ``"als"``, ``"autograd"``, or a user's) fits Θ of every
   restart from Θ0, as a plain loop, or under a ``lightning.Trainer`` when one is given
   (:mod:`.lightning` runs the same solver's iterations inside ``trainer.fit``; the training
   pipeline goes this way).
3. The restart with the smallest objective becomes the :class:`TangentSpaceModel`
   (:meth:`FitProblem.model`).

Both solvers run R random restarts (3, as in the paper) and keep the one with the smallest
objective.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import asdict

import torch

from .dimension import choose_dimension
from .graph import NeighbourGraph
from .model import TangentSpaceModel
from .objective import build_problem
from .problem import (INITS, FitHistory, FitProblem, FitSettings, check_sizes, initial_theta,
                      prepare_graph, states_of)
from .limits import data_limits
from .pieces import FaceSplit, face_split, layout_of_pieces
from .rbf import init_features
from .solvers import SOLVERS, get_solver, register_solver


def prepare_fit(data, settings: FitSettings, *, graph: NeighbourGraph | None = None,
                model_kwargs: dict | None = None) -> FitProblem:
    """Everything a solver needs, built once from the data.

    Args:
        data: SkillData (states ``.q`` (N, D), task points ``.x``, trajectory ids ``.traj``) or
            an (N, D) tensor of states.
        settings: the fit's settings; ``d`` may be ``"auto"`` (chosen here by cross-validation on
            the same graph and features, §III-D).
        graph: a neighbourhood graph of the N states to use instead of building one from
            ``settings.neighbours/space/radius`` (e.g. the pipeline's graph without its
            held-out pairs).
        model_kwargs: further keyword arguments of the :class:`TangentSpaceModel` the fit
            returns (:meth:`FitProblem.model`).

    Returns:
        FitProblem: the problem, its ``settings`` with d resolved.

    Raises:
        ValueError: naming the field or argument: settings no solver can use
            (:meth:`FitSettings.check`), ``d`` not in [1, D), ``num_kernels`` < 2 or above N,
            ``data`` not a finite float32/float64 (N, D) matrix, ``space="task"`` without task
            points, or a ``graph`` of other points.
        GraphNotConnectedError: the neighbourhood graph built here stays in several
            components.
    """
    settings.check()
    if graph is None:
        q, graph = prepare_graph(data, neighbours=settings.neighbours, space=settings.space,
                                 radius=settings.radius)
    else:
        q = states_of(data)[0]
        if not isinstance(graph, NeighbourGraph) or graph.num_points != q.shape[0]:
            raise ValueError(f"graph: expected a NeighbourGraph of the {q.shape[0]} states, got "
                             f"{getattr(graph, 'num_points', graph)!r} points")
    n, dim = q.shape
    auto = settings.d == "auto"
    check_sizes(n, dim, 1 if auto else settings.d, settings.num_kernels)
    states = q.to(torch.float64)
    centres, sigma = init_features(states, settings.num_kernels, settings.seed)
    dimension = None
    if auto:
        choice = choose_dimension(states, graph, num_kernels=settings.num_kernels,
                                  lam=settings.lam, seed=settings.seed, features=(centres, sigma))
        settings = dataclasses.replace(settings, d=choice.d)
        dimension = choice.as_dict()
        check_sizes(n, dim, settings.d, settings.num_kernels)
    objective = build_problem(states, graph.edges, centres, sigma)
    theta0 = initial_theta(objective, states, graph.edges, (centres, sigma), settings)
    # every keyword the model receives besides what the fit computes goes here, in this one
    # place (the caller's, and what the data carry for it)
    model_kwargs = dict(model_kwargs or {})
    return FitProblem(settings=settings, states=states, graph=graph, centres=centres,
                      sigma=sigma, objective=objective, theta0=theta0, dtype=q.dtype,
                      model_kwargs=model_kwargs, dimension=dimension)


def run_solver(problem: FitProblem, *, trainer=None, trainer_kwargs: dict | None = None,
               module=None) -> tuple[torch.Tensor, FitHistory, FitSettings]:
    """Fit Θ of every restart with the problem's registered solver.

    Without ``trainer`` and ``trainer_kwargs`` the solver's own loop runs; with either, its
    iterations run under ``trainer.fit`` (:func:`lightning.fit_with_trainer`), which gives the
    same Θ.

    Returns:
        ((R, D, d, K) Θ, history, the settings the solver ran with).
    """
    settings = problem.settings
    fit = get_solver(settings.solver)
    if trainer is None and trainer_kwargs is None and module is None:
        theta, history = fit(problem, settings)
        return theta, history, settings
    from .lightning.trainer import fit_with_trainer     # Lightning only when a trainer is asked for

    return fit_with_trainer(problem, settings, trainer, trainer_kwargs=trainer_kwargs,
                            module=module)


def fit_manifold(data, d=2, num_kernels: int = 10, *, seed: int = 0, lam: float = 1e-3,
                 restarts: int = 3, solver: str = "als", neighbours: int = 6,
                 space: str = "auto", radius: float | None = None, max_iter: int = 300,
                 tol: float = 1e-3, init: str = "pca", batch_size: int = 512, lr: float = 0.02,
                 optimizer: str = "lbfgs", graph: NeighbourGraph | None = None, trainer=None,
                 trainer_kwargs: dict | None = None, module=None,
                 meta: dict | None = None, lower=None, upper=None,
                 faces="auto") -> TangentSpaceModel:
    """Learn the tangent-space model of the manifold the data lies on.

    Args:
        data: SkillData (states ``.q`` (N, D), task points ``.x``, trajectory ids ``.traj``) or an
            (N, D) tensor of states.
        d: manifold dimension 1 <= d < D, or ``"auto"`` to choose it by cross-validation (§III-D).
        num_kernels: K RBF kernels, 2 <= K <= N.
        seed: seed of k-means and of the random restarts.
        lam, restarts: λ of Eq. 2; the number of random restarts (the best is kept).
        solver: ``"als"`` (closed-form alternation), ``"autograd"`` (an autograd Θ-step:
            ``optimizer``), or a solver added by :func:`register_solver`.
        neighbours: initial k of the neighbourhood graph (grown until connected).
        space: where neighbours are sought: ``"auto"``, ``"task"`` or ``"state"``.
        radius: use a radius graph instead of knn.
        max_iter: ALS iterations / autograd epochs at most.
        tol: the solver's convergence tolerance: ALS, the relative objective decrease of an
            iteration; autograd, the relative decrease a Gauss–Newton step still predicts.
        init: ``"pca"`` (the first restart from aligned local PCA frames) or ``"random"``.
        batch_size, lr: autograd minibatch size and Adam learning rate (``optimizer="adam"``).
        optimizer: autograd's Θ-step: ``"lbfgs"`` (full batch) or ``"adam"`` (minibatches).
        graph: a neighbourhood graph of the states to use instead of building one.
        trainer: a ``lightning.Trainer``: the solver's iterations then run under ``trainer.fit``
            (its loggers and callbacks see every epoch); the result is the same Θ.
        trainer_kwargs: instead of ``trainer``, arguments of a quiet default Trainer.
        module: with a trainer, a factory ``module(problem, theta0, settings)`` of the
            LightningModule (default :func:`lightning.fit_module`).
        meta: metadata stored in the model (robot, skill, ...).
        lower, upper: (D,) joint limits for the model (default: ``data.lower``/``data.upper``
            when the data has them, else unbounded).
        faces: ``"auto"``: each joint-limit pattern ("face") that at least K + 1 training states
            saturate gets a piece of the field of its own, fitted on those states, and the
            rest one field (:mod:`.pieces`: one smooth field rounds off the kink at the limit);
            ``False``, or no such face, or fewer than K + 1 states off the faces: one field.

    Returns:
        TangentSpaceModel: the fitted model, in the data's dtype (the fit runs in float64),
        with those limits; ``meta["fit"]`` holds the history, ``meta["settings"]`` the settings,
        ``meta["dimension"]`` the cross-validation table when d was ``"auto"``, and a piecewise
        model's ``meta["pieces"]`` its faces and each piece's fit.

    Raises:
        ValueError: naming the argument: an unknown ``solver``, ``faces``, ``init``, ``space``
            or ``optimizer``; ``restarts``/``max_iter`` not positive integers, ``lam`` <= 0,
            ``tol`` < 0; ``d`` outside [1, D); ``num_kernels`` < 2 or > N; ``data`` not finite
            float32/float64 (N, D); training states outside ``lower``/``upper``; a ``graph``
            of other points; both ``trainer`` and ``trainer_kwargs``.
        GraphNotConnectedError: the neighbourhood graph stays in several components.
        RuntimeError: a ``trainer`` whose ``fit`` ran no epoch.

    Warns:
        JointLimitWarning: some training states lie at a joint limit.
    """
    get_solver(solver)                           # an unknown name fails before any work
    if faces not in ("auto", False):
        raise ValueError(f"faces: expected 'auto' or False, got {faces!r}")
    started = time.perf_counter()
    # limits checked before the fit; they reach the model through model_kwargs
    q = states_of(data)[0]
    lower, upper = data_limits(data, lower, upper, q)
    settings = FitSettings(d=d, num_kernels=num_kernels, lam=lam, restarts=restarts,
                           max_iter=max_iter, tol=tol, solver=solver, seed=seed, init=init,
                           neighbours=neighbours, space=space, radius=radius,
                           batch_size=batch_size, lr=lr, optimizer=optimizer)
    if faces == "auto" and lower is not None:
        split = face_split(q, lower, upper, min_states=num_kernels + 1)
        # a piece off the limits needs enough states too; else the faces are the manifold
        if split.faces and split.interior.numel() > num_kernels:
            return _fit_pieces(data, split, settings, graph=graph, trainer=trainer,
                               trainer_kwargs=trainer_kwargs, module=module, meta=meta,
                               lower=lower, upper=upper, started=started)
    return _fit_one(data, settings, graph=graph, trainer=trainer, trainer_kwargs=trainer_kwargs,
                    module=module, meta=meta, lower=lower, upper=upper, started=started)


def _fit_one(data, settings: FitSettings, *, graph, trainer, trainer_kwargs, module, meta,
             lower, upper, started: float) -> TangentSpaceModel:
    """One smooth field: :func:`prepare_fit`, the solver, the best restart."""
    problem = prepare_fit(data, settings, graph=graph,
                          model_kwargs={"lower": lower, "upper": upper})
    theta, history, settings = run_solver(problem, trainer=trainer, trainer_kwargs=trainer_kwargs,
                                          module=module)
    history.seconds = time.perf_counter() - started
    meta = dict(meta or {})
    if problem.dimension is not None:
        meta["dimension"] = problem.dimension
    g = problem.graph
    meta.update(graph={"mode": g.mode, "size": g.size, "edges": int(g.edges.shape[0]),
                       "space": settings.space},
                settings=asdict(settings), fit=asdict(history))
    return problem.model(theta[history.best], meta)


def _subset(data, index: torch.Tensor):
    return data.subset(index) if hasattr(data, "subset") else states_of(data)[0][index]


def combine_pieces(interior, faces: list, sides: torch.Tensor,
                   anchors: torch.Tensor | None = None,
                   meta: dict | None = None) -> TangentSpaceModel:
    """One piecewise :class:`~.model.TangentSpaceModel` of separately fitted pieces.

    Args:
        interior: the model of the states off the limits (with the limits).
        faces: F models, face p fitted on the states with limit pattern ``sides[p]``.
        sides: (F, D) int8 limit patterns.
        anchors: (N, D) training states of the whole model (default: all pieces' anchors).
        meta: the combined model's metadata (default: the interior's).

    Returns:
        A model with K = Σ K_p kernels; its field is piece p's wherever a state's limit pattern
        is face p's, the interior's elsewhere.

    Raises:
        ValueError: pieces of different D, d or dtype, or without the same limits.
    """
    pieces = [interior, *faces]
    if not faces:
        raise ValueError("faces: expected at least one face model")
    if interior.lower is None:
        raise ValueError("interior: expected a model with joint limits")
    for p, m in enumerate(faces):
        if (m.dim, m.d, m.theta.dtype) != (interior.dim, interior.d, interior.theta.dtype):
            raise ValueError(f"faces[{p}]: expected D = {interior.dim}, d = {interior.d}, "
                             f"{interior.theta.dtype}, got D = {m.dim}, d = {m.d}, "
                             f"{m.theta.dtype}")
        if m.lower is None or not (torch.equal(m.lower, interior.lower)
                                   and torch.equal(m.upper, interior.upper)):
            raise ValueError(f"faces[{p}]: expected the interior model's joint limits")
    centres = torch.cat([m.centres for m in pieces])
    sigma = torch.cat([m.sigma.expand(m.num_kernels) for m in pieces])
    theta = torch.cat([m.theta.detach() for m in pieces], -1)
    layout = layout_of_pieces([m.num_kernels for m in pieces], sides)
    if anchors is None:
        anchors = torch.cat([m.anchors for m in pieces])
    counts = torch.tensor([float(m.anchors.shape[0]) for m in pieces])
    lengths = torch.tensor([m.mean_edge_length for m in pieces])
    edge = float((counts * lengths).sum() / counts.sum())      # ℓ over all training states
    return TangentSpaceModel(centres, sigma, interior.d, anchors, theta=theta,
                             mean_edge_length=edge,
                             meta=dict(interior.meta if meta is None else meta),
                             lower=interior.lower, upper=interior.upper,
                             kernel_piece=layout.kernel_piece, piece_sides=layout.sides)


def _restrict_graph(graph: NeighbourGraph, index: torch.Tensor, q: torch.Tensor
                    ) -> NeighbourGraph:
    """The edges of ``graph`` between the states at ``index`` (N',), renumbered 0..N'−1."""
    new = torch.full((graph.num_points,), -1, dtype=torch.long)
    new[index] = torch.arange(index.numel())
    edges = new[graph.edges]
    edges = edges[(edges >= 0).all(-1)]
    if edges.shape[0] == 0:
        raise ValueError("graph: no edges among the states of a piece of a piecewise fit")
    local = q[index].to(torch.float64)
    length = float((local[edges[:, 0]] - local[edges[:, 1]]).norm(dim=-1).mean())
    return dataclasses.replace(graph, edges=edges, num_points=int(index.numel()),
                               mean_length=length)


def _fit_pieces(data, split: FaceSplit, settings: FitSettings, *, graph, trainer,
                trainer_kwargs, module, meta, lower, upper, started: float) -> TangentSpaceModel:
    """A piecewise field (:mod:`.pieces`): the interior piece and one piece per face, each
    fitted by :func:`_fit_one` on its own states with the same settings, combined into one model.

    d = "auto" is chosen once on all states (as for one field), then every piece uses it. A
    trainer runs the interior piece's fit (the largest share of the pipeline's epochs); the
    faces are fitted by the solver's own loop, which gives the same Θ (a Trainer runs one fit).
    A given graph is cut to each piece's states (the edges within it).
    """
    q = states_of(data)[0]
    dimension = None
    if settings.d == "auto":
        full = prepare_fit(data, settings, graph=graph)
        settings, dimension = full.settings, full.dimension
    fits = []
    for p, index in enumerate([split.interior, *split.faces]):
        sub_graph = None if graph is None else _restrict_graph(graph, index, q)
        fits.append(_fit_one(_subset(data, index), settings, graph=sub_graph,
                             trainer=trainer if p == 0 else None,
                             trainer_kwargs=trainer_kwargs if p == 0 else None,
                             module=module if p == 0 else None, meta=None, lower=lower,
                             upper=upper, started=time.perf_counter()))
    inner = fits[0]
    meta = dict(meta or {})
    if dimension is not None:
        meta["dimension"] = dimension
    names = (getattr(data, "meta", None) or {}).get("joint_names")
    meta.update(graph=inner.meta["graph"], settings=inner.meta["settings"],
                fit=dict(inner.meta["fit"], seconds=time.perf_counter() - started),
                pieces=[{"piece": "interior", "states": int(split.interior.numel()),
                         "fit": inner.meta["fit"]}]
                + [{"piece": f"face {p}", "sides": split.sides[p].tolist(),
                    "joints": {(names[j] if names else f"q{j}"): int(v)
                               for j, v in enumerate(split.sides[p].tolist()) if v},
                    "states": int(index.numel()), "fit": m.meta["fit"]}
                   for p, (index, m) in enumerate(zip(split.faces, fits[1:]))])
    return combine_pieces(inner, fits[1:], split.sides, anchors=q.to(inner.anchors), meta=meta)


__all__ = ["FitHistory", "FitProblem", "FitSettings", "INITS", "SOLVERS", "check_sizes",
           "combine_pieces",
           "fit_manifold", "get_solver", "init_features", "initial_theta", "prepare_fit",
           "prepare_graph", "register_solver", "run_solver"]
