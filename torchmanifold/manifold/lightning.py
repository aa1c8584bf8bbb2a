"""Fitting the tangent-space model inside Lightning (§III-C): the ``"autograd"`` solver.

The objective is the one of ``objective.py``. Two modes of :class:`ManifoldFitModule`:

- ``"autograd"``: minibatches of neighbour pairs (edges). For each batch a closed-form E-step
  gives the alignment factors ε of its edges for the current Θ (held fixed); the batch's share of
  the objective, Σ_batch ||H_Θ(x̄)ε − Δ||² + λΣ||ε||² + λ(|batch|/E)·smoothness, is then
  differentiated in Θ and Adam takes one step. At the end of each epoch the closed-form gauge
  step (:func:`objective.rebalance`, an exact minimiser over a flat direction of the objective)
  is applied to Θ, and the full objective is evaluated. Under DDP each device sees its share of
  the edges, the gradients are all-reduced, and the epoch-end work (full E-step on all edges,
  gauge step) is done on every device, with rank 0's result broadcast so that Θ, the history and
  the stopping decision are bit-identical everywhere.
- ``"als"``: manual optimisation; each epoch is one closed-form alternation
  (:func:`fit.als_iteration`) on the full problem, so that a training pipeline can drive the
  paper's ALS with Lightning's loop, logging and callbacks.

Adam runs on Θ in whitened feature coordinates (see :class:`ManifoldFitModule`): RBF features
overlap so much that plain Adam on Θ makes little progress, while whitened it matches ALS.

Both log ``train/objective_restart{r}``, ``train/objective_best`` and ``train/error`` each epoch.
ALS stops once no restart's objective decreased by more than ``tol`` (relative) over an
iteration, exactly as :func:`fit.fit_als`; autograd, whose objective is noisy, once over the
last few epochs no restart's best objective so far decreased by more than ``tol`` per epoch.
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
from torch.utils.data import DataLoader, TensorDataset, default_collate

from .fit import ALSState, FitHistory, FitSettings, als_start, als_update
from .objective import TangentProblem, e_step, rebalance, regulariser, tangents

MODES = ("autograd", "als")


class EdgeIndices(TensorDataset):
    """The ``TensorDataset`` of ``arange(E)``, fetching a whole batch with one indexing operation
    (the per-item fetch and collate of a plain ``TensorDataset`` costs more than a training step
    on small problems)."""

    def __init__(self, num_edges: int):
        super().__init__(torch.arange(num_edges))

    def __getitems__(self, indices) -> list[torch.Tensor]:
        return [self.tensors[0][torch.as_tensor(indices, dtype=torch.long)]]


def _edge_batch(data: list) -> tuple[torch.Tensor]:
    """Collate a batch of edge indices into ``((B,) indices,)``: what
    :meth:`EdgeIndices.__getitems__` fetched, or single ``(index,)`` items."""
    if len(data) == 1 and isinstance(data[0], torch.Tensor):
        return (data[0],)
    return tuple(default_collate(data))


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
        return DataLoader(EdgeIndices(self.num_edges), batch_size=self.batch_size,
                          shuffle=self.shuffle, generator=generator if self.shuffle else None,
                          collate_fn=_edge_batch)

    @classmethod
    def for_settings(cls, problem: TangentProblem, settings: FitSettings) -> "EdgeDataModule":
        """The data module matching a problem and its settings."""
        return cls(problem.num_edges, settings.batch_size, settings.seed,
                   single_batch=settings.solver == "als")


class ManifoldFitModule(L.LightningModule):
    """Θ of R restarts fitted to a :class:`TangentProblem` by Lightning.

    The module receives the problem and the initial Θ; it does not build them. The problem's
    tensors are buffers (they move with the module), and so is the history of the objective, so
    that it survives a ``ddp_spawn`` round trip.

    The only parameter is ``phi`` (R, D, d, K): Θ in whitened feature coordinates; the property
    ``theta`` (R, D, d, K) is Θ itself, differentiable in Φ. Θ = Φ W with
    W = (FᵀF/E + δI)^{-1/2} the inverse square root of the features' second moment. The objective
    is unchanged (H_Θ(x̄) = Φ W f(x̄)), but its curvature in Φ is far better conditioned: RBF
    features overlap, FᵀF has a condition number near 1e7 on typical data, and Adam on raw Θ
    crawls along its small-eigenvalue directions. With ``precondition=False`` W = I and Φ = Θ.
    The gauge step acts on the d axis (Θ → ΘA), which commutes with W, so it is applied to Φ
    directly with the whitened smoothness matrix.

    Args:
        problem: the fitting data (E edges, D dims, K kernels).
        theta0: (R, D, d, K) initial Θ.
        settings: λ, tol, max_iter (epochs), lr, and solver: ``"autograd"`` (minibatch
            E-step + Adam on Θ) or ``"als"`` (one closed-form alternation per epoch).
        gauge_step: apply the closed-form gauge step at the end of each autograd epoch.
        precondition: optimise Θ in whitened feature coordinates (autograd).
        patience: autograd stops once, over the last ``patience`` epochs, the best objective so
            far of every restart fell by less than ``tol`` (relative) per epoch on average.
    """

    def __init__(self, problem: TangentProblem, theta0: torch.Tensor, settings: FitSettings, *,
                 gauge_step: bool = True, precondition: bool = True, patience: int = 5):
        super().__init__()
        if settings.solver not in MODES:
            raise ValueError(f"settings.solver: expected one of {MODES}, got {settings.solver!r}")
        dim, k = problem.deltas.shape[1], problem.features.shape[1]
        if (not isinstance(theta0, torch.Tensor) or theta0.dim() != 4 or theta0.shape[1] != dim
                or theta0.shape[2] != settings.d or theta0.shape[3] != k):
            raise ValueError(f"theta0: expected shape (R, D, d, K) = (R, {dim}, {settings.d}, "
                             f"{k}), got {tuple(getattr(theta0, 'shape', ()))}")
        if not isinstance(patience, int) or patience < 1:
            raise ValueError(f"patience: expected a positive integer, got {patience!r}")
        self.settings = settings
        self.mode = settings.solver
        self.gauge_step = gauge_step
        self.patience = patience
        self.automatic_optimization = self.mode == "autograd"
        self.scale = float(problem.scale)
        dtype = problem.features.dtype
        self.register_buffer("features", problem.features.detach().clone())
        self.register_buffer("deltas", problem.deltas.detach().clone())
        self.register_buffer("smooth", problem.smooth.detach().clone())
        if precondition and self.mode == "autograd":
            w, w_inv, f_white, s_white = whitening(problem.features, problem.smooth)
        else:
            w = w_inv = torch.eye(k, dtype=dtype, device=problem.features.device)
            f_white, s_white = problem.features, problem.smooth
        self.register_buffer("whiten", w)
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
        self.save_hyperparameters({"settings": dataclasses.asdict(settings),
                                   "gauge_step": gauge_step, "precondition": precondition,
                                   "patience": patience})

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
        """Full E-step on all edges, the gauge step, and the objective there.

        Returns:
            ((R, D, d, K) gauge-balanced Φ, (R,) objective, (R,) data term Σ||Hε − Δ||²).
        """
        lam = self.settings.lam
        with torch.no_grad():
            phi = self.phi.detach()
            eps, data = e_step(phi, self.features_white, self.deltas, lam)
            if self.gauge_step:
                phi, eps = rebalance(phi, eps, self.smooth_white)
            total = data + regulariser(phi, eps, self.smooth_white, lam)
        return phi, total, data

    def batch_loss(self, idx: torch.Tensor) -> torch.Tensor:
        """The batch's share of the objective, differentiable in Θ, with ε from a closed-form
        E-step on the batch held fixed:
        Σ_batch ||H(x̄)ε − Δ||² + λΣ_batch||ε||² + λ(|batch|/E)·smoothness.

        Args:
            idx: (B,) edge indices.

        Returns:
            (R,) loss of each restart.
        """
        lam = self.settings.lam
        f, delta = self.features_white[idx], self.deltas[idx]
        with torch.no_grad():
            eps, _ = e_step(self.phi.detach(), f, delta, lam)            # (R, B, d)
        h = tangents(self.phi, f)                                       # (R, B, D, d)
        resid = (h * eps[:, :, None, :]).sum(-1) - delta                # (R, B, D)
        weight = idx.shape[0] / self.num_edges
        return resid.pow(2).sum((1, 2)) + regulariser(self.phi, eps, self.smooth_white, lam,
                                                     weight)

    # ------------------------------------------------------------------ Lightning hooks
    def configure_optimizers(self):
        if self.mode == "als":
            return None
        return torch.optim.Adam([self.phi], lr=self.settings.lr)

    def on_fit_start(self) -> None:
        if self.mode == "als":
            self._als = als_start(self.theta.detach(), self.problem, self.settings.lam)
            self._als_active = torch.ones(self._als.total.shape[0], dtype=torch.bool,
                                          device=self._als.total.device)
            with torch.no_grad():
                self.phi.copy_(self._als.theta)

    def training_step(self, batch, batch_idx):
        if self.mode == "als":
            with torch.no_grad():
                self._als, self._als_active = als_update(
                    self._als, self._als_active, self.problem, self.settings.lam,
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
        best = _argmin(total)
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
        """The stopping rule after n recorded epochs."""
        hist = self.objective_history[:, :n]
        tol = self.settings.tol
        if self.mode == "als":          # the rule of fit_als
            return not bool(self._als_active.any())
        else:
            p = self.patience
            if n <= p:
                return False
            best = torch.cummin(hist.nan_to_num(nan=float("inf")), dim=1).values
            before, now, allowed = best[:, -1 - p], best[:, -1], tol * p
        # a restart that has diverged (non-finite) has nothing left to converge
        done = ((before - now) <= allowed * before.abs()) | ~torch.isfinite(now)
        return bool(done.all())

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
        best = _argmin(obj[:, -1]) if n > 0 else 0
        err = float(self.final_data[best]) / self.scale if n > 0 else float("nan")
        return FitHistory(objective=obj.tolist(), best=best, iterations=n,
                          converged=bool(self.converged), error=err)


def whitening(features: torch.Tensor, smooth: torch.Tensor, ridge: float = 1e-6):
    """The whitened coordinates of the features, computed in float64.

    W = (FᵀF/E + δI)^{-1/2} with δ = ridge · tr(FᵀF/E)/K, so that the whitened features F W have
    (nearly) the identity as second moment, and the smoothness matrix in those coordinates,
    W S W, projected onto the PSD cone (in float32 the rounding of S and of the product can leave
    small negative eigenvalues, which the optimiser would then exploit).

    Args:
        features: (E, K) F.
        smooth: (K, K) S.
        ridge: relative ridge δ.

    Returns:
        ((K, K) W, (K, K) W⁻¹, (E, K) F W, (K, K) W S W), in the features' dtype.
    """
    dtype = features.dtype
    f = features.detach().double()
    g = f.T @ f / f.shape[0]
    k = g.shape[0]
    g = g + ridge * g.trace() / k * torch.eye(k, dtype=g.dtype, device=g.device)
    lam, vec = torch.linalg.eigh(0.5 * (g + g.T))
    lam = lam.clamp_min(torch.finfo(g.dtype).tiny)
    white = (vec * lam.rsqrt()) @ vec.T
    white_inv = (vec * lam.sqrt()) @ vec.T
    s = white @ smooth.detach().double() @ white
    lam_s, vec_s = torch.linalg.eigh(0.5 * (s + s.T))
    s = (vec_s * lam_s.clamp_min(0.0)) @ vec_s.T
    sym = lambda m: (0.5 * (m + m.T)).to(dtype)  # noqa: E731
    return sym(white), sym(white_inv), (f @ white).to(dtype), sym(s)


def _argmin(values: torch.Tensor) -> int:
    """Index of the smallest value, NaN counted as +inf."""
    return int(torch.argmin(values.nan_to_num(nan=float("inf"))))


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
            warnings.filterwarnings("ignore", message=".*configure_optimizers` returned `None`.*")
            # Lightning 2.6 against torch 2.13's pytree (not ours to fix)
            warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\).*")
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
    trainer_kwargs = dict(trainer_kwargs or {})
    if trainer_kwargs.get("max_epochs") is not None and trainer_kwargs["max_epochs"] > 0:
        settings = dataclasses.replace(settings, max_iter=int(trainer_kwargs["max_epochs"]))
    module = ManifoldFitModule(problem, theta0, settings, **module_kwargs)
    data = EdgeDataModule.for_settings(problem, settings)
    kwargs = dict(max_epochs=settings.max_iter, accelerator="cpu", devices=1, logger=False,
                  enable_checkpointing=False, enable_progress_bar=False,
                  enable_model_summary=False, deterministic="warn")
    kwargs.update(trainer_kwargs)
    was_deterministic = torch.are_deterministic_algorithms_enabled()
    was_warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    try:
        with _quiet():
            trainer = L.Trainer(**kwargs)
            trainer.fit(module, datamodule=data)
    finally:
        torch.use_deterministic_algorithms(was_deterministic, warn_only=was_warn_only)
    theta = module.fitted_theta().to(theta0.device)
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
