import pytest
import torch

from torchmanifold.baselines import QuinticController
from torchmanifold.control import ManifoldController, Perturbation, random_offsets, rollout


def test_a_perturbation_past_the_joint_limits_is_rejected_not_clipped(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    offsets = torch.zeros_like(start)
    offsets[2, 0] = 7.0                       # beyond ±π for joint 0 from anywhere
    for ctl in (ManifoldController(model, skill=skill), QuinticController(dim=3)):
        with pytest.raises(ValueError, match=r"perturbation.*\[2\].*joint limits"):
            rollout(ctl, start, goal, perturbation=Perturbation(offsets=offsets), dt=0.01,
                    lower=skill.robot.lower, upper=skill.robot.upper)
    # random offsets are drawn inside the limits, or refused when none fits
    lo, hi = skill.robot.lower, skill.robot.upper
    off = random_offsets(2.5, start, lo, hi, torch.Generator().manual_seed(0), margin=0.05)
    assert bool(((start + off >= lo + 0.05) & (start + off <= hi - 0.05)).all())
    torch.testing.assert_close(off.norm(dim=-1), torch.full((len(start),), 2.5,
                                                           dtype=torch.float64))
    with pytest.raises(ValueError, match="perturbation"):
        random_offsets(20.0, start, lo, hi, torch.Generator().manual_seed(0), max_tries=20)


def test_rollout_records_the_push_and_validates_its_arguments(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    ctl = QuinticController(dim=3)
    res = rollout(ctl, start, goal, perturbation=Perturbation(size=0.3, time=0.25, push=0.05),
                  dt=0.01)
    assert res.states.shape == (len(start), 101, 3) and res.times.shape == (101,)
    assert res.perturbed_index == 25 and res.released_index == 30
    torch.testing.assert_close(res.pushed, res.states[:, 25] + res.offsets)
    torch.testing.assert_close(res.states[:, 30], res.pushed)
    assert bool(res.reached.all())
    with pytest.raises(ValueError, match="perturbation"):
        rollout(ctl, start, goal, perturbation=Perturbation(offsets=torch.zeros(2, 3,
                                                                         dtype=torch.float64)))
    with pytest.raises(ValueError, match="goal"):
        rollout(ctl, start, goal[:3])
    with pytest.raises(ValueError, match="dt"):
        rollout(ctl, start, goal, dt=-1.0)
    with pytest.raises(ValueError, match="perturbation"):
        rollout(ctl, start, goal, perturbation=0.5)
