"""Planned geodesics on the learnt manifold and their task-space images (after Fig. 10(c))."""
from __future__ import annotations

import torch
from matplotlib.figure import Figure

from .common import add_axes, as_numpy, label_axes, principal_axes, state_projection


def _surface_triangles(chart, points, max_ratio: float = 3.0):
    """Delaunay triangles over 2-D chart coordinates, without the long ones.

    Args:
        chart: (N, 2) numpy coordinates of the states on the manifold (task points, or the
            leading principal components) in which they are triangulated.
        points: (N, 3) numpy plotted coordinates; a triangle with an edge longer than max_ratio ×
            the median edge there is dropped (it bridges a concave part of the chart).

    Returns:
        (n, 3) vertex indices, or None when no triangulation exists (too few or collinear states).
    """
    import numpy as np
    from matplotlib.tri import Triangulation

    if chart.shape[0] < 4:
        return None
    try:
        triangles = Triangulation(chart[:, 0], chart[:, 1]).triangles
    except (ValueError, RuntimeError):
        return None
    if len(triangles) == 0:
        return None
    edges = np.stack([np.linalg.norm(points[triangles[:, i]] - points[triangles[:, (i + 1) % 3]],
                                     axis=1) for i in range(3)], 1)
    keep = edges.max(1) <= max_ratio * np.median(edges)
    return triangles[keep] if keep.any() else None


def _path_colours(b: int) -> list:
    from matplotlib import colormaps

    if b <= 10:
        return [colormaps["tab10"](i) for i in range(b)]
    return [colormaps["viridis"](i / max(b - 1, 1)) for i in range(b)]


def _draw_paths(ax, paths, colours, styles, ndim: int) -> None:
    """Paths (B, T, ndim) numpy as lines with start (o) and goal (*) markers."""
    extra = {"depthshade": False} if ndim == 3 else {}
    for p, colour, style in zip(paths, colours, styles):
        ax.plot(*p.T, color=colour, linewidth=1.6, linestyle=style)
        ax.scatter(*p[:1].T, s=28, color=colour, marker="o", edgecolors="k", linewidths=0.5,
                   zorder=5, **extra)
        ax.scatter(*p[-1:].T, s=90, color=colour, marker="*", edgecolors="k", linewidths=0.5,
                   zorder=5, **extra)


