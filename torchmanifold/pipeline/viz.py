"""Figures of a learnt manifold: its tangent field (after Fig. 8(d) of the paper) and geodesic
paths planned on it (after Fig. 10(c)).

The figure is a :class:`matplotlib.figure.Figure` built without pyplot, so it needs no display and
does not touch the caller's backend; ``fig.savefig("x.png")`` renders it with Agg.

- D = 3 (the planar arm): a 3-D scatter of the states in joint space with the d orthonormal
  tangent vectors of H_θ drawn at each (blue, green, ...).
- D > 3 (KUKA, NAO): the same in the first three principal components of the states. The arrows
  are the orthonormal tangent vectors projected onto those components, so an arrow is short where
  that tangent direction leaves the plotted 3-D subspace. The axis labels give the share of the
  states' variance each component holds.
- D = 2: a 2-D quiver plot.

:func:`geodesic_figure` draws planned paths in the same coordinates (joint space for D <= 3, the
training states' first three principal components for D > 3) over the training states, with the
paths' task-space images in a second panel.
"""
from __future__ import annotations

import torch
from matplotlib.figure import Figure

COLOURS = ("tab:blue", "tab:green", "tab:orange", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:olive")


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
    if dim <= 3:
        project = lambda x: x  # noqa: E731
        vectors = basis
        names = list(labels) if labels is not None else [f"q{i + 1}" for i in range(dim)]
    else:
        mean, axes, share = _principal_axes(states, 3)
        project = lambda x: (x - mean) @ axes  # noqa: E731
        vectors = torch.einsum("dk,nda->nka", axes, basis)         # (N, 3, d) projected tangents
        names = [f"PC{i + 1} ({100 * float(s):.0f} % var.)" for i, s in enumerate(share)]
    points = project(states)                                        # (N, ndim)

    if points.shape[0] > max_points:
        keep = torch.randperm(points.shape[0], generator=torch.Generator().manual_seed(seed))
        keep = keep[:max_points].sort().values
        points, vectors = points[keep], vectors[keep]
    if length is None:
        span = (points.amax(0) - points.amin(0)).norm()
        length = 0.06 * float(span) if float(span) > 0 else 1.0

    fig = Figure(figsize=(7.5, 6.5), dpi=110, layout="constrained")
    if ndim == 3:
        from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)

        ax = fig.add_subplot(projection="3d")
    else:
        ax = fig.add_subplot()
    extra = {"depthshade": False} if ndim == 3 else {}
    p = points.cpu().double().numpy()
    if context is not None:
        c = project(context.detach().to(param)).cpu().double().numpy()
        ax.scatter(*c.T, s=3, c="0.7", alpha=0.5, label="other states", **extra)
    ax.scatter(*p.T, s=8, c="k", label="states", **extra)
    v = (vectors * length).cpu().double().numpy()                    # (N, ndim, d)
    for a in range(d):
        colour = COLOURS[a % len(COLOURS)]
        if ndim == 3:
            ax.quiver(p[:, 0], p[:, 1], p[:, 2], v[:, 0, a], v[:, 1, a], v[:, 2, a],
                      color=colour, linewidth=0.9, arrow_length_ratio=0.25,
                      label=f"tangent {a + 1}")
        else:
            ax.quiver(p[:, 0], p[:, 1], v[:, 0, a], v[:, 1, a], color=colour, angles="xy",
                      scale_units="xy", scale=1.0, width=0.003, label=f"tangent {a + 1}")
    _label_axes(ax, names, ndim)
    ax.legend(loc="upper left", fontsize=8)
    if title is None:
        where = "joint space" if dim <= 3 else "first 3 principal components"
        title = f"learnt tangent field (D={dim}, d={d}, K={model.num_kernels}), {where}"
    fig.suptitle(title, fontsize=10)
    return fig


