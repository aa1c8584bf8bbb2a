"""The registered solvers inside Lightning: ``trainer.fit`` runs their iterations (§III-C).

:class:`ManifoldFitModule` receives the prepared problem (:func:`fit.prepare_fit`) and runs one
solver's own steps, so that a training pipeline gets Lightning's loop, loggers, callbacks and
strategies while fitting exactly what :func:`fit.fit_manifold` fits without a trainer:

- ``"als"``: manual optimisation; each epoch is one :func:`solvers.als.als_update` on the full
  problem, and the fit stops by ALS's own rule (no restart left active). Under DDP each device
  holds its share of the edges and every sum over edges is all-reduced (:mod:`.shard`), so Θ
  and every decision of the loop are the same on every device.
- ``"autograd"``: :class:`AutogradFitModule`, an ordinary LightningModule that owns the
  restarts' :class:`TangentSpaceModel` and lets Lightning's automatic optimisation step them
  (L-BFGS with a closure on the full batch, or Adam on minibatches), with the gauge step and the
  stationarity test at each epoch's end. Under DDP each device takes its share of the edges, the
  gradients are all-reduced, and the epoch-end work is done on every device with rank 0's result
  broadcast, so that Θ, the history and the stopping decision are bit-identical everywhere.

:func:`fit_module` picks the module for a solver. Both log ``train/objective_restart{r}``,
``train/objective_best`` and ``train/error`` each epoch.
:func:`fit_with_trainer` is what ``fit_manifold(..., trainer=...)`` calls.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import warnings

import lightning as L
import torch
from torch import nn
from torch.nn.utils import parametrize
from torch.utils.data import DataLoader, TensorDataset

from .model import TangentSpaceModel
from .objective import TangentProblem
from .problem import FitHistory, FitProblem, FitSettings
from .shard import distributed_shard, shard_problem
from .solvers import als as als_solver
from .solvers import autograd as ag
from .solvers.als import ALSState
from .solvers.autograd import EdgeIndices  # noqa: F401  (re-exported)

MODES = ("autograd", "als")
#: the solver :class:`ManifoldFitModule` runs (autograd: :class:`AutogradFitModule`)
ALS_MODES = ("als",)

# Lightning's hints that do not apply to a one-batch, optimiser-free (ALS) loop on CPU
IGNORED_WARNINGS = (".*does not have many workers.*", ".*configure_optimizers` returned `None`.*",
                    r".*isinstance\(treespec, LeafSpec\).*", ".*LeafSpec.*is deprecated.*")


class EdgeDataModule(L.LightningDataModule):
    """Minibatches of edge indices.

    Each batch is a one-element tuple holding a (B,) int64 tensor of edge indices into the
    problem's (E, ...) tensors: the batches of :func:`solvers.autograd.edge_loader`. Under a
    distributed strategy Lightning swaps in a ``DistributedSampler`` so that each device gets its
    share.

    Args:
        num_edges: E.
        batch_size: edges per batch (clipped to E).
        seed: seed of the shuffle.
        shuffle: shuffle each epoch.
        single_batch: serve one dummy batch per epoch (the ``"als"`` mode, which uses all edges).
    """

    def __init__(self, num_edges: int, batch_size: int = 512, seed: int = 0, shuffle: bool = True,
                 single_batch: bool = False):
        super().__init__()
        if not isinstance(num_edges, int) or num_edges < 1:
            raise ValueError(f"num_edges: expected a positive integer, got {num_edges!r}")
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size: expected a positive integer, got {batch_size!r}")
        self.num_edges = num_edges
        self.batch_size = min(batch_size, num_edges)
        self.seed = seed
        self.shuffle = shuffle
        self.single_batch = single_batch

    def train_dataloader(self) -> DataLoader:
        if self.single_batch:
            # one index per epoch; under DDP the sampler pads so every device gets one batch
            return DataLoader(TensorDataset(torch.zeros(1, dtype=torch.long)), batch_size=1)
        return ag.edge_loader(self.num_edges, self.batch_size, self.seed, self.shuffle)

    @classmethod
    def for_settings(cls, problem: TangentProblem, settings: FitSettings) -> "EdgeDataModule":
        """The data module matching a problem and its settings."""
        full = settings.solver == "als" or (settings.solver == "autograd"
                                            and settings.optimizer == "lbfgs")
        return cls(problem.num_edges, settings.batch_size, settings.seed, single_batch=full)


class _EdgeProblemModule(L.LightningModule):
    """What both fitting modules keep: the problem's tensors as buffers (they move with the
    module), ``problem`` and ``num_edges``, and an objective history that may grow."""

    def _keep_problem(self, problem: TangentProblem) -> None:
        self.scale = float(problem.scale)
        self.register_buffer("features", problem.features.detach().clone())
        self.register_buffer("deltas", problem.deltas.detach().clone())
        self.register_buffer("smooth", problem.smooth.detach().clone())

    @property
    def problem(self) -> TangentProblem:
        """The fitting problem on the module's device."""
        return TangentProblem(self.deltas, self.features, self.smooth, self.scale)

    @property
    def num_edges(self) -> int:
        return self.deltas.shape[0]

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # the history may have grown in another process (ddp_spawn): take the incoming size
        key = prefix + "objective_history"
        incoming = state_dict.get(key)
        if incoming is not None and incoming.shape != self.objective_history.shape:
            device = self.objective_history.device
            self.objective_history = torch.empty_like(incoming, device=device)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _record_epoch(self, total: torch.Tensor, data: torch.Tensor) -> dict:
        """Store an epoch's (R,) objective and data term in the history (grown past
        ``settings.max_iter`` when needed), count the epoch, and return the metrics both
        modules log: ``train/objective_restart{r}``, ``train/objective_best``, ``train/error``."""
        epoch = int(self.epochs_run)
        if epoch >= self.objective_history.shape[1]:      # more epochs than settings.max_iter
            grown = torch.full_like(self.objective_history, float("nan"))
            self.objective_history = torch.cat([self.objective_history, grown], dim=1)
        self.objective_history[:, epoch] = total
        self.final_data.copy_(data)
        self.epochs_run += 1
        best = ag.argmin(total)
        values = {f"train/objective_restart{r}": v for r, v in enumerate(total.tolist())}
        values["train/objective_best"] = float(total[best])
        values["train/error"] = float(data[best]) / self.scale
        return values


