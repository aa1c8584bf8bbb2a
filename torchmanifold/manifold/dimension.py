"""Choosing the manifold dimension d by cross-validation (§III-D).

Models of d = 1 … D−1 are fitted on part of the neighbour pairs and scored on the held-out pairs
by the fraction of their differences that the learnt tangent space does not explain,
e(d) = Σ ||(I − P(x̄)) Δ||² / Σ ||Δ||². e falls steeply while d is below the intrinsic dimension
and flattens after it; the elbow — the first d after which one more dimension explains less
than 1 % of the held-out differences — is the choice.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from .._checks import check_states
from .graph import NeighbourGraph
from .initial import align_frames, frames_theta, local_frames
from .model import TangentSpaceModel
from .objective import build_problem, random_theta
from .problem import FitSettings
from .rbf import init_features
from .solvers.als import als_start, als_update


@dataclass(frozen=True)
class DimensionChoice:
    """Result of :func:`select_dimension`.

    Attributes:
        d: the chosen dimension.
        dims: the dimensions fitted (1 … D−1, or up to the elbow's d + 1 with
            ``stop_at_elbow``).
        errors: held-out error e(d) for each, averaged over folds.
        train_errors: the fitting error for each.
        iterations: the ALS iterations each d's fold fits ran (the most among the folds), or
            None (a table stored before they were recorded).
        folds: the number of folds (None: not recorded).
        candidates: the dimensions that could have been fitted (None: ``dims``).
        seconds: the wall time the choice took (None: not recorded).
    """

    d: int
    dims: list[int]
    errors: list[float]
    train_errors: list[float]
    iterations: list[int] | None = None
    folds: int | None = None
    candidates: list[int] | None = None
    seconds: float | None = None

    def as_dict(self) -> dict:
        table = {"d": self.d, "dims": list(self.dims), "heldout_error": list(self.errors),
                 "train_error": list(self.train_errors)}
        if self.iterations is not None:
            table["iterations"] = list(self.iterations)
        if self.folds is not None:
            table["folds"] = int(self.folds)
        if self.candidates is not None:
            table["candidates"] = list(self.candidates)
        if self.seconds is not None:
            table["seconds"] = float(self.seconds)
        return table

    @classmethod
    def from_dict(cls, table: dict) -> "DimensionChoice":
        """The choice back from :meth:`as_dict` (e.g. ``model.meta["dimension"]``)."""
        iterations, candidates = table.get("iterations"), table.get("candidates")
        return cls(d=int(table["d"]), dims=list(table["dims"]),
                   errors=list(table["heldout_error"]), train_errors=list(table["train_error"]),
                   iterations=None if iterations is None else [int(i) for i in iterations],
                   folds=table.get("folds"),
                   candidates=None if candidates is None else list(candidates),
                   seconds=table.get("seconds"))

    def table(self) -> str:
        """A plain-text table of the selection, and what was computed for it: the folds, each
        d's ALS iterations, and the candidate dimensions left unfitted."""
        if not self.dims:
            return (f"d = {self.d}: the only candidate dimension (1 <= d < D), taken without "
                    f"cross-validation")
        rows = ["d  held-out error  train error" + ("  iterations" if self.iterations else "")]
        its = self.iterations or [None] * len(self.dims)
        for d, e, t, i in zip(self.dims, self.errors, self.train_errors, its):
            mark = "  <- chosen" if d == self.d else ""
            rows.append(f"{d:<2} {e:14.3e} {t:12.3e}" + (f" {i:11d}" if i is not None else "")
                        + mark)
        if self.folds is not None:
            rows.append(f"({self.folds}-fold cross-validation over the neighbour pairs)")
        skipped = [d for d in (self.candidates or []) if d not in self.dims]
        if skipped:
            rows.append(f"(d = {', '.join(map(str, skipped))} not fitted: "
                        f"e({self.dims[0]}…{self.dims[-1]}) settle the elbow)")
        return "\n".join(rows)


