"""Running a fitting module under ``trainer.fit``: the module for a solver, a quiet default trainer."""
from __future__ import annotations

import atexit
import contextlib
import dataclasses
import logging
import warnings

import lightning as L
import torch
from lightning.pytorch.strategies.launchers.multiprocessing import _MultiProcessingLauncher

from ..problem import FitHistory, FitProblem, FitSettings
from .als import ManifoldFitModule
from .autograd import AutogradFitModule
from .data import EdgeDataModule

MODES = ("autograd", "als")

# Lightning's hints that do not apply to a one-batch, optimiser-free (ALS) loop on CPU
IGNORED_WARNINGS = (".*does not have many workers.*", ".*configure_optimizers` returned `None`.*",
                    r".*isinstance\(treespec, LeafSpec\).*", ".*LeafSpec.*is deprecated.*")


def fit_module(problem: FitProblem, theta0: torch.Tensor | None = None,
               settings: FitSettings | None = None, **options) -> L.LightningModule:
    """The library's LightningModule for a fit: :class:`AutogradFitModule` for
    ``settings.solver == "autograd"``, else :class:`ManifoldFitModule` (ALS).

    This is the default module of :func:`fit_with_trainer` and of
    ``configs/model/default.yaml``.

    Args:
        problem: the prepared :class:`FitProblem`.
        theta0: (R, D, d, K) initial Θ (default: the problem's).
        settings: the fit's settings (default: the problem's); its ``solver`` picks the module.
        **options: ``gauge_step``, ``precondition``, ``optimizer``: the autograd module's
            overrides; the ALS module ignores those it does not take.

    Returns:
        The module, ready for ``trainer.fit``.

    Raises:
        ValueError: as the chosen module's constructor (:class:`ManifoldFitModule`,
            :class:`AutogradFitModule`).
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


def _destroy_process_group() -> None:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()


class ReleaseProcessGroup(L.Callback):
    """Destroys a gloo process group the fit created, before its process ends.

    torch aborts a process (SIGABRT, "terminate called without an active exception") that exits
    with a live gloo group; Lightning destroys only NCCL groups at exit. A ``ddp_spawn`` worker
    ends right after the fit, so its group goes at teardown; a process that lives on (``ddp``,
    torchrun) keeps its group until exit, as Lightning does for NCCL.
    """

    def teardown(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        dist = torch.distributed
        if not (dist.is_available() and dist.is_initialized()) or dist.get_backend() != "gloo":
            return
        if isinstance(trainer.strategy.launcher, _MultiProcessingLauncher):
            _destroy_process_group()
        else:
            atexit.unregister(_destroy_process_group)    # once, however many fits
            atexit.register(_destroy_process_group)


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
            :func:`default_trainer` with ``trainer_kwargs``. A :class:`ReleaseProcessGroup` is
            added to its callbacks unless it has one.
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
        if not any(isinstance(c, ReleaseProcessGroup) for c in trainer.callbacks):
            trainer.callbacks.append(ReleaseProcessGroup())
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


__all__ = ["MODES", "IGNORED_WARNINGS", "ReleaseProcessGroup", "default_trainer", "fit_module",
           "fit_with_trainer", "quiet"]
