"""The ``"autograd"`` solver as an ordinary LightningModule (automatic optimisation)."""
from __future__ import annotations

import dataclasses

import torch
from torch import nn
from torch.nn.utils import parametrize
from torch.utils.data import DataLoader

from ..model import TangentSpaceModel
from ..problem import FitHistory, FitProblem, FitSettings
from ..solvers import autograd as ag
from .base import EdgeProblemModule
from .data import EdgeDataModule
from .parametrisation import Preconditioned, set_theta


class AutogradFitModule(EdgeProblemModule):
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
        gauge_step, precondition, optimizer: override the settings' (None: the
            settings').

    Raises:
        ValueError: a ``problem`` that is not a :class:`FitProblem`; settings no solver can use
            (:meth:`FitSettings.check`, naming the field) or a ``solver`` other than
            ``"autograd"``; ``models`` not of the problem's D, d, K or RBF centres; a ``theta0``
            not (R, D, d, K).
    """

    def __init__(self, problem: FitProblem, theta0: torch.Tensor | None = None,
                 settings: FitSettings | None = None, *, models=None,
                 gauge_step: bool | None = None, precondition: bool | None = None,
                 optimizer: str | None = None):
        super().__init__()
        if not isinstance(problem, FitProblem):
            raise ValueError(f"problem: expected a FitProblem (fit.prepare_fit), got "
                             f"{type(problem).__name__}")
        settings = problem.settings if settings is None else settings
        overrides = {k: v for k, v in dict(gauge_step=gauge_step, precondition=precondition,
                                           optimizer=optimizer).items()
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


__all__ = ["AutogradFitModule"]
