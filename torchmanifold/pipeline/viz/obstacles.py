"""Constrained geodesics around obstacles (after Fig. 11 of the paper)."""
from __future__ import annotations

import torch
from matplotlib.figure import Figure

from .common import as_numpy, state_projection


def _sphere_mesh(centre, radius: float, n: int = 16):
    """((n, n) x, y, z) of a sphere's surface for plot_wireframe/plot_surface."""
    import numpy as np

    u = np.linspace(0.0, 2.0 * np.pi, n)
    v = np.linspace(0.0, np.pi, n)
    x = centre[0] + radius * np.outer(np.cos(u), np.sin(v))
    y = centre[1] + radius * np.outer(np.sin(u), np.sin(v))
    z = centre[2] + radius * np.outer(np.ones_like(u), np.cos(v))
    return x, y, z


def _mark_ends(ax, pts, ndim: int, label: bool) -> None:
    """Start (green triangle) and goal (black star) of one (T, ndim) path."""
    ax.scatter(*pts[:1, :ndim].T, s=30, marker="^", color="tab:green", zorder=4,
               label="start" if label else None)
    ax.scatter(*pts[-1:, :ndim].T, s=50, marker="*", color="k", zorder=4,
               label="goal" if label else None)


def obstacle_figure(model, result, task_paths: torch.Tensor, task_unconstrained: torch.Tensor,
                    *, shapes=None, task_samples: torch.Tensor | None = None,
                    max_paths: int = 6, title: str | None = None) -> Figure:
    """Constrained geodesics around obstacles, after Fig. 11 of the paper.

    Left: joint space (D = 3; for D > 3 the training states' first three principal components)
    with the unconstrained geodesics in red, the constrained ones in blue and the state-space
    obstacle points (points mode) as small red circles, over the training states. Right: the
    same paths in task space — 3-D axes for a 3-D task, with every sphere drawn as a sphere
    (a wireframe surface) and boxes as their edges; x–y axes for a 2-D task, spheres as discs
    (their exact shape there). Per-query shapes are drawn for the paths shown only. Both panels
    mark every path's start (green triangle) and goal (black star).

    Args:
        model: the TangentSpaceModel; result: a GeodesicResult planned with ``obstacles``
            (``path``, ``unconstrained``, ``obstacle_points``, ``obstacle_mask``).
        task_paths, task_unconstrained: (B, T, m) task points of the constrained and the
            unconstrained paths, m = 2 or 3.
        shapes: the task-space Sphere/Box obstacles, or None.
        task_samples: optional (B, M, m) task samples the obstacle points were mapped from.
        max_paths: paths drawn at most (the first ones).
        title: figure title.

    Returns:
        The figure (two panels).
    """
    if getattr(result, "unconstrained", None) is None:
        raise ValueError("result: expected a GeodesicResult planned with obstacles")
    m = task_paths.shape[-1]
    if task_paths.dim() != 3 or m not in (2, 3) or task_unconstrained.shape != task_paths.shape:
        raise ValueError(f"task_paths, task_unconstrained: expected two (B, T, 2) or (B, T, 3) "
                         f"tensors of one shape, got {tuple(task_paths.shape)} and "
                         f"{tuple(task_unconstrained.shape)}")
    b = min(max_paths, result.path.shape[0])
    fig = Figure(figsize=(11, 5))
    _joint_panel(fig, model, result, b)
    tx = fig.add_subplot(1, 2, 2, projection="3d" if m == 3 else None)
    for i in range(b):
        tu = as_numpy(task_unconstrained[i].detach().double().cpu())
        tp = as_numpy(task_paths[i].detach().double().cpu())
        tx.plot(*tu.T, color="tab:red", linewidth=1.2)
        tx.plot(*tp.T, color="tab:blue", linewidth=1.4, marker=".", markersize=3)
        _mark_ends(tx, tp, m, i == 0)
        if task_samples is not None:
            ts = as_numpy(task_samples[i].detach().double().cpu())[::3]
            tx.scatter(*ts.T, s=3, color="tab:red", alpha=0.3)
    for s in shapes or []:
        _draw_shape(tx, s, b, m)
    if m == 3:
        lo = as_numpy(torch.cat([task_paths[:b], task_unconstrained[:b]], 1)
                      .detach().double().cpu().reshape(-1, 3))
        span = float((lo.max(0) - lo.min(0)).max()) / 2 or 1.0
        mid = (lo.max(0) + lo.min(0)) / 2
        for k in range(3):                                   # equal scales: spheres look round
            getattr(tx, f"set_{'xyz'[k]}lim")(mid[k] - span, mid[k] + span)
            getattr(tx, f"set_{'xyz'[k]}label")("xyz"[k])
    else:
        tx.set_aspect("equal")
        tx.set_xlabel("x")
        tx.set_ylabel("y")
    tx.set_title("task space", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def _joint_panel(fig, model, result, b: int) -> None:
    """The left panel: the first b unconstrained (red) and constrained (blue) paths and their
    state-space obstacle points over the training states, in joint space or principal
    components."""
    dim = model.dim
    anchors = model.anchors.detach().double().cpu()
    project, names, _ = state_projection(anchors, share="")
    ndim = min(dim, 3)
    ax = fig.add_subplot(1, 2, 1, projection="3d" if ndim == 3 else None)
    cloud = as_numpy(project(anchors))
    ax.scatter(*cloud.T, s=3, color="0.75")
    for i in range(b):
        for p, colour in ((result.unconstrained[i], "tab:red"), (result.path[i], "tab:blue")):
            pts = as_numpy(project(p.detach().double().cpu()))
            ax.plot(*pts.T, color=colour, linewidth=1.4)
        _mark_ends(ax, pts, ndim, i == 0)
        if result.obstacle_points is not None:
            o = result.obstacle_points[i][result.obstacle_mask[i]].detach().double().cpu()
            o = as_numpy(project(o))[::2]
            ax.scatter(*o.T, s=7, facecolors="none", edgecolors="tab:red", linewidths=0.5)
    for k, name in enumerate(names[:ndim]):
        getattr(ax, f"set_{'xyz'[k]}label")(name)
    ax.set_title("joint space: unconstrained (red), constrained (blue)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")


def _draw_shape(tx, shape, b: int, m: int) -> None:
    """A task-space Sphere or Box (each of its first b rows when it is per query) on the
    m-D task axes: a wireframe sphere or the box's edges in 3-D, a disc or a rectangle in 2-D."""
    import itertools

    from matplotlib.patches import Circle, Rectangle

    from ...planning.obstacles import Sphere

    c, extent = shape.tensors(torch.float64, "cpu")
    rows = max(c.shape[0], extent.shape[0])
    for i in range(min(rows, b) if rows > 1 else 1):
        ci = as_numpy(c[min(i, c.shape[0] - 1)])
        ei = as_numpy(extent[min(i, extent.shape[0] - 1)])
        if isinstance(shape, Sphere) and m == 3:
            tx.plot_wireframe(*_sphere_mesh(ci, float(ei)), color="k", linewidth=0.3,
                              alpha=0.6)
        elif isinstance(shape, Sphere):
            tx.add_patch(Circle((float(ci[0]), float(ci[1])), float(ei), fill=False,
                                color="k", linewidth=1.0))
        elif m == 3:
            corners = [ci + ei * sign for sign in itertools.product((-1, 1), repeat=3)]
            for p_, q_ in itertools.combinations(corners, 2):
                if int(((p_ != q_)).sum()) == 1:                # an edge: one coordinate
                    tx.plot(*zip(p_, q_), color="k", linewidth=0.8)
        else:
            tx.add_patch(Rectangle((float(ci[0] - ei[0]), float(ci[1] - ei[1])),
                                   2 * float(ei[0]), 2 * float(ei[1]), fill=False,
                                   color="k", linewidth=1.0))

__all__ = ["obstacle_figure"]
