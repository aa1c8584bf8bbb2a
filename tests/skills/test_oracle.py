import math

import pytest
import torch

import torchmanifold as tm
from torchmanifold.skills.oracle import solution_tangent, solve_batch
from torchmanifold.skills.oracle_settings import OracleSettings

L = 1.0 / 3.0


def brute_force_min(x, y, weights=(1.0, 1.0, 1.0), n=200001):
    """Global minimum of Σ (w q)² over the arm's self-motion: sweep the last link's angle φ and
    solve the two-link problem for the wrist analytically (both elbow branches)."""
    w = torch.tensor(weights, dtype=torch.float64)
    phi = torch.linspace(-math.pi, math.pi, n, dtype=torch.float64)
    wx, wy = x - L * torch.cos(phi), y - L * torch.sin(phi)
    c2 = (wx ** 2 + wy ** 2 - 2 * L * L) / (2 * L * L)
    best = math.inf
    for sign in (1.0, -1.0):
        q2 = sign * torch.acos(c2.clamp(-1, 1))
        q1 = torch.atan2(wy, wx) - torch.atan2(L * torch.sin(q2), L + L * torch.cos(q2))
        q3 = phi - q1 - q2
        q = torch.stack([q1, q2, q3], dim=1)
        q = torch.remainder(q + math.pi, 2 * math.pi) - math.pi
        j = ((q * w) ** 2).sum(1)
        j = torch.where(c2.abs() <= 1, j, torch.full_like(j, math.inf))
        best = min(best, float(j.min()))
    return best


@pytest.mark.parametrize("name, weights", [("arm3_min_norm", (1.0, 1.0, 1.0)),
                                           ("arm3_weighted", (4.0, 2.0, 1.0))])
def test_arm3_oracle_is_feasible_and_globally_optimal(name, weights):
    skill = tm.load_skill(name)
    g = torch.Generator().manual_seed(3)
    x = skill.sample(12, g)
    sol = skill.solve(x, generator=g)
    assert bool(sol.ok.all())
    reached = skill.task(sol.q)
    assert float((reached - x).norm(dim=1).max()) <= 1e-6
    for i in range(len(x)):
        assert float(sol.cost[i]) <= brute_force_min(*x[i].tolist(), weights=weights) + 1e-7


def test_batched_equals_one_by_one():
    skill = tm.load_skill("arm3_min_norm")
    x = skill.sample(6, torch.Generator().manual_seed(0))
    batch = skill.solve(x, generator=torch.Generator().manual_seed(1))
    for i in range(len(x)):
        one = skill.solve(x[i:i + 1], generator=torch.Generator().manual_seed(1))
        assert torch.allclose(one.q[0], batch.q[i], atol=1e-6)


def test_mirror_targets_are_reported_as_ties():
    skill = tm.load_skill("arm3_min_norm")
    x = torch.tensor([[0.5, 0.0], [0.4, 0.3]], dtype=torch.float64)
    with pytest.warns(UserWarning, match="nearly equal cost"):
        sol = skill.solve(x, generator=torch.Generator().manual_seed(0))
    assert sol.tie.tolist() == [True, False]
    assert float(sol.cost_gap[0]) < 1e-6 and float(sol.cost_gap[1]) > 1e-2


def test_joint_limits_are_respected_and_active_set_is_optimal():
    # a planar 2-link "arm" q -> (q0 + q1, q0 - q1) with the cost pulling q1 beyond its upper limit
    def task(q):
        return torch.stack([q[:, 0] + q[:, 1] + q[:, 2], q[:, 0] - q[:, 1]], dim=1)

    def cost(q):
        return (q - torch.tensor([0.0, 2.0, 0.0], dtype=q.dtype)).pow(2).sum(-1)

    lower = torch.tensor([-1.0, -1.0, -1.0], dtype=torch.float64)
    upper = torch.tensor([1.0, 0.5, 1.0], dtype=torch.float64)
    x = torch.tensor([[0.5, 0.0]], dtype=torch.float64)
    sol = solve_batch(x, cost, task, lower, upper, OracleSettings(starts=8),
                      generator=torch.Generator().manual_seed(0))
    assert bool(sol.ok.all())
    q = sol.q[0]
    assert float(q[1]) == pytest.approx(0.5, abs=1e-12)          # held at its limit
    assert bool((q >= lower - 1e-12).all() and (q <= upper + 1e-12).all())
    # with q1 = 0.5 fixed: q0 = 0.5, q2 = 0.5 - q0 - q1 = -0.5 is the only feasible point
    assert torch.allclose(q, torch.tensor([0.5, 0.5, -0.5], dtype=torch.float64), atol=1e-9)