class ManifoldFitModule(_EdgeProblemModule):
    """Θ of R restarts fitted by one registered solver's iterations under ``trainer.fit``.

    The module receives the problem and Θ0; it does not build them. The problem's tensors are
    buffers (they move with the module), and so is the history of the objective, so that it
    survives a ``ddp_spawn`` round trip.

    The only parameter is ``phi`` (R, D, d, K), Θ itself (``theta``). The ``"autograd"`` solver
    has its own module, :class:`AutogradFitModule`.

    Args:
        problem: the prepared :class:`FitProblem` (then ``theta0`` and ``settings`` default to
            its own), or the objective's :class:`TangentProblem` (E edges, D dims, K kernels).
        theta0: (R, D, d, K) initial Θ.
        settings: the fit's settings; ``solver`` must be ``"als"``.
        gauge_step, precondition, patience: accepted for :func:`fit_module`'s common options
            (ALS does not use them).
    """

    def __init__(self, problem: FitProblem | TangentProblem, theta0: torch.Tensor | None = None,
                 settings: FitSettings | None = None, *, gauge_step: bool | None = None,
                 precondition: bool | None = None, patience: int | None = None):
        super().__init__()
        if isinstance(problem, FitProblem):
            theta0 = problem.theta0 if theta0 is None else theta0
            settings = problem.settings if settings is None else settings
            problem = problem.objective
        if settings is None or theta0 is None:
            raise ValueError("problem: expected a FitProblem, or a TangentProblem with theta0 "
                             "and settings")
        overrides = {k: v for k, v in dict(gauge_step=gauge_step, precondition=precondition,
                                           patience=patience).items() if v is not None}
        settings = dataclasses.replace(settings, **overrides)
        if settings.solver not in ALS_MODES:
            raise ValueError(f"settings.solver: expected one of {ALS_MODES} for "
                             f"ManifoldFitModule (autograd: AutogradFitModule, or fit_module "
                             f"for either), got {settings.solver!r}")
        if not isinstance(settings.patience, int) or settings.patience < 1:
            raise ValueError(f"patience: expected a positive integer, got {settings.patience!r}")
        dim, k = problem.deltas.shape[1], problem.features.shape[1]
        if (not isinstance(theta0, torch.Tensor) or theta0.dim() != 4 or theta0.shape[1] != dim
                or theta0.shape[2] != settings.d or theta0.shape[3] != k):
            raise ValueError(f"theta0: expected shape (R, D, d, K) = (R, {dim}, {settings.d}, "
                             f"{k}), got {tuple(getattr(theta0, 'shape', ()))}")
        self.settings = settings
        self.mode = settings.solver
        self.gauge_step = settings.gauge_step
        self.patience = settings.patience
        self.automatic_optimization = False          # ALS steps Θ itself, once per epoch
        dtype = problem.features.dtype
        self._keep_problem(problem)
        self.phi = nn.Parameter(theta0.detach().to(dtype).clone().contiguous())
        r = theta0.shape[0]
        nan = torch.full((r, max(settings.max_iter, 1)), float("nan"), dtype=dtype)
        self.register_buffer("objective_history", nan)
        self.register_buffer("final_data", torch.full((r,), float("nan"), dtype=dtype))
        self.register_buffer("epochs_run", torch.zeros((), dtype=torch.long))
        self.register_buffer("converged", torch.zeros((), dtype=torch.bool))
        self._als: ALSState | None = None
        self.save_hyperparameters({"settings": dataclasses.asdict(settings)})

    # ------------------------------------------------------------------ helpers
    @property
    def theta(self) -> torch.Tensor:
        """(R, D, d, K) Θ."""
        return self.phi

    # ------------------------------------------------------------------ Lightning hooks
    def configure_optimizers(self):
        return None

    def on_fit_start(self) -> None:
        # under DDP this device's share of the edges, its sums all-reduced (one built problem:
        # its cached feature table serves every epoch)
        shard = distributed_shard() if self.trainer.world_size > 1 else None
        self._als_problem = (self.problem if shard is None
                             else shard_problem(self.problem, shard))
        self._als = als_solver.als_start(self.theta.detach(), self._als_problem,
                                         self.settings.lam)
        self._als_active = torch.ones(self._als.total.shape[0], dtype=torch.bool,
                                      device=self._als.total.device)
        with torch.no_grad():
            self.phi.copy_(self._als.theta)

    def training_step(self, batch, batch_idx):
        with torch.no_grad():
            self._als, self._als_active = als_solver.als_update(
                self._als, self._als_active, self._als_problem, self.settings.lam,
                self.settings.tol, int(self.epochs_run) + 1)
            self.phi.copy_(self._als.theta)
        return None

    def on_train_epoch_end(self) -> None:
        epoch = int(self.epochs_run)
        values = self._record_epoch(self._als.total, self._als.data)
        # identical on every device; the sync (a mean of equal numbers, exact) keeps Lightning's
        # epoch-level metrics valid for callbacks on every rank without its warning
        self.log_dict(values, sync_dist=self.trainer.world_size > 1)
        if self._converged(epoch + 1):
            self.converged.fill_(True)
            self.trainer.should_stop = True

    def _converged(self, n: int) -> bool:
        """The solver's own stopping rule after n recorded epochs."""
        return not bool(self._als_active.any())  # als.iterate's rule: no restart left active

    # ------------------------------------------------------------------ results
    def fitted_theta(self) -> torch.Tensor:
        """(R, D, d, K) Θ of every restart, detached."""
        return self.theta.detach().clone()

    def best_theta(self) -> torch.Tensor:
        """(D, d, K) Θ of the restart with the smallest final objective."""
        return self.fitted_theta()[self.history().best]

    def history(self) -> FitHistory:
        """What fitting did, as a :class:`FitHistory` (``seconds`` left 0)."""
        n = int(self.epochs_run)
        obj = self.objective_history[:, :n].cpu()
        best = ag.argmin(obj[:, -1]) if n > 0 else 0
        err = float(self.final_data[best]) / self.scale if n > 0 else float("nan")
        return FitHistory(objective=obj.tolist(), best=best, iterations=n,
                          converged=bool(self.converged), error=err)


