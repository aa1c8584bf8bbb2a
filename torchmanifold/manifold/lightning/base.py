"""What both fitting LightningModules share: the problem as buffers and the epoch record."""
from __future__ import annotations

import lightning as L
import torch

from ..objective import TangentProblem
from ..solvers import autograd as ag


class EdgeProblemModule(L.LightningModule):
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

__all__ = ["EdgeProblemModule"]
