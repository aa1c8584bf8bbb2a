"""NAO's support polygon and quasi-static stability test (torchmanifold.robots.nao)."""
import pytest
import torch

from torchmanifold.robots import load_robot
from torchmanifold.robots.nao import (sole_polygon, stability_margin, stance_com,
                                      static_stability, support_margin)
from torchmanifold.skills.nao import HOME


@pytest.fixture(scope="module")
def nao():
    return load_robot("nao")


def test_support_margin_of_a_planted_square():
    square = torch.tensor([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]], dtype=torch.float64)
    pts = torch.tensor([[1.0, 1.0], [0.5, 1.0], [3.0, 1.0], [1.0, -0.25]], dtype=torch.float64)
    got = support_margin(pts, square)
    assert torch.allclose(got, torch.tensor([1.0, 0.5, -1.0, -0.25], dtype=torch.float64))
    # the vertex order does not matter, and interior points of the set are not edges
    shuffled = torch.cat([square[[2, 0, 3, 1]], torch.tensor([[1.0, 1.5]], dtype=torch.float64)])
    assert torch.allclose(support_margin(pts, shuffled), got)


def test_sole_polygon_is_the_fsr_quadrilateral(nao):
    left, right = sole_polygon(nao, "l_sole"), sole_polygon(nao, "r_sole")
    assert left.shape == (4, 2)
    # the URDF's FSR frames: x from -0.030 to 0.070 m, y from -0.023 to 0.030 m (left foot)
    assert torch.allclose(left[:, 0].min(), torch.tensor(-0.03025, dtype=torch.float64), atol=1e-6)
    assert torch.allclose(left[:, 0].max(), torch.tensor(0.07025, dtype=torch.float64), atol=1e-6)
    assert torch.allclose(left[:, 1].max(), torch.tensor(0.0299, dtype=torch.float64), atol=1e-6)
    mirrored = right * torch.tensor([1.0, -1.0], dtype=torch.float64)
    assert torch.allclose(torch.sort(mirrored[:, 1]).values, torch.sort(left[:, 1]).values)


def test_standing_pose_is_stable_on_both_feet_but_not_on_one(nao):
    q = torch.tensor([HOME], dtype=torch.float64)
    com = stance_com(nao, q, "l_sole")[0]
    # symmetric pose: the CoM is midway between the feet (0.1 m apart), 0.27 m up
    assert abs(float(com[1]) + 0.05) < 1e-6 and 0.2 < float(com[2]) < 0.3
    assert bool(static_stability(nao, q, stance="l_sole", double_support=True))
    assert bool(static_stability(nao, q, stance="r_sole", double_support=True))
    assert not bool(static_stability(nao, q, stance="l_sole"))
    assert float(stability_margin(nao, q, "l_sole")) == pytest.approx(-0.05 + 0.0191, abs=2e-3)


def test_shifting_over_the_stance_foot_makes_it_stable_and_leaning_out_does_not(nao):
    home = torch.tensor(HOME, dtype=torch.float64)
    # roll the body about the left ankle towards the left foot, torso kept upright by the hip
    rolls = torch.linspace(-0.4, 0.4, 33, dtype=torch.float64)
    q = home.repeat(len(rolls), 1)
    q[:, 5] = rolls               # LAnkleRoll
    q[:, 1] = -rolls              # LHipRoll
    stable = static_stability(nao, q, margin=0.005, stance="l_sole")
    assert bool(stable.any()) and not bool(stable.all())
    com_y = stance_com(nao, q, "l_sole")[:, 1]
    assert bool((com_y[stable].abs() < 0.03).all())
    # leaning far forward over the stance ankle: the CoM leaves the sole
    lean = home.clone()[None]
    lean[0, 4] = -1.0             # LAnklePitch
    assert float(stance_com(nao, lean, "l_sole")[0, 0]) > 0.1
    assert not bool(static_stability(nao, lean, stance="l_sole"))


def test_bad_arguments(nao):
    q = torch.zeros(1, nao.dof, dtype=torch.float64)
    with pytest.raises(ValueError, match="margin"):
        static_stability(nao, q, margin=-0.01)
    with pytest.raises(ValueError, match="stance"):
        stability_margin(nao, q, stance="torso")
    with pytest.raises(ValueError, match="sole"):
        sole_polygon(nao, "l_foot")