class Preconditioned(nn.Module):
    """The parametrisation Θ = Φ C (row by row) of a model's ``theta``
    (``torch.nn.utils.parametrize``): the optimiser steps Φ, preconditioned coordinates
    (:func:`solvers.autograd.kron_coordinates`), while the model computes with Θ as always;
    assigning ``model.theta = Θ`` stores Φ = Θ C⁻¹. The module's epoch end replaces C
    (:meth:`AutogradFitModule.on_train_epoch_end`).

    Args:
        coords: (dK, dK) C; coords_inv: (dK, dK) C⁻¹.
    """

    def __init__(self, coords: torch.Tensor, coords_inv: torch.Tensor):
        super().__init__()
        self.register_buffer("coords", coords.detach().clone())
        self.register_buffer("coords_inv", coords_inv.detach().clone())

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        """(D, d, K) Φ -> (D, d, K) Θ = Φ C."""
        return ag.to_theta(phi, self.coords)

    def right_inverse(self, theta: torch.Tensor) -> torch.Tensor:
        """(D, d, K) Θ -> (D, d, K) Φ = Θ C⁻¹."""
        return ag.to_theta(theta, self.coords_inv)


def set_theta(model: TangentSpaceModel, theta: torch.Tensor) -> None:
    """Set a model's Θ (D, d, K) in place, through its :class:`Preconditioned` parametrisation
    if it has one (Φ = Θ C⁻¹). In place (``copy_``), not by assignment: the parameter stays the tensor
    that the optimiser and DDP's gradient hooks hold."""
    with torch.no_grad():
        if parametrize.is_parametrized(model, "theta"):
            plist = model.parametrizations.theta
            plist.original.copy_(plist[0].right_inverse(theta))
        else:
            model.theta.copy_(theta)


