"""Shared set-up of the learning-from-demonstration comparison (§VIII; Tables III–IV, bench_lfd).

Per data set (a LASA shape or pick_place):

- **manifold**: 100 points per demonstration evenly spaced by arc length; a radius neighbourhood
  graph grown from a tiny radius (10⁻⁶ × extent) with the temporal links — every demonstration
  ends at the goal, so the temporal chains already meet there and the tangent field is learnt
  from the motion directions alone (k-nearest-neighbour links between neighbouring
  demonstrations would teach it the *across-tube* directions: 30–40 % of a k = 1 graph's edges
  here); d by cross-validation (:func:`tm.select_dimension`, as ``fit_manifold(d="auto")`` does);
  K by :func:`kernels_for` (5 on pick_place as in the paper, 20 on LASA). Motions by
  :class:`~torchmanifold.planning.demonstration.DemonstrationPlanner` (see ``METHODS``):
  ``manifold`` is its walk along the learnt tangent field; ``graph`` is demonstration replay.
- **gmr**: GMM/GMR on [x, ẋ] at the same K (``gmr_k5``: at K = 5), on each demonstration
  subsampled in time to 100 samples (the same count), Euler-integrated with that sampling
  period up to the time limit.
- **dmp**: one DMP imitating the demonstration the new starts surround (demonstration 0), on
  the same 100 samples.

Time limit of both rollouts: 2 × the demonstrations' duration.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..baselines.dmp import DMPBaseline, DMPSettings
from ..baselines.gmr import GMRBaseline, GMRSettings
from ..manifold.dimension import select_dimension
from ..manifold.fit import fit_manifold, prepare_graph
from ..manifold.rbf import init_features
from ..planning.demonstration import DemonstrationPlanner, GenerationSettings
from ..planning.api import geodesic
from ..planning.projection import projection
from ..skills.lasa import shapes
from ..skills.registry import load_skill
from .similarity import END_TOL

KERNELS = 5          # pick_place: the paper's K for both methods (§VIII-C)
LASA_KERNELS = 20    # LASA shapes (not in the paper): K for both methods, see kernels_for
PER_DEMO = 100
TIME_LIMIT = 2.0
# perturbation sizes relative to the extent: the paper's ±0.01 and ±0.05 on data ~2.5 across
SIZES = {"small": 0.01 / 2.5, "large": 0.05 / 2.5}
# manifold: projection, then the walk along the learnt tangent field (the planner's default,
# method="walk"); geodesic: projection, then tm.geodesic (Algorithm 1 + the solver's defaults);
# graph: demonstration replay — the shortest path through the training data's neighbourhood
# graph (the learnt model only projects the start); graph_geodesic: that path optimised as a
# geodesic of the learnt field (50 trust-region iterations) — reported side by side; gmr at the
# manifold's K and gmr_k5 at K = 5 (they differ on LASA only)
METHODS = ("manifold", "geodesic", "graph", "graph_geodesic", "gmr", "gmr_k5", "dmp")


def kernels_for(name: str) -> int:
    """K of both the manifold and GMM/GMR on a data set: the paper's 5 on pick_place; 20 on the
    LASA shapes, whose winding curves a field of 5 kernels cannot follow (on Snake its learnt
    tangent is off the demonstrations' direction by > 55° at 10 % of the training states, by
    > 12° with 20), and the walk stalls at their sharp turns: over Table IV 887 of 1188 motions
    (74.7 %) succeed with K = 5 on every data set (``table4 --kernels 5``), 1186 with these K."""
    return LASA_KERNELS if name.startswith("lasa:") else KERNELS


def all_datasets() -> list[str]:
    """The 30 LASA shapes (``lasa:<Shape>``) and ``pick_place``."""
    return [f"lasa:{s}" for s in shapes()] + ["pick_place"]


def add_dataset_arguments(parser, quick: list[str]) -> None:
    """The ``--quick`` and ``--datasets`` options of the demonstration experiments' CLIs."""
    parser.add_argument("--quick", action="store_true", help=f"only {', '.join(quick)}")
    parser.add_argument("--datasets", nargs="+", default=None,
                        help="lasa:<Shape> names and/or pick_place (default: all 31)")


def check_datasets(names) -> list[str]:
    known = all_datasets()
    names = list(names) if names is not None else known
    for n in names:
        if n not in known:
            raise ValueError(f"datasets: unknown data set {n!r}; expected names from "
                             f"{', '.join(known)}")
    return names


def offsets(dim: int) -> np.ndarray:
    """The grid {−1, 0, 1}^D: 9 points of a square (D = 2), 27 of a cube (D = 3). (B, D)."""
    return np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=dim)))


def time_subsample(demos: np.ndarray, num: int) -> np.ndarray:
    """(S, N, D) -> (S, num, D) at evenly spaced sample indices, first and last kept."""
    idx = np.round(np.linspace(0, demos.shape[1] - 1, num)).astype(int)
    return demos[:, idx]


@dataclass
class Prepared:
    """One data set's skill, models and timings."""

    name: str
    skill: object
    data: object
    model: object
    planner: DemonstrationPlanner            # the walk along the learnt field (its default)
    graph_planner: DemonstrationPlanner      # demonstration replay through the graph
    graph_geodesic_planner: DemonstrationPlanner   # graph path + geodesic optimisation
    gmr: GMRBaseline               # at the manifold's K
    dmp: DMPBaseline
    reference: np.ndarray          # (S, 100, D) demonstrations resampled for the shape score
    extent: float
    train_seconds: dict
    seed: int = 0
    _gmr5: GMRBaseline | None = field(default=None, repr=False)

    @property
    def gmr5(self) -> GMRBaseline:
        """GMM/GMR at K = 5: ``gmr`` itself where K = 5, else fitted on first use (Table III
        does not need it)."""
        if self._gmr5 is None:
            self._gmr5 = (self.gmr if self.gmr.settings.num_components == KERNELS else
                          fit_gmr(self.skill, KERNELS, self.seed))
        return self._gmr5

    @property
    def centre(self) -> np.ndarray:
        """(D,) the start the new starts surround: demonstration 0's."""
        return self.skill.starts[0].numpy()

    @property
    def goal(self) -> np.ndarray:
        return self.skill.goal.numpy()


