import math

import pytest
import torch

import torchmanifold as tm
from torchmanifold.control import (ControllerSettings, ManifoldController, Perturbation,
                                   random_offsets, rollout)

DT = 0.004


def _distance(model, states, every=10):
    b, s, dim = states.shape
    sub = states[:, ::every]
    return tm.manifold_distance(model, sub.reshape(-1, dim)).reshape(b, -1)


def test_tracks_an_unperturbed_plan_on_the_manifold(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    ctl = ManifoldController(model, skill=skill)
    res = rollout(ctl, start, goal, dt=DT)
    assert bool(res.reached.all()), res.final_error
    assert float(res.final_error.max()) < 2e-3
    assert int(ctl.replans.sum()) == 0
    # the executed states stay on the learnt manifold, and close to the oracle's one
    assert float(_distance(model, res.states).max()) < 5e-3
    # and follow the planned geodesic
    ref = ctl.traj.at(res.times.expand(len(start), -1))[0]
    assert float((ref - res.states).norm(dim=-1).max()) < 0.02


def test_after_a_perturbation_it_returns_to_the_manifold_and_reaches_the_goal(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    ctl = ManifoldController(model, skill=skill)
    res = rollout(ctl, start, goal, perturbation=Perturbation(size=0.5, seed=2), dt=DT)
    assert bool(res.reached.all()), res.final_error
    assert ctl.replans.tolist() == [1] * len(start)
    p = res.perturbed_index
    pushed = res.states[:, p] + res.offsets
    off = tm.manifold_distance(model, pushed)
    assert bool((off > 0.02).all())                      # the push left the manifold
    # the controller projects from the last tracked state, manifold_distance from the nearest
    # training state: the learnt field is not exactly integrable, so they agree to ~1e-3 only
    torch.testing.assert_close(ctl.projection_distance, off, atol=5e-3, rtol=0)
    # within 0.15 s the manifold distance has fallen to a tenth, and stays small
    later = res.states[:, p + int(0.15 / DT):]
    after = _distance(model, later)
    assert bool((after.amax(1) < 0.1 * off).all())
    # the replanned path starts at the projection and ends at the goal
    torch.testing.assert_close(ctl.replanned_path[:, 0], ctl.projection)
    torch.testing.assert_close(ctl.replanned_path[:, -1], goal)


def test_off_manifold_gain_grows_with_the_manifold_distance(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    ctl = ManifoldController(model, skill=skill, feedforward=0.0, replan_error=100.0)
    ctl.reset(start[:1], goal[:1])
    ref, _ = ctl.reference(0.3)
    basis = ctl.tangent_basis(ref)
    normal = torch.linalg.svd(basis[0], full_matrices=True).U[:, -1:]   # (3, 1) normal at ref
    u = [ctl.step(ref - a * normal.T, 0.3).norm() for a in (0.01, 0.02)]
    assert float(u[1] / u[0]) > 2.0                                   # super-linear: K_M grows
    tang = basis[0, :, :1].T
    v = [ctl.step(ref - a * tang, 0.3).norm() for a in (0.01,)]
    assert float(v[0]) < 0.5 * float(u[0])                            # compliant along it


def test_batched_rollout_equals_one_by_one(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    start, goal = start[:3], goal[:3]
    ctl = ManifoldController(model, skill=skill)
    ctl.reset(start, goal)
    offsets = random_offsets(0.5, ctl.reference(0.25)[0], skill.robot.lower, skill.robot.upper,
                             torch.Generator().manual_seed(0))
    batch = rollout(ManifoldController(model, skill=skill), start, goal, dt=0.01,
                    perturbation=Perturbation(offsets=offsets))
    for i in range(3):
        one = rollout(ManifoldController(model, skill=skill), start[i:i + 1], goal[i:i + 1],
                      dt=0.01, perturbation=Perturbation(offsets=offsets[i:i + 1]))
        torch.testing.assert_close(one.states[0], batch.states[i], atol=1e-9, rtol=0)


def test_float32_follows_the_input(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    ctl = ManifoldController(model, skill=skill)
    res = rollout(ctl, start[:2].float(), goal[:2].float(), dt=0.01,
                  perturbation=Perturbation(size=0.3, seed=0))
    assert res.states.dtype == torch.float32
    assert bool(res.reached.all())


def test_bad_input_gives_value_errors_naming_the_argument(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    ctl = ManifoldController(model, skill=skill)
    with pytest.raises(ValueError, match="start"):
        ctl.reset(start[:, :2], goal)
    ctl.reset(start, goal)
    bad = start.clone()
    bad[0, 1] = math.nan
    with pytest.raises(ValueError, match="q"):
        ctl.step(bad, 0.1)
    with pytest.raises(ValueError, match="q"):
        ctl.step(start[:, :2], 0.1)
    with pytest.raises(ValueError, match="tangent_gain"):
        ControllerSettings(tangent_gain=-1.0)
    # a model of another robot (D = 7) for the planar arm
    kuka_like = tm.fit_manifold(torch.randn(60, 7, generator=torch.Generator().manual_seed(0),
                                            dtype=torch.float64) * 0.1, d=3, num_kernels=5)
    with pytest.raises(ValueError, match="model"):
        ManifoldController(kuka_like, skill=skill)
    # a model trained (by the pipeline) for another skill / robot
    other = tm.TangentSpaceModel(model.centres, model.sigma, model.d, model.anchors,
                                 theta=model.theta, mean_edge_length=model.mean_edge_length,
                                 meta={"skill": "arm3_weighted", "robot": "arm3"})
    with pytest.raises(ValueError, match="model.*arm3_weighted"):
        ManifoldController(other, skill=skill)
    other.meta = {"robot": "kuka"}
    with pytest.raises(ValueError, match="model.*kuka"):
        ManifoldController(other, robot=skill.robot)