class AutogradFitModule(_EdgeProblemModule):
    """The ``"autograd"`` solver as an ordinary LightningModule: it owns one
    :class:`TangentSpaceModel` per restart (``self.models``) and Lightning's optimiser loop steps
    them (automatic optimisation).

    Each training step is one step of the solver's optimiser (:func:`solvers.autograd.fit`'s):
    with ``optimizer="lbfgs"`` one L-BFGS step of :data:`solvers.autograd.LBFGS_STEPS`
    strong-Wolfe iterations on the full batch, whose closure Lightning builds from
    :meth:`training_step` (every evaluation a closed-form E-step and the objective there); with
    ``"adam"`` one Adam step per minibatch of edges. Each epoch ends with the closed-form gauge
    step, the stationarity measure and the stopping rule (:func:`solvers.autograd.settled`), and
    logs ``train/objective_restart{r}``, ``train/objective_best``, ``train/error`` and
    ``train/stationarity``. So a user's callbacks, loggers and checkpointing see a model like any
    other, and the result is the Θ that :func:`solvers.autograd.fit` computes.

    Under DDP each rank takes its share of the edges (a contiguous slice of the full batch for
    L-BFGS, the DistributedSampler's share of each minibatch for Adam) and Lightning all-reduces
    the gradients. For L-BFGS the loss each rank returns is scaled so that the all-reduced
    gradient and the loss value the line search sees are those of the whole objective (the value
    summed over ranks), so every rank takes the same steps; the epoch end is computed on every
    rank and rank 0's result broadcast.

    The optimiser steps Θ in preconditioned coordinates (``precondition``): each model's
    ``theta`` is then parametrised as Φ C (:class:`Preconditioned`), C taken afresh at every
    epoch end as in the plain loop; :meth:`fitted_models` returns plain models.

    Args:
        problem: the prepared :class:`FitProblem` (its features, Θ0 and settings).
        theta0: (R, D, d, K) initial Θ (default: the problem's).
        settings: the fit's settings (default: the problem's); ``solver`` must be
            ``"autograd"``.
        models: instead of ``theta0``, the R :class:`TangentSpaceModel` (or one) to fit, in
            place, from their current Θ (a user's own models; their centres and bandwidth must
            be the problem's).
        gauge_step, precondition, patience, optimizer: override the settings' (None: the
            settings').
    """

    def __init__(self, problem: FitProblem, theta0: torch.Tensor | None = None,
                 settings: FitSettings | None = None, *, models=None,
                 gauge_step: bool | None = None, precondition: bool | None = None,
                 patience: int | None = None, optimizer: str | None = None):
        super().__init__()
        if not isinstance(problem, FitProblem):
            raise ValueError(f"problem: expected a FitProblem (fit.prepare_fit), got "
                             f"{type(problem).__name__}")
        settings = problem.settings if settings is None else settings
        overrides = {k: v for k, v in dict(gauge_step=gauge_step, precondition=precondition,
                                           patience=patience, optimizer=optimizer).items()
                     if v is not None}
        settings = dataclasses.replace(settings, **overrides)
        settings.check()
        if settings.solver != "autograd":
            raise ValueError(f"settings.solver: expected 'autograd' for AutogradFitModule, got "
                             f"{settings.solver!r}")
        obj = problem.objective
        dim, k = obj.deltas.shape[1], obj.features.shape[1]
        dtype = obj.features.dtype
        if models is not None:
            models = [models] if isinstance(models, TangentSpaceModel) else list(models)
            for m in models:
                if not isinstance(m, TangentSpaceModel) or m.dim != dim or m.num_kernels != k \
                        or m.d != settings.d:
                    raise ValueError(f"models: expected TangentSpaceModels of D={dim}, "
                                     f"d={settings.d}, K={k}")
                if not torch.allclose(m.centres.to(problem.centres), problem.centres):
                    raise ValueError("models: their RBF centres are not the problem's")
            theta0 = torch.stack([m.theta.detach() for m in models]).to(dtype)
        else:
            theta0 = problem.theta0 if theta0 is None else theta0
            if (not isinstance(theta0, torch.Tensor) or theta0.dim() != 4
                    or tuple(theta0.shape[1:]) != (dim, settings.d, k)):
                raise ValueError(f"theta0: expected shape (R, D, d, K) = (R, {dim}, "
                                 f"{settings.d}, {k}), got {tuple(getattr(theta0, 'shape', ()))}")
            models = [TangentSpaceModel(problem.centres, problem.sigma, settings.d,
                                        problem.states, theta=t.to(dtype),
                                        mean_edge_length=problem.graph.mean_length,
                                        **problem.model_kwargs) for t in theta0]
        self.settings = settings
        self.models = nn.ModuleList(m.to(dtype) for m in models)
        self._keep_problem(obj)
        if settings.precondition:
            coords, coords_inv = ag.coordinates(theta0.to(dtype), obj, settings)
            for m, t, c, c_inv in zip(self.models, theta0, coords, coords_inv):
                parametrize.register_parametrization(m, "theta", Preconditioned(c, c_inv))
                set_theta(m, t.to(dtype))       # Φ = Θ0 W⁻¹, as the plain loop starts
        r = theta0.shape[0]
        nan = torch.full((r,), float("nan"), dtype=dtype)
        self.register_buffer("objective_history",
                             torch.full((r, max(settings.max_iter, 1)), float("nan"), dtype=dtype))
        self.register_buffer("final_data", nan.clone())
        self.register_buffer("measure", nan.clone())
        self.register_buffer("previous", nan.clone())
        self.register_buffer("active", torch.ones(r, dtype=torch.bool))
        self.register_buffer("epochs_run", torch.zeros((), dtype=torch.long))
        self.register_buffer("converged", torch.zeros((), dtype=torch.bool))
        self.save_hyperparameters({"settings": dataclasses.asdict(settings)})

    # ------------------------------------------------------------------ the objective
    @property
    def theta(self) -> torch.Tensor:
        """(R, D, d, K) Θ of every restart, differentiable in the models' parameters."""
        return torch.stack([m.theta for m in self.models])

    def share(self) -> slice:
        """This rank's contiguous share of the E edges (all of them on one process)."""
        world = self.trainer.world_size if self._trainer is not None else 1
        rank = self.trainer.global_rank if self._trainer is not None else 0
        bounds = torch.linspace(0, self.num_edges, world + 1).round().long().tolist()
        return slice(bounds[rank], bounds[rank + 1])

    def loss(self, idx=None) -> torch.Tensor:
        """The active restarts' objective at the closed-form E-step on the edges ``idx`` ((B,)
        indices or a slice; None: all), their smoothness share |idx|/E: a differentiable
        scalar (:func:`solvers.autograd.active_loss`)."""
        f, delta = (self.features, self.deltas) if idx is None else (self.features[idx],
                                                                     self.deltas[idx])
        return ag.active_loss(self.theta, self.active, f, delta, self.smooth, self.settings.lam,
                              f.shape[0] / self.num_edges)

    def edges_dataloader(self) -> DataLoader:
        """The batches this module trains on (one per epoch for L-BFGS, minibatches of edge
        indices for Adam): ``trainer.fit(module, train_dataloaders=module.edges_dataloader())``
        (:class:`EdgeDataModule` gives the same)."""
        return EdgeDataModule.for_settings(self.problem, self.settings).train_dataloader()

    # ------------------------------------------------------------------ Lightning hooks
    def configure_optimizers(self):
        return ag.make_optimizer(self.parameters(), self.settings)

    def training_step(self, batch, batch_idx):
        if self.settings.optimizer == "adam":
            (idx,) = batch
            return self.loss(idx)
        share = self.share()
        world = self.trainer.world_size
        local = self.loss(None if world == 1 else share)
        if world == 1:
            return local
        # DDP averages the gradients: scale by the world size so that they sum, and report the
        # summed value, so the line search sees the whole objective and its gradient on every rank
        total = local.detach().clone()
        torch.distributed.all_reduce(total)
        scaled = world * local
        return (scaled - scaled.detach()) + total    # x − x is exactly 0: the value is the sum

    def on_train_epoch_end(self) -> None:
        epoch = int(self.epochs_run) + 1
        limit = self.trainer.max_epochs
        last = epoch >= (limit if limit is not None and limit > 0 else self.settings.max_iter)
        with torch.no_grad():
            theta, total, data, measure, eps = ag.epoch_end(self.theta.detach(), self.problem,
                                                            self.settings, self.active,
                                                            self.previous, self.measure, last)
            refresh = ag.refresh_due(self.settings, self.previous, total, self.active)
            coords = (ag.kron_coordinates(theta, eps, self.problem, self.settings.lam)
                      if refresh else ())
            if self.trainer.world_size > 1:
                theta, total, data, measure, *coords = self._from_rank_zero(theta, total, data,
                                                                            measure, *coords)
            for r, m in enumerate(self.models):
                if refresh:          # new coordinates (a fresh L-BFGS memory, below), then Φ
                    plist = m.parametrizations.theta
                    plist[0].coords.copy_(coords[0][r])
                    plist[0].coords_inv.copy_(coords[1][r])
                set_theta(m, theta[r])
        values = self._record_epoch(total, data)
        self.measure.copy_(measure)
        self.previous.copy_(total)
        best = ag.argmin(total)
        if torch.isfinite(measure[best]):
            values["train/stationarity"] = float(measure[best])
        self.log_dict(values, sync_dist=self.trainer.world_size > 1)
        still = self.active & ~ag.settled(total, measure, self.settings.tol, epoch)
        if not bool(still.any()):
            self.converged.fill_(True)
            self.trainer.should_stop = True
        elif refresh or not torch.equal(still, self.active):
            # new coordinates or another function: a fresh L-BFGS memory
            self.optimizers().optimizer.state.clear()
        self.active.copy_(still if bool(still.any()) else self.active)

    def __getstate__(self):
        # torch cannot pickle parametrised modules (ddp_spawn pickles the module): ship plain
        # models holding Φ and the parametrisations' C, and re-register them on arrival
        state = super().__getstate__() if hasattr(super(), "__getstate__") else dict(self.__dict__)
        state = dict(state)
        modules = dict(state["_modules"])
        plain, coords = [], []
        for m in self.models:
            if parametrize.is_parametrized(m, "theta"):
                plist = m.parametrizations.theta
                phi = plist.original.detach()
                coords.append((plist[0].coords.detach(), plist[0].coords_inv.detach()))
            else:
                phi = m.theta.detach()
                coords.append(None)
            plain.append(TangentSpaceModel(m.centres, m.sigma, m.d, m.anchors, theta=phi,
                                           mean_edge_length=m.mean_edge_length, meta=m.meta,
                                           lower=m.lower, upper=m.upper))
        modules["models"] = nn.ModuleList(plain)
        state["_modules"] = modules
        state["_preconditioned"] = coords
        state.pop("_pickled_models", None)
        # kept alive until the next pickling: torch.multiprocessing shares the tensors by file
        # descriptor, which must stay open until the child process has started
        self.__dict__["_pickled_models"] = (plain, coords)
        return state

    def __setstate__(self, state):
        coords = state.pop("_preconditioned", None)
        super().__setstate__(state)
        for m, w in zip(self.models, coords or []):
            if w is not None:
                phi = m.theta.detach().clone()
                parametrize.register_parametrization(m, "theta", Preconditioned(*w))
                with torch.no_grad():
                    m.parametrizations.theta.original.copy_(phi)

    def _from_rank_zero(self, *tensors: torch.Tensor) -> list[torch.Tensor]:
        """The tensors as rank 0 holds them, with one broadcast."""
        packed = torch.cat([t.reshape(-1) for t in tensors])
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            torch.distributed.broadcast(packed, src=0)
        else:                                    # other strategies: their own broadcast
            packed = self.trainer.strategy.broadcast(packed, 0).to(packed.device)
        out, at = [], 0
        for t in tensors:
            out.append(packed[at:at + t.numel()].view_as(t))
            at += t.numel()
        return out

    # ------------------------------------------------------------------ results
    def fitted_theta(self) -> torch.Tensor:
        """(R, D, d, K) Θ of every restart, detached."""
        return self.theta.detach().clone()

    def best_theta(self) -> torch.Tensor:
        """(D, d, K) Θ of the restart with the smallest final objective."""
        return self.fitted_theta()[self.history().best]

    def fitted_models(self) -> list[TangentSpaceModel]:
        """Plain copies of the R models (the preconditioning parametrisation removed)."""
        # rebuilt, not deep-copied: removing a parametrisation from a copy would change the
        # class the copy shares with the original
        return [TangentSpaceModel(m.centres, m.sigma, m.d, m.anchors, theta=m.theta.detach(),
                                  mean_edge_length=m.mean_edge_length, meta=m.meta,
                                  lower=m.lower, upper=m.upper) for m in self.models]

    def history(self) -> FitHistory:
        """What fitting did, as a :class:`FitHistory` (``seconds`` left 0)."""
        n = int(self.epochs_run)
        obj = self.objective_history[:, :n].cpu()
        best = ag.argmin(obj[:, -1]) if n > 0 else 0
        err = float(self.final_data[best]) / self.scale if n > 0 else float("nan")
        measure = float(self.measure[best]) if n > 0 else None
        return FitHistory(objective=obj.tolist(), best=best, iterations=n,
                          converged=bool(self.converged), error=err, stationarity=measure)