def geodesic_figure(model, result, task_paths: torch.Tensor | None = None, *,
                    anchors: torch.Tensor | None = None,
                    task_anchors: torch.Tensor | None = None, surface: bool = True,
                    show_initial: bool = False, labels: list[str] | None = None,
                    task_labels: list[str] | None = None, title: str | None = None) -> Figure:
    """Plot planned geodesics on the learnt manifold, and their task-space images (Fig. 10(c)).

    The left panel shows the paths in joint space (D = 3; a 2-D plot for D = 2) or in the first
    three principal components of the training states (D > 3), over the training states as light
    grey points and, for d = 2, a grey triangle mesh through them (triangulated over their task
    points when the task space is 2-D, else, for D = 3, over their two leading principal
    components). Solid
    lines are converged paths, dashed ones did not converge, dotted ones were flagged as
    extrapolation; a circle marks each start, a star each goal. The right panel (when
    ``task_paths`` is given) shows the same paths in task space (x, y for a 2-D task, a 3-D plot
    of the first three coordinates otherwise), over the training states' task points.

    Args:
        model: the :class:`TangentSpaceModel` the paths were planned on (D, d, anchors).
        result: a :class:`GeodesicResult` (its ``path``, ``converged``, ``extrapolation`` and
            ``initial`` are used), or a (B, T, D) tensor of paths.
        task_paths: optional (B, T, m) task points of the waypoints (e.g. ``skill.task``).
        anchors: (N, D) states drawn as the manifold's point cloud; default ``model.anchors``.
        task_anchors: optional (N, m) task points of ``anchors``, drawn in the task panel.
        surface: draw the triangle mesh when d = 2.
        show_initial: also draw the initial paths (thin grey, dashed).
        labels: joint-axis names for D <= 3 (default q1, q2, q3).
        task_labels: task-axis names (default x, y, z).
        title: figure title.

    Returns:
        The figure (one or two panels).
    """
    import numpy as np

    dim, d = model.dim, model.d
    paths, converged, extrapolation, initial, anchors = _check_inputs(
        model, result, task_paths, anchors, task_anchors, show_initial)
    b, t = paths.shape[:2]
    ndim = 2 if dim == 2 else 3
    project, names, _ = state_projection(anchors, labels)
    where = "joint space" if dim <= 3 else "first 3 principal components of the training states"
    cloud = as_numpy(project(anchors))                                     # (N, ndim)
    drawn = as_numpy(project(paths.reshape(b * t, dim))).reshape(b, t, ndim)

    conv = np.ones(b, bool) if converged is None else as_numpy(converged.float()) > 0.5
    extra = np.zeros(b, bool) if extrapolation is None else as_numpy(extrapolation.float()) > 0.5
    styles = ["--" if not c else (":" if e else "-") for c, e in zip(conv, extra)]
    colours = _path_colours(b)

    panels = 1 if task_paths is None else 2
    fig = Figure(figsize=(6.8 * panels, 6.0), dpi=110, layout="constrained")
    ax = add_axes(fig, ndim, 1, panels, 1)
    # the manifold: the training states and, for d = 2, a mesh through them
    if surface and d == 2 and ndim == 3:
        _draw_surface(ax, anchors, cloud, task_anchors)
    scatter_extra = {"depthshade": False} if ndim == 3 else {}
    ax.scatter(*cloud.T, s=4, c="0.55", alpha=0.6, **scatter_extra)
    if initial is not None:
        init = as_numpy(project(initial.detach().double().cpu().reshape(b * t, dim)))
        for p in init.reshape(b, t, ndim):
            ax.plot(*p.T, color="0.4", linewidth=0.7, linestyle="--")
    _draw_paths(ax, drawn, colours, styles, ndim)
    label_axes(ax, names, ndim)
    ax.set_title(f"{where}", fontsize=9)
    ax.legend(handles=_legend_handles(conv, extra, initial is not None), loc="upper left",
              fontsize=8)
    if task_paths is not None:
        _task_panel(fig, as_numpy(task_paths), task_anchors, task_labels, colours, styles)

    if title is None:
        title = (f"{b} geodesic{'s' if b != 1 else ''} on the learnt manifold "
                 f"(D={dim}, d={d}, K={model.num_kernels}), T={t}")
    fig.suptitle(title, fontsize=10)
    return fig


def _check_inputs(model, result, task_paths, anchors, task_anchors, show_initial: bool):
    """:func:`geodesic_figure`'s inputs checked: (B, T, D) paths and (N, D) anchors as float64
    on the CPU, with the result's converged, extrapolation and (if shown) initial paths."""
    dim = model.dim
    if isinstance(result, torch.Tensor):
        paths = result
        converged = extrapolation = initial = None
    else:
        paths = result.path
        converged, extrapolation = result.converged, result.extrapolation
        initial = result.initial if show_initial else None
    if not isinstance(paths, torch.Tensor) or paths.dim() != 3 or paths.shape[-1] != dim:
        shape = tuple(paths.shape) if isinstance(paths, torch.Tensor) else type(paths).__name__
        raise ValueError(f"result: expected a GeodesicResult or a (B, T, {dim}) tensor of paths, "
                         f"got {shape}")
    b, t = paths.shape[:2]
    if task_paths is not None and (not isinstance(task_paths, torch.Tensor)
                                   or task_paths.dim() != 3 or task_paths.shape[:2] != (b, t)):
        shape = (tuple(task_paths.shape) if isinstance(task_paths, torch.Tensor)
                 else type(task_paths).__name__)
        raise ValueError(f"task_paths: expected a ({b}, {t}, m) tensor, got {shape}")
    anchors = model.anchors if anchors is None else anchors
    if not isinstance(anchors, torch.Tensor) or anchors.dim() != 2 or anchors.shape[1] != dim:
        shape = (tuple(anchors.shape) if isinstance(anchors, torch.Tensor)
                 else type(anchors).__name__)
        raise ValueError(f"anchors: expected a (N, {dim}) tensor, got {shape}")
    if task_anchors is not None and (not isinstance(task_anchors, torch.Tensor)
                                     or task_anchors.dim() != 2
                                     or task_anchors.shape[0] != anchors.shape[0]):
        shape = (tuple(task_anchors.shape) if isinstance(task_anchors, torch.Tensor)
                 else type(task_anchors).__name__)
        raise ValueError(f"task_anchors: expected a ({anchors.shape[0]}, m) tensor, got {shape}")
    return (paths.detach().double().cpu(), converged, extrapolation, initial,
            anchors.detach().double().cpu())