def heldout_error(model: TangentSpaceModel, states: torch.Tensor, edges: torch.Tensor) -> float:
    """Fraction of the held-out differences off the learnt tangent spaces.

    Each pair's difference Δ = x_j − x_i is projected onto the model's tangent space at the
    pair's midpoint; the result is Σ||Δ − PΔ||² / Σ||Δ||², in [0, 1] (0: every difference lies
    in the tangent spaces). No gradient is recorded.

    Args:
        model: a fitted :class:`TangentSpaceModel` of D-dimensional states.
        states: (N, D) float32 or float64 states (the model's dtype).
        edges: (E, 2) int64 indices into ``states`` of the held-out pairs.

    Returns:
        The fraction, a Python float.

    Raises:
        ValueError: ``states`` not float32/float64 with D columns, or NaN/Inf in them (the
            model's input check, naming ``x``).
    """
    xi, xj = states[edges[:, 0]], states[edges[:, 1]]
    delta = xj - xi
    with torch.no_grad():
        basis = model.orthonormal_basis(0.5 * (xi + xj))
        along = basis @ (basis.transpose(1, 2) @ delta[..., None])
    return float((delta - along.squeeze(-1)).pow(2).sum() / delta.pow(2).sum())


def elbow(errors: list[float], tol: float = 0.01) -> int:
    """Index (into ``errors``, for d = 1 … D−1) of the elbow: the first d after which one more
    dimension explains less than ``tol`` of the held-out differences, e(d) − e(d+1) < tol, with
    e(D) = 0 (a D-dimensional tangent space explains everything)."""
    e = [float(v) for v in errors] + [0.0]
    for i in range(len(errors)):
        if e[i] - e[i + 1] < tol:
            return i
    return len(errors) - 1


AUTO = {"restarts": 1, "init": "pca", "first_iter": 2, "max_iter": 30, "tol": 1e-2,
        "folds": 3, "stop_at_elbow": True}
"""The cross-validation ``fit_manifold(d="auto")`` runs (:func:`choose_dimension`). The elbow
needs e(d) only to about 1e-2, and on the skills tried it is clear-cut: below the intrinsic
dimension one more dimension explains 5–30 % of the held-out differences, at it far less than
1 %. So each fold is one restart from aligned local PCA frames with two ALS iterations; only
where a gap e(d) − e(d+1) comes out near the 1 % threshold are the fits on either side of it
iterated further (to convergence at most); and dimensions beyond the elbow's d + 1 are not
fitted. The full cross-validation (three random restarts to convergence, every d) chooses the
same d on arm3_min_norm, arm3_weighted, kuka_tray, the NAO walking phases and nao_balance
(tests/manifold/test_dimension.py); bench/bench_fit.py measures what d="auto" costs against one
fit at the chosen d. The choice's table (:meth:`DimensionChoice.table`) says what was computed.
"""


def choose_dimension(states: torch.Tensor, graph: NeighbourGraph, *, num_kernels: int,
                     lam: float = 1e-3, seed: int = 0, features=None) -> DimensionChoice:
    """The d of ``fit_manifold(d="auto")``: :func:`select_dimension` with the settings
    :data:`AUTO`, on the fit's own graph and features.

    Args:
        states: (N, D) training states; graph: their neighbourhood graph; num_kernels: K.
        features: optional ((K, D) centres, σ) already computed for these states.
    """
    return select_dimension(states, graph, num_kernels=num_kernels, lam=lam, seed=seed,
                            features=features, **AUTO)


def settled_elbow(errors: list[float], tol: float = 0.01) -> int | None:
    """The elbow's index if the errors known so far (e(d) for the first dimensions) already fix
    it: the first i with e(i) − e(i+1) < ``tol`` among the known pairs; None while none is."""
    for i in range(len(errors) - 1):
        if float(errors[i]) - float(errors[i + 1]) < tol:
            return i
    return None


