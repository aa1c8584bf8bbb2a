"""The task maps of tm.manifold_ik: the robot's kinematics (robots.kinematics.moving_frames,
position_jacobian) against pytorch-kinematics' own forward kinematics and the robot's Jacobian,
and which task maps get the analytic Jacobian."""
from pathlib import Path

import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning.task_maps import TaskMap, task_jacobian
from torchmanifold.robots import kinematics

KUKA_URDF = Path(tm.__file__).parent / "robots" / "urdf" / "kuka_lwr.urdf"


def robots():
    out = [tm.load_robot("arm3"), tm.load_robot("kuka"),
           tm.Robot.from_urdf(KUKA_URDF, root="link7", tip="base")]   # a moving root
    try:
        out.append(tm.load_robot("nao"))                                # a tree, root torso
    except ModuleNotFoundError:
        pass
    return out


@pytest.mark.parametrize("robot", robots(), ids=lambda r: f"{r.name}:{r.root}")
def test_lean_kinematics_match_the_robots(robot):
    g = torch.Generator().manual_seed(0)
    q = robot.lower + (robot.upper - robot.lower) * torch.rand(6, robot.dof, generator=g,
                                                               dtype=torch.float64)
    t = robot._tensors(q.dtype, q.device)
    reference = t.chain.forward_kinematics_tensor(q @ t.sel.T + t.const, analytical_grad=False)
    assert torch.allclose(kinematics.moving_frames(t, q), reference, atol=1e-13, rtol=0)
    for frame in (None, robot.link_names[len(robot.link_names) // 2]):
        p, jac = kinematics.position_jacobian(robot, q, frame)
        name = robot.tip if frame is None else frame
        assert torch.allclose(p, robot.frame(q, name)[:, :3, 3], atol=1e-13, rtol=0)
        assert torch.allclose(jac, robot.jacobian(q, frame)[:, :3], atol=1e-13, rtol=0)


def test_which_task_maps_get_the_analytic_jacobian():
    skill = tm.load_skill("kuka_tray")
    for task in (skill, skill.task, skill.robot.position):
        assert TaskMap.of(task).robot is skill.robot
    assert TaskMap.of(skill).key == TaskMap.of(skill.task).key
    plain = TaskMap.of(lambda q: skill.robot.position(q))
    assert plain.robot is None
    q = torch.rand(4, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    xa, ja = TaskMap.of(skill).value_and_jacobian(q)
    xb, jb = plain.value_and_jacobian(q)
    assert torch.allclose(xa, xb, atol=1e-14) and torch.allclose(ja, jb, atol=1e-13)
    assert torch.allclose(jb, task_jacobian(skill.task, q)[1])
    with pytest.raises(TypeError, match="task"):
        TaskMap.of(None)


def test_a_skill_subclass_that_overrides_task_keeps_its_own_map():
    import copy
    skill = tm.load_skill("kuka_tray")
    shifted = copy.copy(skill)
    shifted.__class__ = type("Shifted", (tm.Skill,),
                             {"task": lambda self, q: tm.Skill.task(self, q) + 1.0})
    task = TaskMap.of(shifted)
    assert task.robot is None
    q = torch.zeros(2, 7, dtype=torch.float64)
    assert torch.allclose(task(q), skill.task(q) + 1.0)