def _as_numpy(x: torch.Tensor):
    return x.detach().cpu().double().numpy()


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
    from matplotlib.lines import Line2D

    dim, d = model.dim, model.d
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
    anchors = anchors.detach().double().cpu()
    paths = paths.detach().double().cpu()

    ndim = 2 if dim == 2 else 3
    if dim <= 3:
        project = lambda x: x  # noqa: E731
        names = list(labels) if labels is not None else [f"q{i + 1}" for i in range(dim)]
        where = "joint space"
    else:
        mean, axes, share = _principal_axes(anchors, 3)
        project = lambda x: (x - mean) @ axes  # noqa: E731
        names = [f"PC{i + 1} ({100 * float(s):.0f} % var.)" for i, s in enumerate(share)]
        where = "first 3 principal components of the training states"
    cloud = _as_numpy(project(anchors))                                    # (N, ndim)
    drawn = _as_numpy(project(paths.reshape(b * t, dim))).reshape(b, t, ndim)

    conv = np.ones(b, bool) if converged is None else _as_numpy(converged.float()) > 0.5
    extra = np.zeros(b, bool) if extrapolation is None else _as_numpy(extrapolation.float()) > 0.5
    styles = ["--" if not c else (":" if e else "-") for c, e in zip(conv, extra)]
    colours = _path_colours(b)

    panels = 1 if task_paths is None else 2
    fig = Figure(figsize=(6.8 * panels, 6.0), dpi=110, layout="constrained")
    if ndim == 3:
        from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)

        ax = fig.add_subplot(1, panels, 1, projection="3d")
    else:
        ax = fig.add_subplot(1, panels, 1)

    # the manifold: the training states and, for d = 2, a mesh through them
    chart = None
    if surface and d == 2 and ndim == 3:
        if task_anchors is not None and task_anchors.shape[1] == 2:
            chart = _as_numpy(task_anchors)
        elif dim == 3:         # in D > 3 the principal plane need not be a chart of the manifold
            chart = _as_numpy((anchors - anchors.mean(0)) @ _principal_axes(anchors, 2)[1])
    if chart is not None:
        triangles = _surface_triangles(chart, cloud)
        if triangles is not None:
            ax.plot_trisurf(cloud[:, 0], cloud[:, 1], cloud[:, 2], triangles=triangles,
                            color="0.75", alpha=0.3, edgecolor="0.55", linewidth=0.25,
                            shade=False)
    scatter_extra = {"depthshade": False} if ndim == 3 else {}
    ax.scatter(*cloud.T, s=4, c="0.55", alpha=0.6, **scatter_extra)
    if initial is not None:
        init = _as_numpy(project(initial.detach().double().cpu().reshape(b * t, dim)))
        for p in init.reshape(b, t, ndim):
            ax.plot(*p.T, color="0.4", linewidth=0.7, linestyle="--")
    _draw_paths(ax, drawn, colours, styles, ndim)
    _label_axes(ax, names, ndim)
    ax.set_title(f"{where}", fontsize=9)

    handles = [Line2D([], [], color="0.55", marker=".", linestyle="", label="training states"),
               Line2D([], [], color="k", linestyle="-", label="geodesic")]
    if (~conv).any():
        handles.append(Line2D([], [], color="k", linestyle="--", label="not converged"))
    if (conv & extra).any():
        handles.append(Line2D([], [], color="k", linestyle=":", label="extrapolation"))
    if initial is not None:
        handles.append(Line2D([], [], color="0.4", linestyle="--", linewidth=0.7,
                              label="initial path"))
    handles += [Line2D([], [], color="w", marker="o", markeredgecolor="k", linestyle="",
                       label="start"),
                Line2D([], [], color="w", marker="*", markersize=11, markeredgecolor="k",
                       linestyle="", label="goal")]
    ax.legend(handles=handles, loc="upper left", fontsize=8)

    # task space
    if task_paths is not None:
        task = _as_numpy(task_paths)                                       # (B, T, m)
        m = task.shape[-1]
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
            ta = _as_numpy(task_anchors)[:, :tdim]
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

    if title is None:
        title = (f"{b} geodesic{'s' if b != 1 else ''} on the learnt manifold "
                 f"(D={dim}, d={d}, K={model.num_kernels}), T={t}")
    fig.suptitle(title, fontsize=10)
    return fig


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
    import itertools

    from matplotlib.patches import Circle, Rectangle

    from ..planning.obstacles import Sphere

    if getattr(result, "unconstrained", None) is None:
        raise ValueError("result: expected a GeodesicResult planned with obstacles")
    m = task_paths.shape[-1]
    if task_paths.dim() != 3 or m not in (2, 3) or task_unconstrained.shape != task_paths.shape:
        raise ValueError(f"task_paths, task_unconstrained: expected two (B, T, 2) or (B, T, 3) "
                         f"tensors of one shape, got {tuple(task_paths.shape)} and "
                         f"{tuple(task_unconstrained.shape)}")
    dim = model.dim
    b = min(max_paths, result.path.shape[0])
    anchors = model.anchors.detach().double().cpu()
    if dim <= 3:
        project = lambda x: x  # noqa: E731
        names = [f"q{i + 1}" for i in range(dim)]
    else:
        mean, axes, share = _principal_axes(anchors, 3)
        project = lambda x: (x - mean) @ axes  # noqa: E731
        names = [f"PC{i + 1} ({100 * float(s):.0f} %)" for i, s in enumerate(share)]
    ndim = min(dim, 3)
    fig = Figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d" if ndim == 3 else None)
    cloud = _as_numpy(project(anchors))
    ax.scatter(*cloud.T, s=3, color="0.75")
    for i in range(b):
        for p, colour in ((result.unconstrained[i], "tab:red"), (result.path[i], "tab:blue")):
            pts = _as_numpy(project(p.detach().double().cpu()))
            ax.plot(*pts.T, color=colour, linewidth=1.4)
        _mark_ends(ax, pts, ndim, i == 0)
        if result.obstacle_points is not None:
            o = result.obstacle_points[i][result.obstacle_mask[i]].detach().double().cpu()
            o = _as_numpy(project(o))[::2]
            ax.scatter(*o.T, s=7, facecolors="none", edgecolors="tab:red", linewidths=0.5)
    for k, name in enumerate(names[:ndim]):
        getattr(ax, f"set_{'xyz'[k]}label")(name)
    ax.set_title("joint space: unconstrained (red), constrained (blue)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    tx = fig.add_subplot(1, 2, 2, projection="3d" if m == 3 else None)
    for i in range(b):
        tu = _as_numpy(task_unconstrained[i].detach().double().cpu())
        tp = _as_numpy(task_paths[i].detach().double().cpu())
        tx.plot(*tu.T, color="tab:red", linewidth=1.2)
        tx.plot(*tp.T, color="tab:blue", linewidth=1.4, marker=".", markersize=3)
        _mark_ends(tx, tp, m, i == 0)
        if task_samples is not None:
            ts = _as_numpy(task_samples[i].detach().double().cpu())[::3]
            tx.scatter(*ts.T, s=3, color="tab:red", alpha=0.3)
    for s in shapes or []:
        c, extent = s.tensors(torch.float64, "cpu")
        rows = max(c.shape[0], extent.shape[0])
        for i in range(min(rows, b) if rows > 1 else 1):
            ci = _as_numpy(c[min(i, c.shape[0] - 1)])
            ei = _as_numpy(extent[min(i, extent.shape[0] - 1)])
            if isinstance(s, Sphere) and m == 3:
                tx.plot_wireframe(*_sphere_mesh(ci, float(ei)), color="k", linewidth=0.3,
                                  alpha=0.6)
            elif isinstance(s, Sphere):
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
    if m == 3:
        lo = _as_numpy(torch.cat([task_paths[:b], task_unconstrained[:b]], 1)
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