class _Candidate:
    """The fold fits of one d, advanced a few ALS iterations at a time."""

    def __init__(self, d, states, edges, tests, problems, features, settings, init, seed):
        centres, sigma = features
        self.d, self.states, self.tests, self.problems = d, states, tests, problems
        self.features, self.settings = features, settings
        frames = None
        if init == "pca":
            # the aligned local PCA frames depend on the states' nearest neighbours (all states
            # are in every fold) and on the graph only for their bases' orientation: once per d
            frames = align_frames(local_frames(states, d), edges)
        self.runs = []
        for f, (_, problem) in enumerate(problems):
            gen = torch.Generator().manual_seed(seed + f)
            theta0 = random_theta(settings.restarts, states.shape[1], d, settings.num_kernels,
                                  dtype=states.dtype, device=states.device, generator=gen)
            if frames is not None:
                theta0[0] = frames_theta(states, frames, centres, sigma, problem.smooth,
                                         settings.lam)
            state = als_start(theta0, problem, settings.lam)
            active = torch.ones(settings.restarts, dtype=torch.bool, device=states.device)
            self.runs.append([state, active, 0])

    @property
    def settled(self) -> bool:
        """Every fold fit converged or at max_iter."""
        return all(it >= self.settings.max_iter or not bool(active.any())
                   for _, active, it in self.runs)

    @property
    def iterations(self) -> int:
        """The ALS iterations run so far (the most among the fold fits)."""
        return max(it for _, _, it in self.runs)

    def advance(self, iterations: int) -> None:
        s = self.settings
        for run, (_, problem) in zip(self.runs, self.problems):
            for _ in range(iterations):
                state, active, it = run
                if it >= s.max_iter or not bool(active.any()):
                    break
                state, active = als_update(state, active, problem, s.lam, s.tol, it + 1)
                run[:] = [state, active, it + 1]

    def errors(self) -> tuple[float, float]:
        """(held-out e(d), training error), averaged over the folds."""
        centres, sigma = self.features
        held, train = [], []
        for (state, _, _), test, (_, problem) in zip(self.runs, self.tests, self.problems):
            best = int(torch.argmin(state.total))
            model = TangentSpaceModel(centres, sigma, self.d, self.states,
                                      theta=state.theta[best])
            held.append(heldout_error(model, self.states, test))
            train.append(float(state.data[best]) / problem.scale)
        return sum(held) / len(held), sum(train) / len(train)


def _ambiguous(errors: list[float], index: int, tol: float, band: float = 0.5) -> list[int]:
    """The gaps e(j) − e(j+1), j ≤ index, within ``band``·tol of the threshold tol."""
    return [j for j in range(min(index + 1, len(errors) - 1))
            if abs(float(errors[j]) - float(errors[j + 1]) - tol) < band * tol]


def _fold_problems(states: torch.Tensor, edges: torch.Tensor, parts, centres, sigma):
    """Each fold's training edges with their problem, and each fold's held-out edges (the
    folds' problems do not depend on d: built once)."""
    problems = []
    for f in range(len(parts)):
        train = edges[torch.cat([p for i, p in enumerate(parts) if i != f])]
        problems.append((train, build_problem(states, train, centres, sigma)))
    return problems, [edges[p] for p in parts]


def _refine_elbow(candidates: list, errors: list[float], train_errors: list[float],
                  elbow_tol: float, step: int) -> int | None:
    """The settled elbow of ``errors`` (None: not settled yet), after refining the fits beside
    gaps near the threshold while they can still move (``errors`` and ``train_errors`` are
    updated in place)."""
    index = settled_elbow(errors, elbow_tol)
    while index is not None:
        todo = {k for j in _ambiguous(errors, index, elbow_tol) for k in (j, j + 1)
                if not candidates[k].settled}
        if not todo:
            break
        for k in sorted(todo):
            candidates[k].advance(step)
            errors[k], train_errors[k] = candidates[k].errors()
        index = settled_elbow(errors, elbow_tol)
    return index


def _checked(states, graph, dims, folds: int, init: str) -> tuple[torch.Tensor, list[int]]:
    """:func:`select_dimension`'s arguments checked: (the states, the candidate dimensions)."""
    states = check_states("states", states)
    if graph.num_points != states.shape[0]:
        raise ValueError(f"graph: expected a graph over the {states.shape[0]} states, got "
                         f"{graph.num_points} points")
    dim = states.shape[1]
    if dim < 2:
        raise ValueError("states: cannot choose a manifold dimension for D < 2")
    dims = list(dims) if dims is not None else list(range(1, dim))
    improper = [d for d in dims if not (isinstance(d, int) and 1 <= d < dim)]
    if improper or not dims:
        raise ValueError(f"dims: expected proper manifold dimensions 1 <= d < D = {dim}, got "
                         f"{dims}")
    if folds < 2:
        raise ValueError(f"folds: expected at least 2, got {folds}")
    if init not in ("random", "pca"):
        raise ValueError(f"init: expected 'random' or 'pca', got {init!r}")
    return states, dims


