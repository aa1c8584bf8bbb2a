"""Make the documentation's figures (docs/assets/*.png) with the public API and matplotlib.

    python docs/figures.py            # from the repository root; writes docs/assets/*.png

Everything runs on the planar 3-link arm's minimum-norm skill (§V-A of the paper), whose
training data ship in data/shipped/ (no oracle run is needed), on the CPU, seeded: a re-run
draws the same figures. Only names exported by ``torchmanifold`` are used, as a user would.
"""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

import torchmanifold as tm  # noqa: E402

ASSETS = Path(__file__).resolve().parent / "assets"
LINKS = ["base", "link1", "link2", "link3", "tip"]
GREY, BLUE, RED, GREEN = "0.75", "tab:blue", "tab:red", "tab:green"


# ---------------------------------------------------------------------------- helpers
def arm_points(robot, q: torch.Tensor) -> torch.Tensor:
    """(B, J) joint states -> (B, 5, 2) planar positions of the arm's joints and tip."""
    frames = robot.link_frames(q, LINKS)
    return torch.stack([frames[n][:, :2, 3] for n in LINKS], dim=1)


def joint_axes(fig, pos, title):
    ax = fig.add_subplot(pos, projection="3d")
    ax.set_xlabel("q1 (rad)")
    ax.set_ylabel("q2 (rad)")
    ax.set_zlabel("q3 (rad)")
    ax.set_title(title, fontsize=10)
    return ax


def task_axes(fig, pos, title):
    ax = fig.add_subplot(pos)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10)
    return ax


def scatter_states(ax, q, **kw):
    q = q.detach()
    ax.scatter(q[:, 0], q[:, 1], q[:, 2], s=kw.pop("s", 4), c=kw.pop("c", GREY), **kw)


def line3(ax, path, **kw):
    path = path.detach()
    ax.plot(path[:, 0], path[:, 1], path[:, 2], **kw)


def save(fig, name: str) -> Path:
    ASSETS.mkdir(parents=True, exist_ok=True)
    out = ASSETS / name
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    print("wrote", out.relative_to(ASSETS.parents[1]))
    return out


