"""Fitting the tangent-space model inside Lightning (§III-C): the ``"autograd"`` solver.

The objective is the one of ``objective.py``. Two modes of :class:`ManifoldFitModule`:

- ``"autograd"``: minibatches of neighbour pairs (edges). For each batch a closed-form E-step
  gives the alignment factors ε of its edges for the current Θ (held fixed); the batch's share of
  the objective, Σ_batch ||H_Θ(x̄)ε − Δ||² + λΣ||ε||² + λ(|batch|/E)·smoothness, is then
  differentiated in Θ and Adam takes one step. At the end of each epoch the closed-form gauge
  step (:func:`objective.rebalance`, an exact minimiser over a flat direction of the objective)
  is applied to Θ, and the full objective is evaluated. Under DDP each device sees its share of
  the edges, the gradients are all-reduced, and the epoch-end work (full E-step, gauge step) is
  done identically on every device.
- ``"als"``: manual optimisation; each epoch is one closed-form alternation
  (:func:`fit.als_iteration`) on the full problem, so that a training pipeline can drive the
  paper's ALS with Lightning's loop, logging and callbacks.

Both log ``train/objective_restart{r}``, ``train/objective_best`` and ``train/error`` each epoch and
stop once no restart's objective decreased by more than ``tol`` (relative) over an epoch.
:func:`fit_autograd` is the entry point ``fit_manifold(..., solver="autograd")`` calls.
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

from .fit import ALSState, FitHistory, FitSettings, als_iteration, als_start
from .objective import TangentProblem, e_step, rebalance, regulariser, tangents

MODES = ("autograd", "als")


class EdgeDataModule(L.LightningDataModule):
    """Minibatches of edge indices.

    Each batch is a one-element tuple holding a (B,) int64 tensor of edge indices into the
    problem's (E, ...) tensors. Batches are shuffled with a seeded generator; under a distributed
    strategy Lightning swaps in a ``DistributedSampler`` so that each device gets its share.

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
        generator = torch.Generator().manual_seed(self.seed)
        return DataLoader(TensorDataset(torch.arange(self.num_edges)), batch_size=self.batch_size,
                          shuffle=self.shuffle, generator=generator if self.shuffle else None)

    @classmethod
    def for_settings(cls, problem: TangentProblem, settings: FitSettings) -> "EdgeDataModule":
        """The data module matching a problem and its settings."""
        return cls(problem.num_edges, settings.batch_size, settings.seed,
                   single_batch=settings.solver == "als")