def select_dimension(states: torch.Tensor, graph: NeighbourGraph, *, num_kernels: int,
                     lam: float = 1e-3, seed: int = 0, restarts: int = 3, max_iter: int = 200,
                     tol: float = 1e-3, folds: int = 3, dims=None,
                     elbow_tol: float = 0.01, features=None, init: str = "random",
                     stop_at_elbow: bool = False, first_iter: int | None = None
                     ) -> DimensionChoice:
    """Cross-validate d over held-out neighbour differences and choose the elbow.

    Args:
        states: (N, D) float32 or float64 training states, finite.
        graph: their neighbourhood graph (its edges are split into the folds).
        num_kernels: K for every model.
        lam, restarts, max_iter, tol: the ALS fit of every fold (:mod:`.solvers.als`).
        folds: number of folds over the edges.
        dims: dimensions to try, in increasing order (default 1 … D−1, the proper manifold
            dimensions); with one candidate (D = 2: d = 1) it is taken without
            cross-validation, and the choice's table says so.
        elbow_tol: the share of held-out difference energy one more dimension must explain.
        features: optional ((K, D) centres, σ) already computed for these states.
        init: ``"random"``: every restart from random Θ; ``"pca"``: the first from aligned
            local PCA frames (:mod:`.initial`), fitted on the fold's pairs, which starts ALS near
            its optimum, so that few iterations and one restart suffice.
        stop_at_elbow: stop once the elbow is known: it depends only on e(d) up to the first d
            with e(d) − e(d+1) < ``elbow_tol``, so dimensions beyond that d + 1 are not fitted
            (the table then ends there).
        first_iter: with ``stop_at_elbow``, the ALS iterations each fold fit first gets; fits
            on either side of a gap within ±50 % of ``elbow_tol`` then get as many again, until
            the gaps are clear or those fits have converged (or reached ``max_iter``). None:
            every fit runs to convergence.

    Returns:
        DimensionChoice: the chosen d (one of ``dims``) and, per dimension tried,
        the held-out error e(d) averaged over the folds and the fitting error.

    Raises:
        ValueError: ``states`` not a finite (N, D) float tensor, D < 2, ``graph`` not over
            those N states, ``folds`` < 2, or an unknown ``init``.
    """
    started = time.perf_counter()
    states, dims = _checked(states, graph, dims, folds, init)
    if len(dims) == 1:                   # nothing to choose: no cross-validation
        return DimensionChoice(d=dims[0], dims=[], errors=[], train_errors=[], iterations=[],
                               folds=None, candidates=dims,
                               seconds=time.perf_counter() - started)
    edges = graph.edges
    perm = torch.randperm(len(edges), generator=torch.Generator().manual_seed(seed))
    parts = perm.chunk(folds)
    if features is None or features[0] is None:
        features = init_features(states, num_kernels, seed)
    centres, sigma = features
    problems, tests = _fold_problems(states, edges, parts, centres, sigma)
    step = max_iter if first_iter is None or not stop_at_elbow else first_iter
    candidates, errors, train_errors = [], [], []
    for d in dims:
        settings = FitSettings(d=d, num_kernels=num_kernels, lam=lam, restarts=restarts,
                               max_iter=max_iter, tol=tol, seed=seed)
        cand = _Candidate(d, states, edges, tests, problems, features, settings, init, seed)
        cand.advance(step)
        candidates.append(cand)
        held, train = cand.errors()
        errors.append(held)
        train_errors.append(train)
        if not stop_at_elbow:
            continue
        if _refine_elbow(candidates, errors, train_errors, elbow_tol, step) is not None:
            break                    # e(d) beyond this cannot move the elbow
    tried = dims[:len(errors)]
    index = elbow(errors, elbow_tol) if len(tried) == len(dims) else \
        settled_elbow(errors, elbow_tol)
    return DimensionChoice(d=tried[index], dims=tried, errors=errors, train_errors=train_errors,
                           iterations=[c.iterations for c in candidates], folds=folds,
                           candidates=dims, seconds=time.perf_counter() - started)
