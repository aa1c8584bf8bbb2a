"""tm.manifold_ik: a planted plane (exact answer), kuka_tray against the oracle on held-out
targets, batched against one by one, the training data's own task points (the aliasing case),
B = 0, joint limits, the task map's forms and the errors of bad input."""
import copy

import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning.ik import DEFAULT_TOL

from .conftest import plane_model


@pytest.fixture(scope="module")
def kuka():
    skill = tm.load_skill("kuka_tray")
    data = skill.dataset(500, seed=0, progress=False)
    model = tm.fit_manifold(data, d=3, num_kernels=20, seed=0)
    return skill, data, model


def held_out(skill, n: int, seed: int = 7) -> torch.Tensor:
    """n targets from the skill's box, sampled with another seed than the training data's."""
    return skill.sample(n, torch.Generator().manual_seed(seed))


def test_plane_reaches_the_exact_solution():
    """On a plane q = A s with a linear task map x = C q the solution is q = A (C A)⁻¹ x."""
    model, a = plane_model()
    c = torch.tensor([[1.0, 0.5, -0.2], [0.1, -0.3, 1.0]], dtype=torch.float64)
    x = torch.tensor([[0.3, -0.2], [-0.5, 0.4], [0.05, 0.1]], dtype=torch.float64)
    res = tm.manifold_ik(model, lambda q: q @ c.T, x)
    exact = (a @ torch.linalg.solve(c @ a, x.T)).T
    assert bool(res.ok.all())
    assert torch.allclose(res.q, exact, atol=1e-9)
    assert float(res.residual.max()) <= DEFAULT_TOL[torch.float64]
    assert res.iterations.dtype == torch.long and bool((res.iterations >= 1).all())


def test_kuka_held_out_targets_against_the_oracle(kuka):
    """Held-out targets: reached, on the manifold, and at a cost within 5 % of the oracle's
    optimum of the same target (the model's states are near-optimal, not optimal)."""
    skill, _, model = kuka
    x = held_out(skill, 4)
    oracle = skill.solve(x, generator=torch.Generator().manual_seed(0), warn_ties=False)
    assert bool(oracle.ok.all())
    res = tm.manifold_ik(model, skill, x)
    assert bool(res.ok.all())
    assert float((skill.task(res.q) - x).norm(dim=-1).max()) <= 1e-6
    # on the manifold through the path's start (the default start, q's nearest training
    # state, may lie on a neighbouring leaf of the not exactly integrable learnt field)
    assert float(tm.manifold_distance(model, res.q, start=res.start).max()) < 1e-5
    assert torch.equal(res.start, model.anchors[torch.cdist(x, skill.task(model.anchors))
                                                .argmin(-1)])
    ratio = skill.cost(res.q) / oracle.cost
    assert bool((ratio >= 1 - 1e-6).all()) and bool((ratio <= 1.05).all()), ratio
    assert float((res.q - oracle.q).norm(dim=-1).max()) < 0.1


def test_ok_means_the_residual_is_within_tol(kuka):
    skill, _, model = kuka
    x = held_out(skill, 6, seed=3)
    for tol in (1e-6, 1e-3):
        res = tm.manifold_ik(model, skill.task, x, tol=tol)
        assert torch.equal(res.ok, res.residual <= tol)
        assert torch.allclose(res.residual, (skill.task(res.q) - x).norm(dim=-1), atol=1e-12)
    far = torch.tensor([[3.0, 0.0, 0.5]], dtype=torch.float64)        # beyond the arm's reach
    res = tm.manifold_ik(model, skill, far, max_iter=5)
    assert not bool(res.ok[0]) and float(res.residual[0]) > 1.0 and int(res.iterations[0]) == 5
    assert torch.allclose(res.residual, (skill.task(res.q) - far).norm(dim=-1), atol=1e-12)


def test_targets_not_reached_stay_on_the_manifold(kuka):
    """Targets beyond the skill's reach: not reached, their states settled onto the manifold
    through their start (to within 1 cm; far beyond the data the learnt field extrapolates)."""
    skill, _, model = kuka
    x = torch.tensor([[1.0, 0.0, 0.5], [0.6, -0.5, 1.1]], dtype=torch.float64)
    res = tm.manifold_ik(model, skill, x, max_iter=15)
    assert not bool(res.ok.any()) and bool((res.residual > 0.1).all())
    assert float(tm.manifold_distance(model, res.q, start=res.start).max()) < 1e-2


def test_batched_equals_one_by_one(kuka):
    skill, _, model = kuka
    x = held_out(skill, 5, seed=11)
    batched = tm.manifold_ik(model, skill, x)
    for i in range(len(x)):
        one = tm.manifold_ik(model, skill, x[i:i + 1])
        assert torch.allclose(one.q, batched.q[i:i + 1], atol=1e-10, rtol=0)
        assert torch.equal(one.iterations, batched.iterations[i:i + 1])
        assert torch.equal(one.ok, batched.ok[i:i + 1])


@pytest.mark.parametrize("k", [1, 2, 5])
def test_the_training_datas_own_task_points(kuka, k):
    """Targets that are training states' task points: reached at those states, no step taken
    (this raised an in-place write into an aliased tensor before)."""
    skill, data, model = kuka
    x = skill.task(data.q[:k])
    res = tm.manifold_ik(model, skill.task, x)
    assert bool(res.ok.all()) and bool((res.iterations == 0).all())
    assert torch.allclose(res.q, data.q[:k], atol=1e-12)
    res.q[0, 0] = 123.0                                  # the result owns its memory
    assert float(model.anchors[0, 0]) != 123.0 and float(data.q[0, 0]) != 123.0


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_an_empty_batch_gives_empty_results(kuka, dtype):
    skill, _, model = kuka
    res = tm.manifold_ik(model, skill, torch.zeros(0, 3, dtype=dtype))
    assert res.q.shape == (0, 7) and res.q.dtype == dtype
    for v in (res.ok, res.residual, res.iterations, res.at_limit):
        assert v.shape == (0,)
    assert res.ok.dtype == torch.bool and res.at_limit.dtype == torch.bool


