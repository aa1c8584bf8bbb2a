"""NAO's walking and balance skills (torchmanifold.skills.nao): targets, oracle poses, errors."""
import math

import pytest
import torch

import torchmanifold as tm
from torchmanifold.robots.nao import stability_margin
from torchmanifold.skills.nao import NaoBalance, NaoWalk
from torchmanifold.skills.nao_steps import (APEX, phase_points, shift_targets, step_plans,
                                            swing_targets)


@pytest.fixture(scope="module")
def left():
    return tm.load_skill("nao_walk_left")


def test_registry_names():
    names = tm.available_skills()
    assert {"nao_walk_left", "nao_walk_right", "nao_balance"} <= set(names)
    right = tm.load_skill("nao_walk_right")
    assert (right.swing, right.stance, right.phase) == ("r_sole", "l_sole", "swing")
    assert tm.load_skill("nao_balance").task_dim == 3
    assert right.phase_skill("shift").task_dim == 5


def test_swing_targets_follow_the_sinusoid():
    g = torch.Generator().manual_seed(3)
    plan = step_plans(4, "l_sole", g)
    s = phase_points(10)
    assert plan.swing.shape == (4, 10, 3) and plan.shift.shape == (4, 10, 5)
    for k in range(4):
        line = plan.start[k] + s[:, None] * (plan.goal[k] - plan.start[k])
        assert torch.allclose(plan.swing[k, :, :2], line[:, :2])
        assert torch.allclose(plan.swing[k, :, 2], plan.apex[k] * torch.sin(math.pi * s))
    assert bool(((plan.apex >= APEX[0]) & (plan.apex <= APEX[1])).all())
    assert bool((plan.start[:, 1] > 0).all())            # the left foot is on the left
    assert torch.allclose(plan.swing[:, 0], plan.start) and torch.allclose(plan.swing[:, -1],
                                                                           plan.goal)
    # the weight shift: the foot stays at the goal, the pelvis moves evenly between the soles
    sh = shift_targets(plan.goal, torch.zeros(2, dtype=torch.float64),
                       torch.zeros(2, dtype=torch.float64))
    assert torch.allclose(sh[:, :, :3], plan.goal[:, None].expand(-1, 10, -1))
    assert torch.allclose(sh[:, 0, 3:], torch.zeros(4, 2, dtype=torch.float64))
    assert torch.allclose(sh[:, -1, 3:], plan.goal[:, :2])
    assert torch.allclose(swing_targets(plan.start, plan.goal, plan.apex), plan.swing)


def test_oracle_step_satisfies_the_constraint_and_is_stable(left):
    g = torch.Generator().manual_seed(0)
    plan = step_plans(1, "l_sole", g)
    sol = left.solve(plan.swing[0], generator=g)
    assert bool(sol.ok.all())
    x = left.task(sol.q)
    assert float((x - plan.swing[0]).norm(dim=-1).max()) < 1e-6
    assert bool(left.robot.within_limits(sol.q).all())
    terms = left.terms.squares(sol.q, pelvis=True, com=False)
    assert float(terms["flat"].max()) < 1e-3 and float(terms["upright"].max()) < 1e-3
    assert float(terms["pelvis"].max()) < 0.01                # within 1 mm of the sole centre
    assert bool(left.stable(sol.q).all())
    shift = left.phase_skill("shift")
    sol2 = shift.solve(plan.shift[0, ::3], generator=g)
    assert bool(sol2.ok.all())
    assert float((shift.task(sol2.q) - plan.shift[0, ::3]).norm(dim=-1).max()) < 1e-6
    assert bool(shift.stable(sol2.q).all())                   # double support


def test_balance_oracle_keeps_the_com_over_the_stance_foot_and_discards_the_unreachable():
    skill = NaoBalance()
    x = torch.tensor([[0.0, -0.12, 0.03], [0.2, -0.2, 0.15]], dtype=torch.float64)
    sol = skill.solve(x, generator=torch.Generator().manual_seed(0))
    assert sol.ok.tolist() == [True, False]
    q = sol.q[:1]
    assert float((skill.task(q) - x[:1]).norm()) < 1e-6
    # the stability cost puts the CoM at the polygon's centre: the largest margin there is
    assert float(stability_margin(skill.robot, q, "l_sole")) > 0.02
    terms = skill.terms.squares(q, pelvis=False, com=True)
    assert float(terms["flat"] + terms["upright"] + terms["com"]) < skill.max_cost


def test_bad_arguments(left):
    with pytest.raises(ValueError, match="swing"):
        NaoWalk("l_foot")
    with pytest.raises(ValueError, match="phase"):
        NaoWalk("l_sole", "stance")
    with pytest.raises(ValueError, match="n:"):
        step_plans(0, "l_sole")
    with pytest.raises(ValueError, match="n_steps"):
        left.steps(0)
    with pytest.raises(ValueError, match="q:"):
        left.stable(torch.zeros(2, 3))