def baseline_demonstrations(skill) -> tuple[np.ndarray, float]:
    """The baselines' training data: the demonstrations subsampled in time to PER_DEMO samples,
    ((S, PER_DEMO, D), their sampling period)."""
    demos = time_subsample(skill.demonstrations.numpy(), PER_DEMO)
    return demos, skill.dt * (skill.demonstrations.shape[1] - 1) / (PER_DEMO - 1)


def fit_gmr(skill, kernels: int, seed: int = 0) -> GMRBaseline:
    """GMM/GMR with ``kernels`` components on :func:`baseline_demonstrations`, rolled out up to
    TIME_LIMIT × their duration."""
    demos, dt = baseline_demonstrations(skill)
    return GMRBaseline(demos, dt, GMRSettings(num_components=kernels, time_limit=TIME_LIMIT,
                                              stop_tol=0.5 * END_TOL * skill.extent, seed=seed))


def prepare(name: str, kernels: int | None = None, seed: int = 0,
            generation: GenerationSettings | None = None) -> Prepared:
    """Fit the manifold and both baselines on one data set, timing each fit.

    Args:
        kernels: K of the manifold and of GMM/GMR (None: :func:`kernels_for`); gmr_k5 is
            always GMM/GMR at K = 5.
    """
    kernels = kernels_for(name) if kernels is None else kernels
    skill = load_skill(name)
    extent = skill.extent
    data = skill.dataset(per_demo=PER_DEMO)
    times = {}
    # §III-D's cross-validation of d, timed apart from the fit at the chosen d (Table III)
    t0 = time.perf_counter()
    states, graph = prepare_graph(data, radius=1e-6 * extent)
    features = init_features(states, kernels, seed)
    choice = select_dimension(states, graph, num_kernels=kernels, seed=seed, max_iter=300,
                              features=features)            # as fit_manifold(d="auto") does
    times["manifold_cv"] = time.perf_counter() - t0
    # Table III: training at the chosen d (what the paper times) and the planner
    t0 = time.perf_counter()
    model = fit_manifold(data, d=choice.d, num_kernels=kernels, seed=seed, radius=1e-6 * extent)
    planner = DemonstrationPlanner(model, data, generation)
    times["manifold"] = time.perf_counter() - t0
    model.meta["dimension"] = choice.as_dict()
    gmr = fit_gmr(skill, kernels, seed)
    times["gmr"] = gmr.train_seconds
    demos, dt = baseline_demonstrations(skill)
    dmp = DMPBaseline(demos[0], dt, DMPSettings(time_limit=TIME_LIMIT))
    times["dmp"] = dmp.train_seconds
    graph_planner = DemonstrationPlanner(model, data, generation, method="graph")
    graph_geodesic_planner = DemonstrationPlanner(model, data, generation, method="graph",
                                                  max_iter=50)
    return Prepared(name, skill, data, model, planner, graph_planner, graph_geodesic_planner,
                    gmr, dmp, skill.resampled(PER_DEMO).numpy(), extent, times, seed)


def queries(prep: Prepared, change: str, size: str) -> tuple[np.ndarray, np.ndarray]:
    """(B, D) starts and (B, D) goals of one Table IV cell."""
    off = offsets(prep.skill.dim) * SIZES[size] * prep.extent
    if change == "start":
        return prep.centre + off, np.broadcast_to(prep.goal, off.shape).copy()
    return np.broadcast_to(prep.centre, off.shape).copy(), prep.goal + off


def generate(prep: Prepared, method: str, change: str, starts: np.ndarray, goals: np.ndarray
             ) -> tuple[np.ndarray, float]:
    """((B, T, D) motions, wall seconds) of one method for a batch of queries."""
    t0 = time.perf_counter()
    if method in ("manifold", "graph", "graph_geodesic"):
        planner = {"manifold": prep.planner, "graph": prep.graph_planner,
                   "graph_geodesic": prep.graph_geodesic_planner}[method]
        s, g = torch.as_tensor(starts), torch.as_tensor(goals)
        gen = planner.from_start(s, g) if change == "start" else planner.to_goal(s, g)
        out = gen.trajectory.numpy()
    elif method == "geodesic":
        s, g = torch.as_tensor(starts), torch.as_tensor(goals)
        if change == "start":
            p = projection(prep.model, s).q
            path = geodesic(prep.model, p, g, num_points=prep.planner.settings.num_points).path
            out = torch.cat([s[:, None], path], 1).numpy()
        else:
            p = projection(prep.model, g).q
            path = geodesic(prep.model, s, p, num_points=prep.planner.settings.num_points).path
            out = torch.cat([path, g[:, None]], 1).numpy()
    elif method in ("gmr", "gmr_k5"):
        out = (prep.gmr if method == "gmr" else prep.gmr5).rollout(starts, goals).trajectory
    elif method == "dmp":
        out = prep.dmp.rollout(starts, goals).trajectory
    else:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    return out, time.perf_counter() - t0
