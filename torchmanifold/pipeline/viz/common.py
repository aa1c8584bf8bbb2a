"""What the figures share: principal axes of the states, axis labels, numpy views."""
from __future__ import annotations

import torch


def _label_axes(ax, names, ndim: int) -> None:
    """Axis names; the 3-D view angle, or equal scales in 2-D."""
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    if ndim == 3:
        ax.set_zlabel(names[2])
        ax.view_init(elev=22, azim=-60)
    else:
        ax.set_aspect("equal", adjustable="datalim")


def _principal_axes(states: torch.Tensor, k: int):
    """(D,) mean, (D, k) leading principal directions and (k,) shares of variance."""
    mean = states.mean(0)
    _, s, vh = torch.linalg.svd(states - mean, full_matrices=False)
    var = s.pow(2)
    return mean, vh[:k].T, var[:k] / var.sum().clamp_min(torch.finfo(var.dtype).tiny)


def _as_numpy(x: torch.Tensor):
    return x.detach().cpu().double().numpy()
