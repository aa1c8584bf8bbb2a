"""The preconditioned parametrisation Θ = Φ C of a model's ``theta``."""
from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils import parametrize

from ..model import TangentSpaceModel
from ..solvers import autograd as ag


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


__all__ = ["Preconditioned", "set_theta"]