class ManifoldFitModule(L.LightningModule):
    """Θ of R restarts fitted to a :class:`TangentProblem` by Lightning.

    The module receives the problem and the initial Θ; it does not build them. Θ is the only
    parameter; the problem's tensors are buffers (they move with the module), and so is the
    history of the objective, so that it survives a ``ddp_spawn`` round trip.

    Args:
        problem: the fitting data (E edges, D dims, K kernels).
        theta0: (R, D, d, K) initial Θ.
        settings: λ, tolerance, max_iter (epochs), lr, and solver: ``"autograd"`` (minibatch
            E-step + Adam on Θ) or ``"als"`` (one closed-form alternation per epoch).
        gauge_step: apply the closed-form gauge step to Θ at the end of each autograd epoch.
        min_epochs: autograd epochs run before the tolerance is checked.
    """

    def __init__(self, problem: TangentProblem, theta0: torch.Tensor, settings: FitSettings, *,
                 gauge_step: bool = True, min_epochs: int = 5):
        super().__init__()
        if settings.solver not in MODES:
            raise ValueError(f"settings.solver: expected one of {MODES}, got {settings.solver!r}")
        dim, k = problem.deltas.shape[1], problem.features.shape[1]
        if (theta0.dim() != 4 or theta0.shape[1] != dim or theta0.shape[3] != k
                or theta0.shape[2] != settings.d):
            raise ValueError(f"theta0: expected shape (R, D, d, K) = (R, {dim}, {settings.d}, {k}), "
                             f"got {tuple(theta0.shape)}")
        self.settings = settings
        self.mode = settings.solver
        self.gauge_step = gauge_step
        self.min_epochs = min_epochs
        self.automatic_optimization = self.mode == "autograd"
        self.scale = float(problem.scale)
        self.theta = nn.Parameter(theta0.detach().clone())
        self.register_buffer("features", problem.features.detach().clone())
        self.register_buffer("deltas", problem.deltas.detach().clone())
        self.register_buffer("smooth", problem.smooth.detach().clone())
        r = theta0.shape[0]
        nan = torch.full((r, max(settings.max_iter, 1)), float("nan"), dtype=theta0.dtype)
        self.register_buffer("objective_history", nan)
        self.register_buffer("final_data", torch.full((r,), float("nan"), dtype=theta0.dtype))
        self.register_buffer("epochs_run", torch.zeros((), dtype=torch.long))
        self.register_buffer("converged", torch.zeros((), dtype=torch.bool))
        self._als: ALSState | None = None
        self.save_hyperparameters({"settings": dataclasses.asdict(settings),
                                   "gauge_step": gauge_step, "min_epochs": min_epochs})

    # ------------------------------------------------------------------ helpers
    @property
    def problem(self) -> TangentProblem:
        """The fitting problem on the module's device."""
        return TangentProblem(self.deltas, self.features, self.smooth, self.scale)

    @property
    def num_edges(self) -> int:
        return self.deltas.shape[0]

    def full_objective(self, theta: torch.Tensor | None = None):
        """Full E-step at Θ, the gauge step, and the objective there.

        Returns:
            ((R, D, d, K) gauge-balanced Θ, (R,) objective, (R,) data term).
        """
        theta = self.theta.detach() if theta is None else theta
        with torch.no_grad():
            eps, data = e_step(theta, self.features, self.deltas, self.settings.lam)
            theta, eps = rebalance(theta, eps, self.smooth)
            total = data + regulariser(theta, eps, self.smooth, self.settings.lam)
        return theta, total, data

    def batch_loss(self, idx: torch.Tensor) -> torch.Tensor:
        """The batch's share of the objective, differentiable in Θ with ε from a closed-form
        E-step held fixed.

        Args:
            idx: (B,) edge indices.

        Returns:
            (R,) loss of each restart.
        """
        lam = self.settings.lam
        f, delta = self.features[idx], self.deltas[idx]
        with torch.no_grad():
            eps, _ = e_step(self.theta.detach(), f, delta, lam)        # (R, B, d)
        h = tangents(self.theta, f)                                     # (R, B, D, d)
        resid = (h * eps[:, :, None, :]).sum(-1) - delta                # (R, B, D)
        data = resid.pow(2).sum((1, 2))
        return data + regulariser(self.theta, eps, self.smooth, lam, idx.shape[0] / self.num_edges)

    # ------------------------------------------------------------------ Lightning hooks
    def configure_optimizers(self):
        if self.mode == "als":
            return None
        return torch.optim.Adam([self.theta], lr=self.settings.lr)

    def on_fit_start(self) -> None:
        if self.mode == "als":
            self._als = als_start(self.theta.detach(), self.problem, self.settings.lam)
            with torch.no_grad():
                self.theta.copy_(self._als.theta)

    def training_step(self, batch, batch_idx):
        if self.mode == "als":
            with torch.no_grad():
                self._als = als_iteration(self._als, self.problem, self.settings.lam)
                self.theta.copy_(self._als.theta)
            return None
        (idx,) = batch
        loss = self.batch_loss(idx).sum()       # restarts are independent: their sum
        return loss

    def on_train_epoch_end(self) -> None:
        if self.mode == "als":
            total, data = self._als.total, self._als.data
        else:
            theta, total, data = self.full_objective()
            if self.gauge_step:
                with torch.no_grad():
                    self.theta.copy_(theta)
                    if self.trainer.world_size > 1:   # keep every device bit-identical
                        self.theta.copy_(self.trainer.strategy.broadcast(self.theta.detach(), 0))
                if getattr(self, "_reset", False):
                    opt = self.optimizers().optimizer if hasattr(self.optimizers(), "optimizer") else self.optimizers()
                    opt.state.clear()
        epoch = int(self.epochs_run)
        prev = self.objective_history[:, epoch - 1] if epoch > 0 else None
        if epoch < self.objective_history.shape[1]:
            self.objective_history[:, epoch] = total
        self.final_data.copy_(data)
        self.epochs_run += 1
        best = int(torch.argmin(total))
        sync = self.trainer.world_size > 1
        for r, v in enumerate(total):
            self.log(f"train/objective_restart{r}", v, sync_dist=sync)
        self.log("train/objective_best", total[best], sync_dist=sync)
        self.log("train/error", data[best] / self.scale, sync_dist=sync)
        if prev is not None and (self.mode == "als" or epoch + 1 >= self.min_epochs):
            done = bool(((prev - total) <= self.settings.tol * prev.abs()).all())
            if sync:
                done = self.trainer.strategy.reduce_boolean_decision(done, all=True)
            if done:
                self.converged.fill_(True)
                self.trainer.should_stop = True

    # ------------------------------------------------------------------ results
    def best_theta(self) -> torch.Tensor:
        """(D, d, K) Θ of the restart with the smallest final objective."""
        return self.theta.detach()[self.history().best].clone()

    def history(self) -> FitHistory:
        """What fitting did, as a :class:`FitHistory` (seconds left 0)."""
        n = min(int(self.epochs_run), self.objective_history.shape[1])
        obj = self.objective_history[:, :n].cpu()
        best = int(torch.argmin(obj[:, -1])) if n > 0 else 0
        err = float(self.final_data[best]) / self.scale if n > 0 else float("nan")
        return FitHistory(objective=obj.tolist(), best=best, iterations=n,
                          converged=bool(self.converged), error=err)


