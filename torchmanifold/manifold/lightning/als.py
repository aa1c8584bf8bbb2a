"""The ``"als"`` solver as a LightningModule with manual optimisation (one ALS update an epoch)."""
from __future__ import annotations

import dataclasses

import torch
from torch import nn

from ..objective import TangentProblem
from ..problem import FitHistory, FitProblem, FitSettings
from ..shard import distributed_shard, shard_problem
from ..solvers import als as als_solver
from ..solvers import autograd as ag
from ..solvers.als import ALSState
from .base import EdgeProblemModule

#: the solver :class:`ManifoldFitModule` runs (autograd: :class:`AutogradFitModule`)
ALS_MODES = ("als",)


class ManifoldFitModule(EdgeProblemModule):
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
        gauge_step, precondition: accepted for :func:`fit_module`'s common options
            (ALS does not use them).

    After ``trainer.fit``, :meth:`fitted_theta` gives the (R, D, d, K) Θ of every restart,
    :meth:`best_theta` the (D, d, K) Θ kept and :meth:`history` the :class:`FitHistory`: the Θ
    of the solver's own loop (:func:`torchmanifold.fit_manifold` without a trainer).

    Raises:
        ValueError: a ``problem`` that is a TangentProblem without ``theta0`` and ``settings``,
            a ``settings.solver`` other than ``"als"``, or a ``theta0`` not (R, D, d, K) with
            the problem's D, K and the settings' d.
    """

    def __init__(self, problem: FitProblem | TangentProblem, theta0: torch.Tensor | None = None,
                 settings: FitSettings | None = None, *, gauge_step: bool | None = None,
                 precondition: bool | None = None):
        super().__init__()
        if isinstance(problem, FitProblem):
            theta0 = problem.theta0 if theta0 is None else theta0
            settings = problem.settings if settings is None else settings
            problem = problem.objective
        if settings is None or theta0 is None:
            raise ValueError("problem: expected a FitProblem, or a TangentProblem with theta0 "
                             "and settings")
        overrides = {k: v for k, v in dict(gauge_step=gauge_step,
                                           precondition=precondition).items() if v is not None}
        settings = dataclasses.replace(settings, **overrides)
        if settings.solver not in ALS_MODES:
            raise ValueError(f"settings.solver: expected one of {ALS_MODES} for "
                             f"ManifoldFitModule (autograd: AutogradFitModule, or fit_module "
                             f"for either), got {settings.solver!r}")
        dim, k = problem.deltas.shape[1], problem.features.shape[1]
        if (not isinstance(theta0, torch.Tensor) or theta0.dim() != 4 or theta0.shape[1] != dim
                or theta0.shape[2] != settings.d or theta0.shape[3] != k):
            raise ValueError(f"theta0: expected shape (R, D, d, K) = (R, {dim}, {settings.d}, "
                             f"{k}), got {tuple(getattr(theta0, 'shape', ()))}")
        self.settings = settings
        self.mode = settings.solver
        self.gauge_step = settings.gauge_step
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


__all__ = ["ManifoldFitModule"]