def test_float32_targets(kuka):
    skill, _, model = kuka
    x = held_out(skill, 3, seed=5)
    res = tm.manifold_ik(model, skill, x.float())
    assert res.q.dtype == torch.float32 and bool(res.ok.all())
    ref = tm.manifold_ik(model, skill, x)
    assert float((res.q.double() - ref.q).abs().max()) < 1e-3


def test_the_states_stay_within_the_joint_limits(kuka):
    """Limits just around the training states: targets beyond them are reached only as far as
    the limits allow (at_limit), every state within them."""
    skill, data, model = kuka
    lo, hi = data.q.min(0).values, data.q.max(0).values
    tight = copy.deepcopy(model).set_limits(lo - 0.005, hi + 0.005)
    x = torch.cat([held_out(skill, 8, seed=13), torch.tensor([[0.2, 0.0, 0.2], [0.7, 0.5, 0.4]],
                                                              dtype=torch.float64)])
    res = tm.manifold_ik(tight, skill, x)
    assert bool(((res.q >= lo - 0.005) & (res.q <= hi + 0.005)).all())
    assert bool(res.at_limit.any())
    assert torch.equal(res.at_limit, ((res.q <= lo - 0.005 + 1e-12)
                                      | (res.q >= hi + 0.005 - 1e-12)).any(-1))


def test_a_target_whose_optimum_lies_on_a_joint_limit(kuka):
    """Its oracle optimum holds joint 6 at its lower limit: the IK reaches it along the face
    (the bound coordinate held, the tangent moves projected onto the face), near the optimum."""
    skill, _, model = kuka
    x = torch.tensor([[0.4119862136556417, 0.23242372364906494, 0.5003996573006089]],
                     dtype=torch.float64)
    oracle = skill.solve(x, generator=torch.Generator().manual_seed(0), warn_ties=False)
    assert float(oracle.q[0, 5]) == pytest.approx(float(model.lower[5]), abs=1e-9)
    res = tm.manifold_ik(model, skill, x)
    assert bool(res.ok[0]) and bool(res.at_limit[0]) and int(res.iterations[0]) < 10
    assert float(res.q[0, 5]) == float(model.lower[5])
    assert float(skill.cost(res.q)[0] / oracle.cost[0]) < 1.05


def test_the_task_maps_forms_agree(kuka):
    """A Skill, its task method and a plain callable (autograd Jacobian) give the same states."""
    skill, _, model = kuka
    x = held_out(skill, 3, seed=17)
    a = tm.manifold_ik(model, skill, x)
    b = tm.manifold_ik(model, skill.task, x)
    c = tm.manifold_ik(model, lambda q: skill.robot.position(q), x)
    assert torch.equal(a.q, b.q)
    assert torch.allclose(a.q, c.q, atol=1e-9) and torch.equal(a.ok, c.ok)


def test_a_refitted_model_is_not_served_stale_values(kuka):
    """The per-model cache follows the model's tensors: new anchors, new starts."""
    skill, data, model = kuka
    other = copy.deepcopy(model)
    x = skill.task(data.q[10:11])
    assert int(tm.manifold_ik(other, skill, x).iterations[0]) == 0
    with torch.no_grad():
        other.anchors[10] += 0.05                        # the state is no training state now
    assert int(tm.manifold_ik(other, skill, x).iterations[0]) > 0


def test_bad_input_names_the_argument(kuka):
    skill, _, model = kuka
    x = held_out(skill, 2)
    with pytest.raises(ValueError, match="model"):
        tm.manifold_ik("model", skill, x)
    with pytest.raises(TypeError, match="task"):
        tm.manifold_ik(model, 3, x)
    with pytest.raises(ValueError, match="task"):
        tm.manifold_ik(model, lambda q: q[:, None, :3], x)              # robot points
    for bad in (x[:, :2], x[0], torch.zeros(2, 3, dtype=torch.long),
                torch.full((2, 3), float("nan"), dtype=torch.float64), "x"):
        with pytest.raises(ValueError, match="targets"):
            tm.manifold_ik(model, skill, bad)
    for kw, name in (({"tol": 0.0}, "tol"), ({"tol": float("nan")}, "tol"),
                     ({"tol": "1e-6"}, "tol"), ({"max_iter": 0}, "max_iter"),
                     ({"max_iter": 2.5}, "max_iter"), ({"max_iter": True}, "max_iter"),
                     ({"num_points": 1}, "num_points"), ({"path_tol": 0.0}, "path_tol"),
                     ({"damping": -1.0}, "damping")):
        with pytest.raises(ValueError, match=name):
            tm.manifold_ik(model, skill, x, **kw)


def test_the_cache_is_neither_copied_nor_pickled(kuka, tmp_path):
    import pickle
    skill, _, model = kuka
    tm.manifold_ik(model, skill, held_out(skill, 1))
    assert model.__dict__["_manifold_ik_cache"]
    assert not copy.deepcopy(model).__dict__["_manifold_ik_cache"]
    again = pickle.loads(pickle.dumps(model))
    assert not again.__dict__["_manifold_ik_cache"]
    x = held_out(skill, 2, seed=19)
    assert torch.equal(tm.manifold_ik(again, skill, x).q, tm.manifold_ik(model, skill, x).q)