@contextlib.contextmanager
def _quiet():
    """Silence Lightning's set-up chatter (device banners, the few-workers hint)."""
    loggers = [logging.getLogger(n) for n in ("lightning.pytorch.utilities.rank_zero",
                                               "lightning.pytorch.accelerators.cuda",
                                               "lightning.fabric.utilities.distributed")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.WARNING)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*does not have many workers.*")
            warnings.filterwarnings("ignore", message=".*`configure_optimizers` returned `None`.*")
            yield
    finally:
        for lg, lvl in zip(loggers, levels):
            lg.setLevel(lvl)


def fit_lightning(problem: TangentProblem, theta0: torch.Tensor, settings: FitSettings,
                  trainer_kwargs: dict | None = None, **module_kwargs
                  ) -> tuple[torch.Tensor, FitHistory]:
    """Fit Θ with a ``lightning.Trainer`` in the mode ``settings.solver`` (``"autograd"`` or
    ``"als"``).

    Args:
        problem: the fitting data.
        theta0: (R, D, d, K) initial Θ.
        settings: solver settings; ``max_iter`` is the number of epochs at most.
        trainer_kwargs: extra ``lightning.Trainer`` arguments (accelerator, devices, strategy...).
        **module_kwargs: passed to :class:`ManifoldFitModule`.

    Returns:
        ((R, D, d, K) final Θ of all restarts, on theta0's device, history).
    """
    module = ManifoldFitModule(problem, theta0, settings, **module_kwargs)
    data = EdgeDataModule.for_settings(problem, settings)
    kwargs = dict(max_epochs=settings.max_iter, accelerator="cpu", devices=1, logger=False,
                  enable_checkpointing=False, enable_progress_bar=False,
                  enable_model_summary=False, deterministic="warn")
    kwargs.update(trainer_kwargs or {})
    was_deterministic = torch.are_deterministic_algorithms_enabled()
    was_warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    try:
        with _quiet():
            trainer = L.Trainer(**kwargs)
            trainer.fit(module, datamodule=data)
    finally:
        torch.use_deterministic_algorithms(was_deterministic, warn_only=was_warn_only)
    theta = module.theta.detach().to(theta0.device).clone()
    return theta, module.history()


def fit_autograd(problem: TangentProblem, theta0: torch.Tensor, settings: FitSettings,
                 trainer_kwargs: dict | None = None) -> tuple[torch.Tensor, FitHistory]:
    """The ``"autograd"`` solver of :func:`fit_manifold`: minibatch E-steps and Adam on Θ.

    Args:
        problem: the fitting data.
        theta0: (R, D, d, K) initial Θ.
        settings: λ, tol, max_iter (epochs), batch_size, lr, seed (of the shuffle).
        trainer_kwargs: extra ``lightning.Trainer`` arguments, e.g.
            ``{"accelerator": "cpu", "devices": 2, "strategy": "ddp"}``.

    Returns:
        ((R, D, d, K) final Θ of all restarts, history). Under DDP every process returns the same
        trained Θ.
    """
    settings = dataclasses.replace(settings, solver="autograd")
    return fit_lightning(problem, theta0, settings, trainer_kwargs)
