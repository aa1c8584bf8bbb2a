import pytest
import torch

from torchmanifold.baselines import QuinticController, quintic
from torchmanifold.control import Perturbation, rollout


def _ends(dtype=torch.float64):
    g = torch.Generator().manual_seed(0)
    return (torch.randn(4, 3, generator=g, dtype=dtype), torch.randn(4, 3, generator=g, dtype=dtype))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_boundary_conditions_and_analytic_midpoint(dtype):
    q0, qf = _ends(dtype)
    traj = quintic(q0, qf, 2.0)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    pos, vel, acc = traj.evaluate(torch.tensor([0.0, 1.0, 2.0], dtype=dtype).expand(4, 3))
    assert pos.dtype == dtype
    torch.testing.assert_close(pos[:, 0], q0, atol=tol, rtol=0)
    torch.testing.assert_close(pos[:, 2], qf, atol=10 * tol, rtol=0)
    # q(T/2) = (q0 + qf)/2, q̇(T/2) = 15/8 (qf − q0)/T, q̈(T/2) = 0
    torch.testing.assert_close(pos[:, 1], (q0 + qf) / 2, atol=10 * tol, rtol=0)
    torch.testing.assert_close(vel[:, 1], 15 / 8 * (qf - q0) / 2.0, atol=10 * tol, rtol=0)
    torch.testing.assert_close(acc[:, 1], torch.zeros_like(q0), atol=10 * tol, rtol=0)
    # zero velocity and acceleration at both ends (evaluated just inside)
    eps = torch.tensor([1e-9, 2.0 - 1e-9], dtype=torch.float64).expand(4, 2)
    _, v, a = quintic(q0.double(), qf.double(), 2.0).evaluate(eps)
    assert float(v.abs().max()) < 1e-6 and float(a.abs().max()) < 1e-6


def test_general_boundary_derivatives_match_craig():
    q0, qf = _ends()
    g = torch.Generator().manual_seed(1)
    v0, vf, a0, af = (torch.randn(4, 3, generator=g, dtype=torch.float64) for _ in range(4))
    T = torch.tensor([0.5, 1.0, 1.5, 3.0], dtype=torch.float64)
    traj = quintic(q0, qf, T, start_velocity=v0, goal_velocity=vf, start_acceleration=a0,
                   goal_acceleration=af)
    c = traj.coefficients
    k = torch.arange(6, dtype=torch.float64)
    tt = T[:, None, None]
    pos_end = (c * tt ** k[None, :, None]).sum(1)
    vel_end = (c[:, 1:] * k[1:, None] * tt ** (k[1:, None] - 1)).sum(1)
    acc_end = (c[:, 2:] * (k[2:] * (k[2:] - 1))[:, None] * tt ** (k[2:, None] - 2)).sum(1)
    torch.testing.assert_close(pos_end, qf)
    torch.testing.assert_close(vel_end, vf)
    torch.testing.assert_close(acc_end, af)
    torch.testing.assert_close(c[:, 1], v0)
    torch.testing.assert_close(2 * c[:, 2], a0)


def test_bad_input_names_the_argument():
    q0, qf = _ends()
    with pytest.raises(ValueError, match="start"):
        quintic(q0.clone().fill_(float("nan")), qf, 1.0)
    with pytest.raises(ValueError, match="goal"):
        quintic(q0, qf[:, :2], 1.0)
    with pytest.raises(ValueError, match="duration"):
        quintic(q0, qf, 0.0)


def test_naive_controller_replans_after_a_jump_and_reaches_the_goal():
    q0, qf = _ends()
    ctl = QuinticController(dim=3)
    res = rollout(ctl, q0, qf, perturbation=Perturbation(size=0.4, seed=0), dt=0.005)
    assert bool(res.reached.all())
    assert ctl.replans.tolist() == [1, 1, 1, 1]
    # after the push it moves in a straight line from the pushed state: the replanned quintic
    torch.testing.assert_close(ctl.event_state, res.states[:, res.perturbed_index] + res.offsets)