def fit_module(problem: FitProblem, theta0: torch.Tensor | None = None,
               settings: FitSettings | None = None, **options) -> L.LightningModule:
    """The library's LightningModule for a fit: :class:`AutogradFitModule` for
    ``settings.solver == "autograd"``, else :class:`ManifoldFitModule` (ALS).

    ``options`` (gauge_step, precondition, patience, optimizer) are the autograd module's; the
    ALS module ignores those it does not take. This is the default module of
    :func:`fit_with_trainer` and of ``configs/model/default.yaml``.
    """
    solver = (problem.settings if settings is None else settings).solver
    if solver == "autograd":
        return AutogradFitModule(problem, theta0, settings, **options)
    options.pop("optimizer", None)
    return ManifoldFitModule(problem, theta0, settings, **options)


@contextlib.contextmanager
def quiet():
    """Silence Lightning's set-up chatter (device banners, the few-workers hint)."""
    loggers = [logging.getLogger(n) for n in ("lightning.pytorch.utilities.rank_zero",
                                               "lightning.pytorch.accelerators.cuda",
                                               "lightning.fabric.utilities.distributed")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.WARNING)
    try:
        with warnings.catch_warnings():
            for pattern in IGNORED_WARNINGS:
                warnings.filterwarnings("ignore", message=pattern)
            yield
    finally:
        for lg, lvl in zip(loggers, levels):
            lg.setLevel(lvl)