def test_kuka_tray_oracle():
    skill = tm.load_skill("kuka_tray")
    g = torch.Generator().manual_seed(0)
    x = skill.sample(4, g)
    sol = skill.solve(x, generator=g)
    assert bool(sol.ok.all())
    assert float((skill.task(sol.q) - x).norm(dim=1).max()) <= 1e-6
    assert bool(skill.robot.within_limits(sol.q).all())
    # optimality (KKT): on the joints off their limits, the cost's gradient is normal to the
    # constraint; a joint at a limit is pushed against it
    q = sol.q.clone().requires_grad_(True)
    grad = torch.autograd.grad(skill.cost(q).sum(), q)[0]
    jac = skill.robot.jacobian(sol.q)[:, :3, :]
    lo, up = skill.robot.lower, skill.robot.upper
    free = (sol.q > lo + 1e-9) & (sol.q < up - 1e-9)
    for i in range(len(x)):
        f = free[i]
        a = jac[i][:, f]
        lam = torch.linalg.lstsq(a.T, -grad[i, f][:, None]).solution
        assert float((grad[i, f][:, None] + a.T @ lam).norm()) < 1e-6
        push = grad[i] + (jac[i].T @ lam).squeeze(-1)
        assert bool((push[sol.q[i] >= up - 1e-9] <= 1e-6).all())
        assert bool((push[sol.q[i] <= lo + 1e-9] >= -1e-6).all())


def test_solution_tangent_matches_finite_differences():
    skill = tm.load_skill("arm3_min_norm")
    x = torch.tensor([[0.35, 0.4]], dtype=torch.float64)
    h = 1e-5
    sols = [skill.solve(x + d, generator=torch.Generator().manual_seed(0)).q
            for d in (torch.tensor([[h, 0.0]]), torch.tensor([[-h, 0.0]]),
                      torch.tensor([[0.0, h]]), torch.tensor([[0.0, -h]]))]
    fd = torch.stack([(sols[0] - sols[1])[0], (sols[2] - sols[3])[0]], dim=1) / (2 * h)
    q = skill.solve(x, generator=torch.Generator().manual_seed(0)).q
    tangent = solution_tangent(q, x, skill._cost, skill._task)[0]
    assert torch.allclose(tangent, fd, atol=1e-5)


@pytest.mark.parametrize("x, match", [
    (torch.zeros(3, 3, dtype=torch.float64), "2 columns"),
    (torch.tensor([[float("nan"), 0.2]], dtype=torch.float64), "NaN"),
    (torch.zeros(2, dtype=torch.float64), "shape"),
])
def test_bad_targets(x, match):
    with pytest.raises(ValueError, match=match):
        tm.load_skill("arm3_min_norm").solve(x)


def test_unreachable_target_fails_cleanly():
    sol = tm.load_skill("arm3_min_norm").solve(torch.tensor([[2.0, 0.5]], dtype=torch.float64))
    assert sol.ok.tolist() == [False] and bool(torch.isnan(sol.q).all())


@pytest.mark.parametrize("field, value", [("starts", -1), ("starts", 2.5), ("max_iter", 0),
                                          ("line_search_steps", True), ("residual_tol", 0.0),
                                          ("tie_tol", "small"), ("neighbour_starts", -2)])
def test_oracle_settings_are_checked_when_built(field, value):
    with pytest.raises(ValueError, match=f"^{field}: expected"):
        tm.OracleSettings(**{field: value})
    assert tm.OracleSettings(starts=0).starts == 0              # initial guesses only
