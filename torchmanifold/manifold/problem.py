"""What every solver of the tangent-space model receives: its settings, the prepared problem, and
what it reports back (§III-C).

:class:`FitSettings` describe one fit completely (the graph, the features, the objective, the
starting points and the solver); :class:`FitProblem` is everything built from the data once, the
same whichever solver or entry point runs (``fit.prepare_fit`` builds it); a solver returns Θ of
every restart and a :class:`FitHistory`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from .._checks import check_matrix
from .graph import NeighbourGraph, neighbourhood_graph
from .initial import pca_theta
from .model import TangentSpaceModel
from .objective import TangentProblem, random_theta

INITS = ("pca", "random")
SPACES = ("auto", "task", "state")


@dataclass(frozen=True)
class FitSettings:
    """Settings of one fit (:func:`fit.fit_manifold`).

    Attributes:
        d: manifold dimension (or ``"auto"`` before :func:`fit.prepare_fit` has chosen it).
        num_kernels: K.
        lam: λ of Eq. 2 (the paper's 1e-3).
        restarts: random restarts, the best kept.
        max_iter: ALS iterations (or autograd epochs) at most.
        tol: ALS: converged when no restart's objective fell by more than tol (relative) over an
            iteration (ALS ends in a slow linear tail, which a smaller tol follows for more
            iterations). Autograd: a restart has settled
            when the relative decrease a Gauss–Newton step predicts is at most tol
            (:func:`solvers.autograd.stationarity`), about its relative excess over the minimum.
        solver: a name in the solver registry (``"als"``, ``"autograd"``, or one registered).
        seed: seed for k-means and the random initial Θ (and the autograd shuffle).
        init: ``"pca"`` (the first restart starts from aligned local PCA frames,
            :mod:`.initial`, the others from random Θ) or ``"random"`` (all random, the paper's).
        neighbours: initial k of the neighbourhood graph (grown until connected).
        space: where neighbours are sought: ``"auto"``, ``"task"`` or ``"state"``.
        radius: a radius graph from this radius instead of knn (None: knn).
        batch_size: edges per minibatch (autograd).
        lr: Adam learning rate (autograd).
        optimizer: autograd's Θ-step: ``"lbfgs"`` (full batch, strong Wolfe) or ``"adam"``
            (minibatches of ``batch_size`` edges, for data that does not fit in memory).
        gauge_step: autograd: the closed-form gauge step after each epoch.
        precondition: autograd: the Θ-step in preconditioned coordinates (L-BFGS: the fixed-ε
            Hessian made the identity, :func:`solvers.autograd.kron_coordinates`; Adam: whitened
            features).

    Construction does not validate; :meth:`check` (called by :func:`fit.prepare_fit`) raises
    ``ValueError`` naming the field for an unknown ``init``, ``space`` or ``optimizer``,
    ``restarts`` or ``max_iter`` not a positive integer, ``lam`` <= 0 or ``tol`` < 0; ``d`` and
    ``num_kernels`` are checked against the data there too.
    """

    d: int | str
    num_kernels: int
    lam: float = 1e-3
    restarts: int = 3
    max_iter: int = 300
    tol: float = 1e-3
    solver: str = "als"
    seed: int = 0
    init: str = "pca"
    neighbours: int = 6
    space: str = "auto"
    radius: float | None = None
    batch_size: int = 512
    lr: float = 0.02
    gauge_step: bool = True
    precondition: bool = True
    optimizer: str = "lbfgs"

    def check(self) -> None:
        """Reject settings no solver can use (sizes against the data: :func:`check_sizes`)."""
        if self.init not in INITS:
            raise ValueError(f"init: expected one of {INITS}, got {self.init!r}")
        if isinstance(self.restarts, bool) or not isinstance(self.restarts, int) \
                or self.restarts < 1:
            raise ValueError(f"restarts: expected a positive integer, got {self.restarts!r}")
        if not self.lam > 0:
            raise ValueError(f"lam: expected a positive number, got {self.lam!r}")
        if self.space not in SPACES:
            raise ValueError(f"space: expected 'auto', 'task' or 'state', got {self.space!r}")
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise ValueError(f"max_iter: expected a positive integer, got {self.max_iter!r}")
        if not self.tol >= 0:
            raise ValueError(f"tol: expected a number >= 0, got {self.tol!r}")
        if isinstance(self.batch_size, bool) or not isinstance(self.batch_size, int) \
                or self.batch_size < 1:
            raise ValueError(f"batch_size: expected a positive integer, got {self.batch_size!r}")
        if not (isinstance(self.lr, (int, float)) and self.lr > 0):
            raise ValueError(f"lr: expected a positive number, got {self.lr!r}")
        if self.optimizer not in ("lbfgs", "adam"):
            raise ValueError(f"optimizer: expected 'lbfgs' or 'adam', got {self.optimizer!r}")


@dataclass
class FitHistory:
    """What fitting did, per restart.

    Attributes:
        objective: (R, iterations) objective after each iteration (epoch).
        best: index of the restart kept.
        iterations: iterations (epochs) run.
        converged: whether the solver's stopping rule was met before max_iter.
        error: the kept model's normalised data error Σ||Hε − Δ||² / Σ||Δ||².
        seconds: wall time.
        stationarity: the kept restart's last stationarity measure, for solvers that have one
            (autograd: :func:`solvers.autograd.stationarity`), else None.
    """

    objective: list[list[float]] = field(default_factory=list)
    best: int = 0
    iterations: int = 0
    converged: bool = False
    error: float = float("nan")
    seconds: float = 0.0
    stationarity: float | None = None


@dataclass
class FitProblem:
    """Everything a solver needs, built once from the data (:func:`fit.prepare_fit`).

    Attributes:
        settings: the settings it was built for (``d`` resolved to an integer).
        states: (N, D) training states in float64 (the fit always runs in float64: in float32
            the smoothness matrix, a difference of large sums, can lose its positive
            semi-definiteness and the gauge step then diverges).
        graph: the connected neighbourhood graph of the states.
        centres: (K, D) float64 RBF centres (k-means); sigma: () float64 bandwidth.
        objective: the objective's data (:class:`objective.TangentProblem`) on the graph's edges.
        theta0: (R, D, d, K) Θ0 of every restart.
        dtype: the data's dtype, in which the model is returned.
        model_kwargs: further keyword arguments of :class:`TangentSpaceModel` taken from the data
            (all the model receives besides centres, bandwidth, d, anchors, Θ, ℓ and meta).
        dimension: the cross-validation table (``DimensionChoice.as_dict()``) when d was
            ``"auto"``, else None.
    """

    settings: FitSettings
    states: torch.Tensor
    graph: NeighbourGraph
    centres: torch.Tensor
    sigma: torch.Tensor
    objective: TangentProblem
    theta0: torch.Tensor
    dtype: torch.dtype
    model_kwargs: dict = field(default_factory=dict)
    dimension: dict | None = None

    @property
    def d(self) -> int:
        return self.theta0.shape[2]

    def model(self, theta: torch.Tensor, meta: dict | None = None) -> TangentSpaceModel:
        """The :class:`TangentSpaceModel` of a fitted Θ, in the data's dtype.

        Args:
            theta: (D, d, K) Θ (the kept restart).
            meta: metadata stored with the model.
        """
        dtype = self.dtype
        return TangentSpaceModel(self.centres.to(dtype), self.sigma.to(dtype), self.d,
                                 self.states.to(dtype), theta=theta.to(dtype),
                                 mean_edge_length=self.graph.mean_length, meta=meta,
                                 **self.model_kwargs)


def states_of(data) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """(states (N, D), task points (N, m) or None, trajectory ids (N,) or None) of a SkillData
    or an (N, D) tensor."""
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
        max_k: the largest k tried (knn mode) before giving up.

    Returns:
        ((N, D) states as given, their graph); the graph is one connected component over the
        N states; consecutive states of one trajectory (``data.traj``) are always linked.

    Raises:
        ValueError: ``data`` not a finite float32/float64 (N, D) matrix (or SkillData), an
            unknown ``space``, ``space="task"`` without task points, or bad graph arguments
            (naming them).
        GraphNotConnectedError: the graph stays in several components within its growth
            limits (``max_k`` neighbours, or the data's diameter as radius).
    """
    q, x, traj = states_of(data)
    if space not in SPACES:
        raise ValueError(f"space: expected 'auto', 'task' or 'state', got {space!r}")
    if space == "task" and x is None:
        raise ValueError("space: 'task' needs data with task points (data.x)")
    points = x if (space == "task" or (space == "auto" and x is not None)) else q
    graph = neighbourhood_graph(points, states=q, k=neighbours, radius=radius, traj=traj,
                                max_k=max_k)
    return q, graph


def check_sizes(num_points: int, dim: int, d: int, num_kernels: int) -> None:
    """Reject d outside 1..D−1 and kernel counts the data cannot support."""
    if isinstance(d, bool) or not isinstance(d, int) or not 1 <= d < dim:
        raise ValueError(f"d: expected an integer with 1 <= d < D = {dim}, got {d!r}")
    if isinstance(num_kernels, bool) or not isinstance(num_kernels, int) or num_kernels < 2:
        raise ValueError(f"num_kernels: expected an integer >= 2, got {num_kernels!r}")
    if num_kernels > num_points:
        raise ValueError(f"num_kernels: {num_kernels} kernels need at least as many points, "
                         f"got {num_points}")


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


__all__ = ["INITS", "FitSettings", "FitHistory", "FitProblem", "states_of", "prepare_graph",
           "check_sizes", "initial_theta"]
