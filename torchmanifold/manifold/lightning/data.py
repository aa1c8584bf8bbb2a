"""The edges as a LightningDataModule: minibatches of edge indices."""
from __future__ import annotations

import lightning as L
import torch
from torch.utils.data import DataLoader, TensorDataset

from ..objective import TangentProblem
from ..problem import FitSettings
from ..solvers import autograd as ag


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

    Raises:
        ValueError: ``num_edges`` or ``batch_size`` not a positive integer.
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


__all__ = ["EdgeDataModule"]
