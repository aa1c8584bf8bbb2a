"""3-D stick figures of the NAO skeleton (Figs. 17(b), 26) and swing-foot paths (Figs. 19, 22).

Every figure is drawn in the stance sole's frame, the world of a standing robot (z up).
"""
from __future__ import annotations

import torch

from ..robots.nao import in_frame, sole_polygon, stance_com

__all__ = ["SKELETON", "draw_skeleton", "skeleton_figure", "swing_paths_figure"]

#: polylines of link origins drawn as the skeleton (legs, pelvis, spine, shoulders, arms, head)
SKELETON = (
    ("l_sole", "l_ankle", "LTibia", "LHip"),
    ("r_sole", "r_ankle", "RTibia", "RHip"),
    ("LHip", "RHip"),
    ("LShoulder", "RShoulder"),
    ("LShoulder", "LElbow", "l_wrist"),
    ("RShoulder", "RElbow", "r_wrist"),
    ("Neck", "Head"),
)
_SPINE = ("LHip", "RHip", "LShoulder", "RShoulder")


def _links() -> list[str]:
    names = []
    for chain in SKELETON:
        names += [n for n in chain if n not in names]
    return names


def draw_skeleton(ax, robot, q: torch.Tensor, stance: str = "l_sole", color="k",
                  alpha: float = 1.0, com: bool = True, feet: bool = True) -> None:
    """Draw one pose on a 3-D matplotlib axis.

    Args:
        ax: an Axes3D; robot: the NAO Robot; q: (J,) or (1, J) a configuration.
        stance: the sole whose frame is the world; color, alpha: line style.
        com: mark the centre of mass and its ground projection; feet: outline both support
            polygons.
    """
    q = torch.as_tensor(q, dtype=torch.float64).reshape(1, -1)
    with torch.no_grad():
        names = _links()
        frames = in_frame(robot, q, names, stance)
        p = {n: frames[n][0, :3, 3].numpy() for n in names}
        for chain in SKELETON:
            pts = [p[n] for n in chain]
            ax.plot(*zip(*pts), color=color, alpha=alpha, lw=2)
        hip = 0.5 * (p["LHip"] + p["RHip"])
        neck = 0.5 * (p["LShoulder"] + p["RShoulder"])
        ax.plot(*zip(hip, neck), color=color, alpha=alpha, lw=2)
        ax.plot(*zip(neck, p["Neck"]), color=color, alpha=alpha, lw=2)
        if feet:
            for sole in ("l_sole", "r_sole"):
                t = in_frame(robot, q, [sole], stance)[sole][0]
                poly = sole_polygon(robot, sole)
                pts = torch.cat([poly, torch.zeros(len(poly), 1, dtype=poly.dtype),
                                 torch.ones(len(poly), 1, dtype=poly.dtype)], 1)
                world = (t @ pts.T).T[:, :3].numpy()
                world = list(world) + [world[0]]
                ax.plot(*zip(*world), color=color, alpha=0.6 * alpha, lw=1)
        if com:
            c = stance_com(robot, q, stance)[0].numpy()
            ax.scatter(*c, color="tab:red", alpha=alpha, s=12)
            ax.plot([c[0], c[0]], [c[1], c[1]], [c[2], 0.0], color="tab:red", alpha=0.5 * alpha,
                    lw=0.8, ls=":")


def skeleton_figure(robot, poses, stance: str = "l_sole", labels=None, colors=None,
                    title: str | None = None, columns: int | None = None):
    """One 3-D panel per pose group: e.g. random poses (grey) and their projections (black).

    Args:
        robot: the NAO Robot; poses: a list of (P, J) tensors, one per panel, whose P poses are
            drawn over each other (a random pose and its projection, or a motion's waypoints).
        labels: panel titles; colors: per panel a list of P colours (default grey to black).

    Returns:
        The matplotlib figure.
    """
    import matplotlib.pyplot as plt

    n = len(poses)
    cols = columns or min(n, 5)
    rows = -(-n // cols)
    fig = plt.figure(figsize=(3.2 * cols, 3.4 * rows))
    for i, group in enumerate(poses):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        group = torch.as_tensor(group).reshape(-1, robot.dof)
        p = len(group)
        cs = (colors[i] if colors else
              [str(0.75 * (1 - k / max(p - 1, 1))) for k in range(p)])
        for k in range(p):
            draw_skeleton(ax, robot, group[k], stance, color=cs[k],
                          alpha=1.0 if k == p - 1 else 0.7, com=k == p - 1)
        with torch.no_grad():      # a 0.35 m wide box about the poses' feet and hips
            f = in_frame(robot, group, ["LHip", "RHip", "l_sole", "r_sole"], stance)
            mid = torch.stack([v[:, :2, 3] for v in f.values()]).reshape(-1, 2).mean(0).numpy()
        ax.set_xlim(mid[0] - 0.175, mid[0] + 0.175)
        ax.set_ylim(mid[1] - 0.175, mid[1] + 0.175)
        ax.set_zlim(0.0, 0.45)
        ax.set_box_aspect((0.35, 0.35, 0.45))
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
        if labels:
            ax.set_title(labels[i], fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def swing_paths_figure(paths, constrained=None, balls=None, title: str | None = None):
    """Swing foot paths in task space, top view (x–y) and side view (x–z) (Figs. 19, 22).

    Args:
        paths: (S, T, 3) unconstrained swing foot paths (stance sole frame, m).
        constrained: optional (S, T, 3) paths bent around the balls.
        balls: optional ((S, 3) centres, radius: a number or (S,)) of the balls the
            constrained paths clear.

    Returns:
        The matplotlib figure.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    paths = torch.as_tensor(paths).detach().numpy() * 100
    fig, (top, side) = plt.subplots(1, 2, figsize=(10, 4))
    style = dict(color="tab:red", ls="--", lw=1) if constrained is not None else dict(lw=1)
    for p in paths:
        top.plot(p[:, 0], p[:, 1], **style)
        side.plot(p[:, 0], p[:, 2], **style)
    if constrained is not None:
        for p in torch.as_tensor(constrained).detach().numpy() * 100:
            top.plot(p[:, 0], p[:, 1], color="tab:blue", lw=1.2)
            side.plot(p[:, 0], p[:, 2], color="tab:blue", lw=1.2)
    if balls is not None:
        centres, radius = balls
        centres = torch.as_tensor(centres)
        radii = torch.as_tensor(radius, dtype=centres.dtype).expand(len(centres)).numpy() * 100
        for c, r in zip(centres.numpy() * 100, radii):
            top.add_patch(Circle((c[0], c[1]), r, color="tab:red", alpha=0.25))
            side.add_patch(Circle((c[0], c[2]), r, color="tab:red", alpha=0.25))
    top.plot([0], [0], "o", color="tab:red")
    top.set(xlabel="x (cm)", ylabel="y (cm)", title="swing foot, top view", aspect="equal")
    side.set(xlabel="x (cm)", ylabel="z (cm)", title="side view", aspect="equal")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