# ---------------------------------------------------------------------------- set-up
def setup():
    torch.manual_seed(0)
    skill = tm.load_skill("arm3_min_norm")
    data = skill.dataset(n=100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    return skill, data, model


def queries(data, n: int):
    """n start/goal pairs of training states far apart in task space (deterministic)."""
    x = data.x
    order = torch.argsort(x[:, 0] + 0.5 * x[:, 1])
    return data.q[order[:n]], data.q[order.flip(0)[:n]]


# ---------------------------------------------------------------------------- figures
def hero(skill, data, model):
    """README: planned motions on the learnt manifold, in joint space and as the arm moves."""
    start, goal = queries(data, 4)
    res = tm.geodesic(model, start, goal, num_points=20)
    fig = plt.figure(figsize=(10, 4.2))
    ax = joint_axes(fig, 121, "geodesics on the learnt skill manifold (joint space)")
    scatter_states(ax, data.q, label="oracle's optimal states")
    for b in range(len(start)):
        line3(ax, res.path[b], color=f"C{b}", lw=2)
    ax.legend(loc="upper left", fontsize=8)
    ax2 = task_axes(fig, 122, "the arm following one plan (task space)")
    pts = arm_points(skill.robot, res.path[0])
    for t in range(0, len(pts), 3):
        ax2.plot(pts[t, :, 0], pts[t, :, 1], "-o", color=plt.cm.viridis(t / len(pts)), ms=3,
                 lw=1.5)
    tips = skill.robot.position(res.path[0])
    ax2.plot(tips[:, 0], tips[:, 1], color="C0", lw=2, label="tip path")
    ax2.scatter(data.x[:, 0], data.x[:, 1], s=4, c=GREY, label="training targets")
    ax2.legend(loc="lower left", fontsize=8)
    save(fig, "hero.png")


def skill_and_oracle(skill, data):
    """Concepts: the skill's targets and the oracle's optimal states (the solution manifold)."""
    fig = plt.figure(figsize=(10, 4))
    ax = task_axes(fig, 121, "skill: targets x and optimal arm poses q*(x)")
    pool = skill.pool
    ax.scatter(pool[:, 0], pool[:, 1], s=2, c=GREY, label="target grid (21 × 31)")
    ax.scatter(data.x[:, 0], data.x[:, 1], s=8, c=BLUE, label="100 training targets")
    pts = arm_points(skill.robot, data.q[::12])
    for p in pts:
        ax.plot(p[:, 0], p[:, 1], "-", color="0.4", lw=1)
    ax.legend(loc="lower left", fontsize=8)
    ax2 = joint_axes(fig, 122, "oracle: argmin J(q) s.t. f(q) = x, in joint space")
    scatter_states(ax2, data.q, c=data.x[:, 0], cmap="viridis", s=10)
    save(fig, "skill_oracle.png")


def tangent_field(data, model):
    """Concepts: the learnt tangent basis H_θ(q) at the training states."""
    q = data.q[::2]
    basis = model.orthonormal_basis(q).detach()          # (B, D, d)
    fig = plt.figure(figsize=(5.5, 4.5))
    ax = joint_axes(fig, 111, "learnt tangent spaces H_θ(q), d = 2")
    scatter_states(ax, data.q)
    scale = 0.12
    for k, color in enumerate((BLUE, GREEN)):
        v = basis[:, :, k] * scale
        ax.quiver(q[:, 0], q[:, 1], q[:, 2], v[:, 0], v[:, 1], v[:, 2], color=color, lw=1)
    save(fig, "tangent_field.png")


def kernels(data, model):
    """Concepts: the RBF kernels' centres μ_k and how strongly each state is covered."""
    feats = torch.exp(-torch.cdist(data.q, model.centres).pow(2) / (2 * model.sigma.pow(2)))
    fig = plt.figure(figsize=(5.5, 4.5))
    ax = joint_axes(fig, 111, f"K = {model.num_kernels} RBF centres (k-means), σ = "
                              f"{float(model.sigma.max()):.2f}")
    scatter_states(ax, data.q, c=feats.max(dim=1).values, cmap="viridis", s=10)
    c = model.centres.detach()
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], marker="x", s=60, c="k", label="centres μ_k")
    ax.legend(loc="upper left", fontsize=8)
    save(fig, "kernels.png")


def dimension(data):
    """Concepts: the held-out error e(d) over d and the elbow that picks d."""
    graph = tm.neighbourhood_graph(data.x, states=data.q)
    choice = tm.select_dimension(data.q, graph, num_kernels=10, dims=[1, 2], restarts=1)
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    ax.semilogy(choice.dims, choice.errors, "-o", label="held-out e(d)")
    ax.semilogy(choice.dims, choice.train_errors, "--s", label="training error")
    ax.axvline(choice.d, color=RED, ls=":", label=f"chosen d = {choice.d}")
    ax.set_xticks(choice.dims)
    ax.set_xlabel("manifold dimension d")
    ax.set_ylabel("share of difference energy off H_θ")
    ax.legend(fontsize=8)
    save(fig, "dimension.png")


def geodesic_figure(skill, data, model):
    """Concepts: Algorithm 1's initial path, the optimised geodesic and the straight line."""
    start, goal = queries(data, 1)
    res = tm.geodesic(model, start, goal, num_points=20)
    straight = start + torch.linspace(0, 1, 20, dtype=start.dtype)[:, None] * (goal - start)
    fig = plt.figure(figsize=(10, 4))
    ax = joint_axes(fig, 121, "joint space")
    scatter_states(ax, data.q)
    line3(ax, straight, color=RED, ls="--", label="straight line in joint space")
    line3(ax, res.initial[0], color="0.3", ls=":", label="Algorithm 1 (initial)")
    line3(ax, res.path[0], color=BLUE, lw=2, label="geodesic (optimised)")
    ax.legend(loc="upper left", fontsize=8)
    ax2 = task_axes(fig, 122, "task space (tip)")
    for path, color, ls in ((straight, RED, "--"), (res.initial[0], "0.3", ":"),
                            (res.path[0], BLUE, "-")):
        tip = skill.robot.position(path.detach())
        ax2.plot(tip[:, 0], tip[:, 1], color=color, ls=ls)
    ax2.scatter(data.x[:, 0], data.x[:, 1], s=4, c=GREY)
    save(fig, "geodesic.png")


