"""Make the documentation's animations (docs/assets/*.gif) with torchmanifold.viz.

    python docs/animations.py         # from the repository root; needs the viz extra

The planar 3-link arm's minimum-norm skill (its training data ship in data/shipped/), on the
CPU, seeded: a geodesic planned around a disc (the straight line in joint space as the ghost),
and a controller rollout pushed a quarter of the way, recovering on the manifold.
"""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import torch  # noqa: E402

import torchmanifold as tm  # noqa: E402
from torchmanifold.viz import plan_motion, save_animation  # noqa: E402

ASSETS = Path(__file__).resolve().parent / "assets"


def main() -> None:
    torch.manual_seed(0)
    skill = tm.load_skill("arm3_min_norm")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    start, goal = data.q[[0]], data.q[[90]]
    # a disc on the plain geodesic's tip path, half way: the planned path must go round it
    plain = tm.geodesic(model, start, goal, num_points=30)
    centre = skill.task(plain.path[0, 15:16])[0]
    obstacles = tm.Obstacles(shapes=[tm.Sphere(centre, 0.04)], task=skill, mode="fk")
    res = tm.geodesic(model, start, goal, num_points=30, obstacles=obstacles)
    motion = plan_motion(res, skill.robot.dof, baseline="unconstrained")
    save_animation(skill.robot, motion, ASSETS / "plan.gif", obstacles=obstacles, fps=12,
                   size=(420, 420), title="arm3: round a disc (ghost: plain geodesic)")
    ro = tm.rollout(tm.ManifoldController(model), start, goal,
                    perturbation=tm.Perturbation(size=0.4, seed=1))
    save_animation(skill.robot, ro, ASSETS / "rollout.gif", every=8, fps=15, size=(420, 420),
                   title="arm3: rollout with a push")
    print("wrote", ASSETS / "plan.gif", ASSETS / "rollout.gif")


if __name__ == "__main__":
    main()