def _draw_surface(ax, anchors: torch.Tensor, cloud, task_anchors) -> None:
    """A grey triangle mesh through the plotted anchors ``cloud`` (N, 3), triangulated over
    their task points when the task space is 2-D, else, for D = 3, over their two leading
    principal components (in D > 3 the principal plane need not be a chart of the manifold)."""
    chart = None
    if task_anchors is not None and task_anchors.shape[1] == 2:
        chart = as_numpy(task_anchors)
    elif anchors.shape[1] == 3:
        chart = as_numpy((anchors - anchors.mean(0)) @ principal_axes(anchors, 2)[1])
    if chart is None:
        return
    triangles = _surface_triangles(chart, cloud)
    if triangles is not None:
        ax.plot_trisurf(cloud[:, 0], cloud[:, 1], cloud[:, 2], triangles=triangles,
                        color="0.75", alpha=0.3, edgecolor="0.55", linewidth=0.25,
                        shade=False)


def _legend_handles(conv, extra, initial: bool) -> list:
    """The joint panel's legend: states, geodesic, and the line styles in use, start, goal."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="0.55", marker=".", linestyle="", label="training states"),
               Line2D([], [], color="k", linestyle="-", label="geodesic")]
    if (~conv).any():
        handles.append(Line2D([], [], color="k", linestyle="--", label="not converged"))
    if (conv & extra).any():
        handles.append(Line2D([], [], color="k", linestyle=":", label="extrapolation"))
    if initial:
        handles.append(Line2D([], [], color="0.4", linestyle="--", linewidth=0.7,
                              label="initial path"))
    handles += [Line2D([], [], color="w", marker="o", markeredgecolor="k", linestyle="",
                       label="start"),
                Line2D([], [], color="w", marker="*", markersize=11, markeredgecolor="k",
                       linestyle="", label="goal")]
    return handles


def _task_panel(fig, task, task_anchors, task_labels, colours, styles) -> None:
    """The right panel: the (B, T, m) numpy task paths (x, y for a 2-D task, the first three
    coordinates in 3-D otherwise, a scalar task against the waypoint index) over the anchors'
    task points."""
    import numpy as np

    b, t, m = task.shape
    tnames = list(task_labels) if task_labels is not None else ["x", "y", "z"][:max(m, 1)]
    tdim = 3 if m >= 3 else 2
    if m == 1:                      # a scalar task: its value along the waypoints
        task = np.concatenate([np.broadcast_to(np.arange(t, dtype=float)[None, :, None],
                                               (b, t, 1)), task], -1)
        tnames = ["waypoint", tnames[0]]
    task = task[..., :tdim]
    if tdim == 3:
        tax = fig.add_subplot(1, 2, 2, projection="3d")
    else:
        tax = fig.add_subplot(1, 2, 2)
    if task_anchors is not None and m > 1:
        ta = as_numpy(task_anchors)[:, :tdim]
        tax.scatter(*ta.T, s=4, c="0.55", alpha=0.6,
                    **({"depthshade": False} if tdim == 3 else {}))
    _draw_paths(tax, task, colours, styles, tdim)
    tax.set_xlabel(tnames[0])
    tax.set_ylabel(tnames[1])
    if tdim == 3:
        tax.set_zlabel(tnames[2])
        tax.view_init(elev=22, azim=-60)
    elif m > 1:
        tax.set_aspect("equal", adjustable="datalim")
    tax.set_title("task space", fontsize=9)

__all__ = ["geodesic_figure"]