def projection_figure(data, model):
    """Concepts: off-manifold states, their projections and the manifold distance."""
    g = torch.Generator().manual_seed(1)
    idx = torch.randperm(len(data.q), generator=g)[:12]
    off = data.q[idx] + 0.25 * torch.randn(12, 3, generator=g, dtype=data.q.dtype)
    res = tm.projection(model, off)
    fig = plt.figure(figsize=(5.5, 4.5))
    ax = joint_axes(fig, 111, "projection onto the learnt manifold")
    scatter_states(ax, data.q)
    scatter_states(ax, off, c=RED, s=14, label="off-manifold states")
    scatter_states(ax, res.q, c=GREEN, s=14, label="projections")
    for a, b in zip(off, res.q.detach()):
        line3(ax, torch.stack([a, b]), color="0.5", lw=0.8)
    ax.legend(loc="upper left", fontsize=8)
    save(fig, "projection.png")


def obstacles(skill, data, model):
    """Concepts: a geodesic blocked by obstacle points and the path that avoids them."""
    start, goal = queries(data, 1)
    free = tm.geodesic(model, start, goal, num_points=20)
    blocker = free.path[0, 9:11].detach()                  # (M, D) points on the free path
    res = tm.geodesic(model, start, goal, num_points=20, obstacles=blocker)
    fig = plt.figure(figsize=(10, 4))
    ax = joint_axes(fig, 121, "joint space")
    scatter_states(ax, data.q)
    line3(ax, free.path[0], color=RED, label="unconstrained geodesic")
    line3(ax, res.path[0], color=BLUE, lw=2, label="avoiding the obstacle points")
    scatter_states(ax, blocker, c="k", s=30, marker="x", label="obstacle points")
    ax.legend(loc="upper left", fontsize=8)
    ax2 = task_axes(fig, 122, "task space (tip)")
    for path, color in ((free.path[0], RED), (res.path[0], BLUE)):
        tip = skill.robot.position(path.detach())
        ax2.plot(tip[:, 0], tip[:, 1], color=color)
    ob = skill.robot.position(blocker)
    ax2.scatter(ob[:, 0], ob[:, 1], marker="x", c="k", s=30)
    save(fig, "obstacles.png")


def controller(skill, data, model):
    """Concepts: the manifold controller recovering from a push against the quintic baseline."""
    start, goal = queries(data, 1)
    push = tm.Perturbation(size=0.5, time=0.25, seed=0)
    ctrl = tm.ManifoldController(model, skill=skill)
    out = tm.rollout(ctrl, start, goal, perturbation=push)
    naive = tm.rollout(tm.QuinticController(), start, goal, perturbation=push)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for res, color, name in ((out, BLUE, "manifold controller"), (naive, RED, "quintic")):
        tip = skill.robot.position(res.states[0])
        ax.plot(tip[:, 0], tip[:, 1], color=color, label=name)
        dist = tm.manifold_distance(model, res.states[0]).detach()
        ax2.plot(res.times, dist, color=color, label=name)
    ax.scatter(data.x[:, 0], data.x[:, 1], s=4, c=GREY)
    ax.set_aspect("equal")
    ax.set_title("tip path after a push at t = 0.25 s", fontsize=10)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    ax2.set_title("distance to the learnt manifold (rad)", fontsize=10)
    ax2.set_xlabel("t (s)")
    ax2.legend(fontsize=8)
    save(fig, "controller.png")


def main():
    torch.set_num_threads(1)
    skill, data, model = setup()
    hero(skill, data, model)
    skill_and_oracle(skill, data)
    tangent_field(data, model)
    kernels(data, model)
    dimension(data)
    geodesic_figure(skill, data, model)
    projection_figure(data, model)
    obstacles(skill, data, model)
    controller(skill, data, model)


if __name__ == "__main__":
    main()