_quiet = quiet          # the name the tests and scripts used before


def default_trainer(max_epochs: int, **trainer_kwargs) -> L.Trainer:
    """A quiet ``lightning.Trainer`` for fitting (CPU, one device, no logger, checkpoints, bar or
    summary), with ``trainer_kwargs`` (accelerator, devices, strategy, ...) on top."""
    kwargs = dict(max_epochs=max_epochs, accelerator="cpu", devices=1, logger=False,
                  enable_checkpointing=False, enable_progress_bar=False,
                  enable_model_summary=False, deterministic="warn")
    kwargs.update(trainer_kwargs)
    with quiet():
        return L.Trainer(**kwargs)


def fit_with_trainer(problem: FitProblem, settings: FitSettings, trainer: L.Trainer | None = None,
                     *, trainer_kwargs: dict | None = None, module=None
                     ) -> tuple[torch.Tensor, FitHistory, FitSettings]:
    """Run the solver ``settings.solver`` under ``trainer.fit``.

    Args:
        problem: the prepared fit.
        settings: its settings (``max_iter``: epochs at most, unless the trainer sets
            ``max_epochs``, which then wins).
        trainer: a ``lightning.Trainer`` (a pipeline's, with its loggers and callbacks); None:
            :func:`default_trainer` with ``trainer_kwargs``.
        module: a factory ``module(problem, theta0, settings) -> LightningModule`` (e.g. a
            Hydra partial), called with the :class:`FitProblem`, its Θ0 and the settings; None:
            :func:`fit_module` (the solver's module).

    Returns:
        ((R, D, d, K) final Θ of every restart, on Θ0's device; history; the settings the module
        ran with). Under DDP every process returns the same Θ.

    Raises:
        RuntimeError: the trainer ran no epoch (its limits).
    """
    # a Trainer(deterministic=...) sets torch's global flag when it is built: restore the caller's
    was_deterministic = torch.are_deterministic_algorithms_enabled()
    was_warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    try:
        trainer_kwargs = dict(trainer_kwargs or {})
        own = trainer is None                # our quiet default: silence Lightning's chatter too
        if trainer is None:
            epochs = trainer_kwargs.pop("max_epochs", None)
            if epochs is not None and epochs > 0:
                settings = dataclasses.replace(settings, max_iter=int(epochs))
            trainer = default_trainer(settings.max_iter, **trainer_kwargs)
        elif trainer_kwargs:
            raise ValueError("trainer_kwargs: give either a trainer or trainer_kwargs, not both")
        elif trainer.max_epochs is not None and trainer.max_epochs > 0:
            settings = dataclasses.replace(settings, max_iter=int(trainer.max_epochs))
        factory = fit_module if module is None else module
        fitted = factory(problem, problem.theta0, settings)
        data = EdgeDataModule.for_settings(problem.objective, fitted.settings)
        with quiet() if own else warnings.catch_warnings():
            for pattern in IGNORED_WARNINGS:
                warnings.filterwarnings("ignore", message=pattern)
            trainer.fit(fitted, datamodule=data)
    finally:
        torch.use_deterministic_algorithms(was_deterministic, warn_only=was_warn_only)
    history = fitted.history()
    if history.iterations == 0:
        raise RuntimeError("trainer.fit ran no epoch; check the trainer's max_epochs / limits")
    return fitted.fitted_theta().to(problem.theta0.device), history, fitted.settings


__all__ = ["MODES", "EdgeDataModule", "ManifoldFitModule", "AutogradFitModule",
           "Preconditioned", "set_theta", "fit_module", "quiet", "default_trainer",
           "fit_with_trainer"]

