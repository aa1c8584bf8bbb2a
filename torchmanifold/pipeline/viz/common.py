"""What the figures share: the plotted coordinates of states, axis labels, numpy views, and
drawing a figure once for its PNG file and its TensorBoard image (:func:`render`, :func:`png`).

States of D <= 3 dims are drawn in joint space; for D > 3 in the first three principal
components of a reference set (the training states).
"""
from __future__ import annotations

import torch


def label_axes(ax, names, ndim: int) -> None:
    """Axis names; the 3-D view angle, or equal scales in 2-D."""
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    if ndim == 3:
        ax.set_zlabel(names[2])
        ax.view_init(elev=22, azim=-60)
    else:
        ax.set_aspect("equal", adjustable="datalim")


def principal_axes(states: torch.Tensor, k: int):
    """(D,) mean, (D, k) leading principal directions and (k,) shares of variance."""
    mean = states.mean(0)
    _, s, vh = torch.linalg.svd(states - mean, full_matrices=False)
    var = s.pow(2)
    return mean, vh[:k].T, var[:k] / var.sum().clamp_min(torch.finfo(var.dtype).tiny)


def state_projection(reference: torch.Tensor, labels=None, share: str = " var."):
    """The plotted coordinates of states of ``reference``'s D dims.

    Args:
        reference: (N, D) states whose principal components are the axes when D > 3.
        labels: axis names for D <= 3 (default q1, q2, q3).
        share: the text after each component's share of variance in its axis name.

    Returns:
        ``(project, names, axes)``: ``project`` maps (..., D) states to (..., min(D, 3))
        plotted coordinates, ``names`` the axis names, ``axes`` None for D <= 3, else the
        (D, 3) principal directions.
    """
    dim = reference.shape[1]
    if dim <= 3:
        names = list(labels) if labels is not None else [f"q{i + 1}" for i in range(dim)]
        return (lambda x: x), names, None
    mean, axes, shares = principal_axes(reference, 3)
    names = [f"PC{i + 1} ({100 * float(s):.0f} %{share})" for i, s in enumerate(shares)]
    return (lambda x: (x - mean) @ axes), names, axes


def add_axes(fig, ndim: int, *grid):
    """A subplot of ``fig`` at ``grid`` (e.g. 1, 2, 1), 3-D when ndim is 3."""
    if ndim == 3:
        from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)

        return fig.add_subplot(*grid, projection="3d")
    return fig.add_subplot(*grid)


def as_numpy(x: torch.Tensor):
    """x detached, on the CPU, as a float64 numpy array."""
    return x.detach().cpu().double().numpy()


__all__ = ["label_axes", "principal_axes", "state_projection", "add_axes", "as_numpy"]


def render(fig):
    """The figure drawn once with Agg at its own dpi, as savefig draws a PNG.

    Returns:
        (H, W, 4) uint8 numpy RGBA pixels (for :func:`png` and for TensorBoard's ``add_image``).
    """
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.array(canvas.buffer_rgba())


def png(pixels, fh) -> None:
    """Write (H, W, 4) uint8 RGBA pixels (:func:`render`) to the binary file ``fh`` as PNG."""
    from PIL import Image

    Image.fromarray(pixels, mode="RGBA").save(fh, format="png")
