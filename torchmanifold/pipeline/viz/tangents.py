"""The learnt tangent field at a set of states (after Fig. 8(d) of the paper)."""
from __future__ import annotations

import torch
from matplotlib.figure import Figure

from .common import add_axes, label_axes, state_projection

COLOURS = ("tab:blue", "tab:green", "tab:orange", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:olive")


def tangent_figure(model, states: torch.Tensor, *, context: torch.Tensor | None = None,
                   max_points: int = 400, length: float | None = None,
                   labels: list[str] | None = None, title: str | None = None,
                   seed: int = 0) -> Figure:
    """Plot the learnt tangent basis at a set of states.

    Args:
        model: a fitted :class:`TangentSpaceModel` (D state dims, d tangent dims).
        states: (N, D) states where the basis is drawn (for example the training states).
        context: optional (N', D) extra states drawn as light grey dots (e.g. held-out states,
            like the grey points of Fig. 8(c)).
        max_points: draw arrows at most at this many states (a seeded random subset).
        length: arrow length in plot units; default 6 % of the plotted points' bounding-box
            diagonal.
        labels: axis names for D <= 3 (default q1, q2, q3).
        title: figure title.
        seed: seed of the subset when N > max_points.

    Returns:
        The figure (3-D axes for D >= 3, 2-D for D = 2).
    """
    if not isinstance(states, torch.Tensor) or states.dim() != 2 or states.shape[1] != model.dim:
        shape = tuple(states.shape) if isinstance(states, torch.Tensor) else type(states).__name__
        raise ValueError(f"states: expected a (N, {model.dim}) tensor, got {shape}")
    if not isinstance(max_points, int) or max_points < 1:
        raise ValueError(f"max_points: expected a positive integer, got {max_points!r}")
    param = next(model.parameters())
    states = states.detach().to(param)
    dim, d = model.dim, model.d
    with torch.no_grad():
        basis = model.orthonormal_basis(states)                    # (N, D, d)

    ndim = 2 if dim == 2 else 3
    project, names, axes = state_projection(states, labels)
    # (N, ndim, d) tangents, projected onto the principal components for D > 3
    vectors = basis if axes is None else torch.einsum("dk,nda->nka", axes, basis)
    points = project(states)                                        # (N, ndim)

    if points.shape[0] > max_points:
        keep = torch.randperm(points.shape[0], generator=torch.Generator().manual_seed(seed))
        keep = keep[:max_points].sort().values
        points, vectors = points[keep], vectors[keep]
    if length is None:
        span = (points.amax(0) - points.amin(0)).norm()
        length = 0.06 * float(span) if float(span) > 0 else 1.0

    fig = Figure(figsize=(7.5, 6.5), dpi=110, layout="constrained")
    ax = add_axes(fig, ndim)
    extra = {"depthshade": False} if ndim == 3 else {}
    p = points.cpu().double().numpy()
    if context is not None:
        c = project(context.detach().to(param)).cpu().double().numpy()
        ax.scatter(*c.T, s=3, c="0.7", alpha=0.5, label="other states", **extra)
    ax.scatter(*p.T, s=8, c="k", label="states", **extra)
    _draw_tangents(ax, p, (vectors * length).cpu().double().numpy(), ndim)
    label_axes(ax, names, ndim)
    ax.legend(loc="upper left", fontsize=8)
    if title is None:
        where = "joint space" if dim <= 3 else "first 3 principal components"
        title = f"learnt tangent field (D={dim}, d={d}, K={model.num_kernels}), {where}"
    fig.suptitle(title, fontsize=10)
    return fig


def _draw_tangents(ax, p, v, ndim: int) -> None:
    """One arrow set per tangent direction: v (N, ndim, d) numpy at the points p (N, ndim)."""
    for a in range(v.shape[2]):
        colour = COLOURS[a % len(COLOURS)]
        if ndim == 3:
            ax.quiver(p[:, 0], p[:, 1], p[:, 2], v[:, 0, a], v[:, 1, a], v[:, 2, a],
                      color=colour, linewidth=0.9, arrow_length_ratio=0.25,
                      label=f"tangent {a + 1}")
        else:
            ax.quiver(p[:, 0], p[:, 1], v[:, 0, a], v[:, 1, a], color=colour, angles="xy",
                      scale_units="xy", scale=1.0, width=0.003, label=f"tangent {a + 1}")


__all__ = ["tangent_figure"]
