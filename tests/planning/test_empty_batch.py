"""An empty batch (B = 0) is a valid query: every solver returns empty results of the right
shapes, dtype and device instead of failing on a reshape."""
import torch

import torchmanifold as tm

from .conftest import plane_model


def test_solvers_answer_an_empty_batch_with_empty_results():
    model, _ = plane_model()
    empty = torch.zeros(0, 3, dtype=torch.float64)
    res = tm.geodesic(model, empty, empty, num_points=7)
    assert res.path.shape == (0, 7, 3) and res.path.dtype == torch.float64
    assert res.length.shape == res.converged.shape == res.iterations.shape == (0,)
    proj = tm.projection(model, empty)
    assert proj.q.shape == (0, 3) and proj.distance.shape == proj.converged.shape == (0,)
    assert tm.project(model, empty).shape == (0, 3)
    assert tm.manifold_distance(model, empty).shape == (0,)
    blocked = tm.geodesic(model, empty, empty, num_points=7,
                          obstacles=tm.Obstacles(points=torch.zeros(1, 3, dtype=torch.float64),
                                                 clearance=0.1))
    assert blocked.path.shape == (0, 7, 3) and blocked.clear.shape == (0,)


def test_demonstration_planner_and_rollout_answer_an_empty_batch():
    skill = tm.load_skill("lasa:Snake")
    data = skill.dataset(per_demo=20)
    model = tm.fit_manifold(data, d=1, num_kernels=10, seed=0, radius=1e-6 * skill.extent)
    empty = torch.zeros(0, 2, dtype=torch.float64)
    for method in ("walk", "graph"):
        planner = tm.DemonstrationPlanner(model, data, method=method)
        for gen in (planner.from_start(empty, skill.goal), planner.to_goal(skill.starts[0], empty)):
            assert gen.trajectory.shape[0] == 0 and gen.trajectory.shape[2] == 2, method
            assert gen.converged.shape == gen.length.shape == (0,), method
    arm = tm.load_skill("arm3_min_norm")
    arm_data = arm.dataset(60, seed=0, progress=False)
    ctl = tm.ManifoldController(tm.fit_manifold(arm_data, d=2, num_kernels=6, seed=0), skill=arm)
    none = torch.zeros(0, 3, dtype=torch.float64)
    out = tm.rollout(ctl, none, none)
    assert out.states.shape[0] == 0 and out.states.shape[2] == 3
    assert out.final_error.shape == out.reached.shape == (0,)
