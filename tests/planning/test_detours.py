"""The detour smoothing's task-space turn term (planning/detours.py): its Gauss–Newton model
against autograd on a planted plane with a folding task map, and a KUKA query from the obstacle
study whose tip turns sharply near a fold of its task map."""
import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning.obstacles.detours import _Objective
from torchmanifold.planning.obstacles import ObstacleSettings, Sphere

from .conftest import plane_model

torch.set_num_threads(1)


def sharpest_turn(path: torch.Tensor) -> torch.Tensor:
    d = path[:, 1:] - path[:, :-1]
    cos = (d[:, 1:] * d[:, :-1]).sum(-1) / (d[:, 1:].norm(dim=-1) * d[:, :-1].norm(dim=-1))
    return torch.rad2deg(torch.acos(cos.clamp(-1.0, 1.0))).amax(-1)


def test_task_turn_gauss_newton_model_matches_autograd():
    """F's task term ½ w_x (T−1) Σ||n(δ_i) − n(δ_{i−1})||² over tangent moves of the interior
    waypoints: the model's gradient is autograd's, its normal matrix w_x (T−1) JᵀJ of the
    residuals' Jacobian; batched, two robot points (one of them fixed, weight 0)."""
    model, a = plane_model()

    def task(q):                      # (S, 3) -> (S, 2, 2): a folding map and a fixed point
        c = q @ a.to(q)
        tip = torch.stack([c[:, 0], c[:, 1] ** 2 + 0.3 * torch.sin(2 * c[:, 0])], 1)
        return torch.stack([tip, torch.zeros_like(tip)], 1)

    g = torch.Generator().manual_seed(0)
    t, b = 7, 2
    coef = torch.cumsum(0.3 * torch.rand(b, t, 2, generator=g, dtype=torch.float64) - 0.1, 1)
    path = coef @ a.T                                                     # (b, T, 3) on the plane
    obj = _Objective(None, torch.ones(b, dtype=torch.float64), t, 0.05, 1.0, 0.05,
                     torch.float64, "cpu", task=task, task_turn=0.3, path=path)
    assert obj.point_weight.tolist() == [[1.0, 0.0], [1.0, 0.0]]
    idx = torch.arange(b)
    bases = a[None, None].expand(b, t - 2, 3, 2)
    h, grad = obj.task_model(path, idx, bases)

    def value(x):                                 # x: (b, n, d) tangent coordinates
        moved = torch.cat([path[:, :1], path[:, 1:-1] + x @ a.T, path[:, -1:]], 1)
        return obj.task_value(moved, idx).sum()

    x0 = torch.zeros(b, t - 2, 2, dtype=torch.float64, requires_grad=True)
    auto = torch.autograd.grad(value(x0), x0)[0].reshape(b, -1)
    assert torch.allclose(grad, auto, atol=1e-10, rtol=1e-8)

    def residual(x):
        moved = torch.cat([path[:, :1], path[:, 1:-1] + x.reshape(b, t - 2, 2) @ a.T,
                           path[:, -1:]], 1)
        return obj.task_residual(obj.points(moved), idx).reshape(b, -1)

    jac = torch.autograd.functional.jacobian(residual, x0.detach().reshape(b, -1))
    jac = torch.stack([jac[k, :, k] for k in range(b)])                   # per query
    assert torch.allclose(h, obj.task_weight * jac.transpose(1, 2) @ jac, atol=1e-10, rtol=1e-8)


def test_task_turn_spreads_the_turn_at_a_fold_of_the_task_map():
    """A planted fold, x(c) = (c₀, c₁²) on a plane: every path from c₁ < 0 to c₁ > 0 makes the
    task point reverse its x₁ motion; the detour around an obstacle point turns it by 81° at one
    waypoint with joint-space smoothing only — the task-space term spreads the reversal (the
    stronger, the more), the path stays clear, on the plane and its endpoints fixed."""
    model, a = plane_model()

    def task(q):
        c = q @ a.to(q)
        return torch.stack([c[:, 0], c[:, 1] ** 2], 1)

    def at(*v):
        return (a @ torch.tensor(v, dtype=torch.float64))[None]

    start, goal, obstacle = at(-0.3, -1.0), at(0.3, 1.0), at(-0.15, -0.5)
    turns = []
    for w in (0.0, 0.05, 0.2):
        res = tm.geodesic(model, start, goal, num_points=20, obstacles=tm.Obstacles(
            points=obstacle, task=task, settings=ObstacleSettings(smooth_task_turn=w)))
        assert bool(res.clear) and float(res.min_clearance) >= float(res.clearance)
        assert torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal)
        assert bool((res.manifold_error < 1e-9).all())
        turns.append(float(sharpest_turn(task(res.path[0])[None])))
    assert turns[0] > 75.0
    assert turns[0] > turns[1] > turns[2] and turns[2] < 0.75 * turns[0]


@pytest.fixture(scope="module")
def kuka():
    skill = tm.load_skill("kuka_tray")
    data = skill.dataset(500, seed=0, progress=False)
    return skill, tm.fit_manifold(data, d=3, num_kernels=20, seed=0)


# query 42 of the full obstacle study (python -m torchmanifold.experiments.obstacles): its
# unconstrained geodesic passes near a fold of the tip map (|J q̇| / |q̇| falls to 0.06 of its
# 0.24 at the start) and its tip turns by 57° there, while its joint-space turns stay below 9°
KUKA_START = [0.320211569092402, 0.43651426085227746, 0.19840516547673345, 1.3075467908851468,
              -0.08303930949804375, -1.609344644453479, -1.0438394394725748e-05]
KUKA_GOAL = [0.5096284834884881, 0.9070487268686706, -0.001386792392825061,
             0.009946647443099312, -0.004640808418596943, -0.5093575893708604,
             0.0011391410027765771]
KUKA_SPHERE = ([0.5207467477422336, 0.25257672578035634, 0.882900033476389], 0.03460806089102825)


@pytest.mark.parametrize("mode", ["fk", "points"])
def test_kuka_detour_near_a_fold_keeps_the_tip_turn_small(kuka, mode):
    """Joint-space smoothing alone leaves that detour's tip turning by 62° (fk) / 37° (points);
    with the task-space term both stay within 30° in task and joint space, clear, inside the
    joint limits, with the endpoints fixed."""
    skill, model = kuka
    start = torch.tensor([KUKA_START], dtype=torch.float64)
    goal = torch.tensor([KUKA_GOAL], dtype=torch.float64)
    sphere = Sphere(torch.tensor([KUKA_SPHERE[0]], dtype=torch.float64),
                    torch.tensor([KUKA_SPHERE[1]], dtype=torch.float64))
    turns = {}
    for w in (0.0, ObstacleSettings().smooth_task_turn):
        res = tm.geodesic(model, start, goal, num_points=20, obstacles=tm.Obstacles(
            shapes=sphere, task=skill, mode=mode, settings=ObstacleSettings(smooth_task_turn=w)))
        assert bool(res.clear)
        assert torch.equal(res.path[:, 0], start) and torch.equal(res.path[:, -1], goal)
        assert bool(((res.path >= model.lower) & (res.path <= model.upper)).all())
        turns[w] = (float(sharpest_turn(skill.task(res.path[0])[None])),
                    float(sharpest_turn(res.path)))
    free = tm.geodesic(model, start, goal, num_points=20)
    assert float(sharpest_turn(skill.task(free.path[0])[None])) > 50
    assert turns[0.0][0] > 35
    w = ObstacleSettings().smooth_task_turn
    assert turns[w][0] <= 30 and turns[w][1] <= 30
