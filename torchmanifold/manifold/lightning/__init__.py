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

from .als import ManifoldFitModule
from .autograd import AutogradFitModule
from .data import EdgeDataModule
from .parametrisation import Preconditioned, set_theta
from .trainer import MODES, default_trainer, fit_module, fit_with_trainer, quiet

__all__ = ["MODES", "EdgeDataModule", "ManifoldFitModule", "AutogradFitModule",
           "Preconditioned", "set_theta", "fit_module", "quiet", "default_trainer",
           "fit_with_trainer"]
