"""Planning time of constrained geodesics (Algorithm 2) against unconstrained ones.

Same process, same inputs: for arm3_weighted (d = 2, K = 10) and kuka_tray (d = 3, K = 20),
B blocked queries (training-state pairs whose unconstrained geodesic, T = 20, runs through a
sphere centred on its midpoint's task point; radius 0.4 × the smaller distance to the ends,
capped at 0.08 m / 0.05 m), timed as one batched call each:

- ``unconstrained``: tm.geodesic without obstacles;
- ``points``: the sphere sampled (200 samples), mapped onto the manifold (manifold IK) and
  avoided by Algorithm 2 — ``points_map_s`` is the mapping alone;
- ``points_given``: Algorithm 2 on the already mapped (B, M, D) state-space points;
- ``fk``: the robot's signed distance through forward kinematics (all links), with the
  detour smoothing's task-space turn term and the free-graph side choice (the defaults);
- ``fk_joint_only``: the same with ``smooth_task_turn=0, free_graph=False`` (joint-space
  smoothing only, no side choice) — ``fk_extra_ratio`` = fk / fk_joint_only is what the two cost.

Ratios are constrained time / unconstrained time (how much the obstacles cost), per B.
``--quick``: B = 1 and 16 (not 64). Prints a table, writes bench/results/obstacles.json.
Usage: python bench/bench_obstacles.py [--quick]
"""
from __future__ import annotations

import argparse

import torch
from common import section, table, timed, write

import torchmanifold as tm
from torchmanifold.planning.obstacles import ObstacleSettings, Sphere, shape_points

MODELS = {"arm3_weighted": (100, 2, 10, 0.08), "kuka_tray": (500, 3, 20, 0.05)}


def blocked(skill, model, data, n: int, r_max: float, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    i = torch.randint(0, len(data), (4 * n,), generator=g)
    j = torch.randint(0, len(data), (4 * n,), generator=g)
    start, goal = data.q[i], data.q[j]
    free = tm.geodesic(model, start, goal, num_points=20)
    task = skill.task(free.path.reshape(-1, start.shape[1])).reshape(len(start), 20, -1)
    centre = 0.5 * (task[:, 9] + task[:, 10])
    ends = torch.minimum((task[:, 0] - centre).norm(dim=-1), (task[:, -1] - centre).norm(dim=-1))
    radius = (0.4 * ends).clamp_max(r_max)
    keep = (radius > 0.5 * r_max) & free.converged
    idx = keep.nonzero()[:n, 0]
    return start[idx], goal[idx], Sphere(centre[idx], radius[idx])


def main(quick: bool = False):
    rows = []
    sizes = [1, 16] if quick else [1, 16, 64]
    for name, (n, d, k, r_max) in MODELS.items():
        skill = tm.load_skill(name)
        data = skill.dataset(n, seed=0, progress=False)
        model = tm.fit_manifold(data, d=d, num_kernels=k, seed=0)
        start, goal, sphere = blocked(skill, model, data, max(sizes), r_max)
        settings = ObstacleSettings()
        tm.geodesic(model, start[:2], goal[:2])                                     # warm up
        for b in sizes:
            s, e = start[:b], goal[:b]
            c, r = sphere.tensors(torch.float64, "cpu")
            sph = Sphere(c[:b], r[:b])
            _, t_free = timed(lambda: tm.geodesic(model, s, e, num_points=20), repeat=3)
            on_points = tm.Obstacles(shapes=[sph], mode="points", task=skill)
            res_p, t_points = timed(lambda: tm.geodesic(model, s, e, num_points=20,
                                                        obstacles=on_points))
            pts, mask, _ = shape_points(model, skill.task, [sph], b, settings, s.dtype, s.device)
            _, t_map = timed(lambda: shape_points(model, skill.task, [sph], b, settings, s.dtype,
                                                  s.device))
            given = torch.where(mask[..., None], pts, torch.full_like(pts, 1e6))
            res_g, t_given = timed(lambda: tm.geodesic(model, s, e, num_points=20,
                                                       obstacles=tm.Obstacles(points=given)))
            on_links = tm.Obstacles(shapes=[sph], task=skill)
            res_f, t_fk = timed(lambda: tm.geodesic(model, s, e, num_points=20,
                                                    obstacles=on_links), repeat=1 if b > 16 else 2)
            plain = on_links.replace(settings=ObstacleSettings(smooth_task_turn=0.0,
                                                               free_graph=False))
            res_j, t_joint = timed(lambda: tm.geodesic(model, s, e, num_points=20,
                                                       obstacles=plain),
                                   repeat=1 if b > 16 else 2)
            rows.append({
                "skill": name, "B": b, "unconstrained_s": t_free, "points_s": t_points,
                "points_map_s": t_map, "points_given_s": t_given, "fk_s": t_fk,
                "points_ratio": t_points / t_free, "points_given_ratio": t_given / t_free,
                "fk_ratio": t_fk / t_free, "fk_joint_only_s": t_joint,
                "fk_extra_ratio": t_fk / t_joint,
                "fk_joint_only_clear": float(res_j.clear.double().mean()),
                "points_clear": float(res_p.clear.double().mean()),
                "fk_clear": float(res_f.clear.double().mean()),
                "points_iterations": float(res_p.obstacle_iterations.double().mean()),
                "fk_iterations": float(res_f.obstacle_iterations.double().mean()),
            })
            print(table(rows[-1:], list(rows[-1])))
    cols = ["skill", "B", "unconstrained_s", "points_s", "points_map_s", "points_given_s", "fk_s",
            "points_ratio", "points_given_ratio", "fk_ratio", "fk_joint_only_s", "fk_extra_ratio",
            "points_clear", "fk_clear", "fk_joint_only_clear"]
    print(table(rows, cols))
    note = ("*_ratio = constrained time / unconstrained time; fk_extra_ratio = fk / "
            "fk_joint_only; *_clear: fraction of the paths clear of the sphere")
    print("saved", write("obstacles", [section("planning", rows, cols, note=note)],
                         {"quick": quick, "sizes_B": sizes}))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="B = 1 and 16 (not 64)")
    main(parser.parse_args().quick)
