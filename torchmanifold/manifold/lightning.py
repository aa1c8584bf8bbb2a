"""The registered solvers inside Lightning: ``trainer.fit`` runs their iterations (§III-C).

:class:`ManifoldFitModule` receives the prepared problem (:func:`fit.prepare_fit`) and runs one
solver's own steps, so that a training pipeline gets Lightning's loop, loggers, callbacks and
strategies while fitting exactly what :func:`fit.fit_manifold` fits without a trainer:

- ``"als"``: manual optimisation; each epoch is one :func:`solvers.als.als_update` on the full
  problem, and the fit stops by ALS's own rule (no restart left active). Under DDP each device
  holds its share of the edges and every sum over edges is all-reduced (:mod:`.shard`), so Θ
  and every decision of the loop are the same on every device.
- ``"autograd"``: automatic optimisation over minibatches of edges; each step is
  :func:`solvers.autograd.batch_loss` and Adam, each epoch ends with
  :func:`solvers.autograd.full_objective`, and the fit stops by
  :func:`solvers.autograd.converged`. Under DDP each device sees its share of the edges, the
  gradients are all-reduced, and the epoch-end work is done on every device with rank 0's result
  broadcast, so that Θ, the history and the stopping decision are bit-identical everywhere.

Both log ``train/objective_restart{r}``, ``train/objective_best`` and ``train/error`` each epoch.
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
from torch.utils.data import DataLoader, TensorDataset

from .objective import TangentProblem
from .problem import FitHistory, FitProblem, FitSettings
from .shard import distributed_shard, shard_problem
from .solvers import als as als_solver
from .solvers import autograd as ag
from .solvers.als import ALSState
from .solvers.autograd import EdgeIndices, whitening  # noqa: F401  (re-exported)

MODES = ("autograd", "als")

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
        return cls(problem.num_edges, settings.batch_size, settings.seed,
                   single_batch=settings.solver == "als")


class ManifoldFitModule(L.LightningModule):
    """Θ of R restarts fitted by one registered solver's iterations under ``trainer.fit``.

    The module receives the problem and Θ0; it does not build them. The problem's tensors are
    buffers (they move with the module), and so is the history of the objective, so that it
    survives a ``ddp_spawn`` round trip.

    The only parameter is ``phi`` (R, D, d, K): Θ in the solver's coordinates (whitened features
    for autograd, :func:`solvers.autograd.whitening`; Θ itself for ALS); the property ``theta``
    (R, D, d, K) is Θ = Φ W, differentiable in Φ.

    Args:
        problem: the prepared :class:`FitProblem` (then ``theta0`` and ``settings`` default to
            its own), or the objective's :class:`TangentProblem` (E edges, D dims, K kernels).
        theta0: (R, D, d, K) initial Θ.
        settings: the fit's settings; ``solver`` picks the mode (``"als"`` or ``"autograd"``).
        gauge_step, precondition, patience: override the settings' autograd options (None:
            the settings').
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
        if settings.solver not in MODES:
            raise ValueError(f"settings.solver: expected one of {MODES} under Lightning, got "
                             f"{settings.solver!r}")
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
        self.automatic_optimization = self.mode == "autograd"
        self.scale = float(problem.scale)
        dtype = problem.features.dtype
        self.register_buffer("features", problem.features.detach().clone())
        self.register_buffer("deltas", problem.deltas.detach().clone())
        self.register_buffer("smooth", problem.smooth.detach().clone())
        w, w_inv, f_white, s_white = ag.coordinates(
            problem, settings.precondition and self.mode == "autograd")
        self.register_buffer("whiten", w.detach().clone())
        self.register_buffer("features_white", f_white.detach().clone())
        self.register_buffer("smooth_white", s_white.detach().clone())
        self.phi = nn.Parameter((theta0.detach().to(dtype) @ w_inv).contiguous())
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
        """(R, D, d, K) Θ = Φ W (differentiable in Φ)."""
        return self.phi @ self.whiten

    @property
    def problem(self) -> TangentProblem:
        """The fitting problem on the module's device."""
        return TangentProblem(self.deltas, self.features, self.smooth, self.scale)

    @property
    def num_edges(self) -> int:
        return self.deltas.shape[0]

    def full_objective(self):
        """:func:`solvers.autograd.full_objective` at the current Φ.

        Returns:
            ((R, D, d, K) gauge-balanced Φ, (R,) objective, (R,) data term Σ||Hε − Δ||²).
        """
        return ag.full_objective(self.phi, self.features_white, self.deltas, self.smooth_white,
                                 self.settings.lam, self.gauge_step)

    def batch_loss(self, idx: torch.Tensor) -> torch.Tensor:
        """:func:`solvers.autograd.batch_loss` of the edges ``idx`` (B,): (R,) differentiable."""
        return ag.batch_loss(self.phi, self.features_white, self.deltas, self.smooth_white,
                             self.settings.lam, idx, self.num_edges)

    # ------------------------------------------------------------------ Lightning hooks
    def configure_optimizers(self):
        if self.mode == "als":
            return None
        return torch.optim.Adam([self.phi], lr=self.settings.lr)

    def on_fit_start(self) -> None:
        if self.mode == "als":
            # under DDP this device's share of the edges, its sums all-reduced (one built
            # problem: its cached feature table serves every epoch)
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
        if self.mode == "als":
            with torch.no_grad():
                self._als, self._als_active = als_solver.als_update(
                    self._als, self._als_active, self._als_problem, self.settings.lam,
                    self.settings.tol, int(self.epochs_run) + 1)
                self.phi.copy_(self._als.theta)
            return None
        (idx,) = batch
        return self.batch_loss(idx).sum()      # restarts are independent: minimise their sum

    def on_train_epoch_end(self) -> None:
        if self.mode == "als":
            total, data = self._als.total, self._als.data
        else:
            phi, total, data = self.full_objective()
            if self.trainer.world_size > 1:
                # every device computed the same; rank 0's result makes it the same to the last
                # bit, so that the history, the logs and the stopping decision agree everywhere
                phi, total, data = self._from_rank_zero(phi, total, data)
            with torch.no_grad():
                self.phi.copy_(phi)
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
        # identical on every device; the sync (a mean of equal numbers, exact) keeps Lightning's
        # epoch-level metrics valid for callbacks on every rank without its warning
        self.log_dict(values, sync_dist=self.trainer.world_size > 1)
        if self._converged(epoch + 1):
            self.converged.fill_(True)
            self.trainer.should_stop = True

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # the history may have grown in another process (ddp_spawn): take the incoming size
        key = prefix + "objective_history"
        incoming = state_dict.get(key)
        if incoming is not None and incoming.shape != self.objective_history.shape:
            device = self.objective_history.device
            self.objective_history = torch.empty_like(incoming, device=device)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _from_rank_zero(self, phi: torch.Tensor, total: torch.Tensor, data: torch.Tensor):
        """(Φ, total, data) of rank 0, with one broadcast."""
        packed = torch.cat([phi.reshape(-1), total, data])
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            torch.distributed.broadcast(packed, src=0)
        else:                                    # other strategies: their own broadcast
            packed = self.trainer.strategy.broadcast(packed, 0).to(phi.device)
        r = total.shape[0]
        return packed[:phi.numel()].view_as(phi), packed[-2 * r:-r], packed[-r:]

    def _converged(self, n: int) -> bool:
        """The solver's own stopping rule after n recorded epochs."""
        if self.mode == "als":                   # als.iterate's rule: no restart left active
            return not bool(self._als_active.any())
        return ag.converged(self.objective_history[:, :n], self.settings.tol, self.patience)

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
        module: a factory ``module(problem, theta0, settings) -> ManifoldFitModule`` (e.g. a
            Hydra partial), called with the :class:`FitProblem`, its Θ0 and the settings; None:
            :class:`ManifoldFitModule`.

    Returns:
        ((R, D, d, K) final Θ of every restart, on Θ0's device; history; the settings the module
        ran with). Under DDP every process returns the same Θ.

    Raises:
        RuntimeError: the trainer ran no epoch (its limits).
    """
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
    factory = ManifoldFitModule if module is None else module
    fitted = factory(problem, problem.theta0, settings)
    data = EdgeDataModule.for_settings(problem.objective, fitted.settings)
    was_deterministic = torch.are_deterministic_algorithms_enabled()
    was_warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    try:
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


__all__ = ["MODES", "EdgeDataModule", "ManifoldFitModule", "quiet", "default_trainer",
           "fit_with_trainer", "whitening"]
