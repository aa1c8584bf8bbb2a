"""Projection is idempotent (property tests with hypothesis): for states drawn near the
training data of several skills, projecting a converged projection again returns it to solver
tolerance — unbounded skills, skills whose optima saturate a joint limit (piecewise models), and
a 7-DoF arm the package does not ship with a wide target box (integration tier)."""
from pathlib import Path

import pytest
import torch
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import torchmanifold as tm

REPO = Path(__file__).resolve().parents[2]
IDEMPOTENT_TOL = 1e-6        # rad: far above the solver's tolerance, far below a miss
PROPERTY = settings(max_examples=10, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


def _model(name: str):
    if name == "arm3_min_norm":
        skill = tm.load_skill(name)
        data = skill.dataset(100, seed=0, progress=False)
        return data, tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    if name == "kuka_tray":
        skill = tm.load_skill(name)
        data = skill.dataset(500, seed=0, progress=False)
        return data, tm.fit_manifold(data, d=3, num_kernels=20, seed=0)
    if name == "kuka_min_norm_wide":
        from torchmanifold.experiments.joint_limits import min_norm_skill
        data = min_norm_skill().dataset(300, seed=0, progress=False)
        return data, tm.fit_manifold(data, d=3, num_kernels=20, seed=0)
    if name == "arm7_reach7":
        from torchmanifold.robots.registry import robot_from_config
        base = REPO / "examples" / "my_configs"
        robot = robot_from_config(yaml.safe_load((base / "robot" / "arm7.yaml").read_text()),
                                  [base / "robot"])
        skill = tm.skill_from_config(yaml.safe_load((base / "skill" / "reach7.yaml").read_text()),
                                     robot, [base / "skill"])
        data = skill.dataset(300, seed=0, cache_dir=False, progress=False)
        return data, tm.fit_manifold(data, d=3, num_kernels=10, seed=0)
    raise KeyError(name)


_MODELS: dict = {}


def model_of(name: str):
    if name not in _MODELS:
        _MODELS[name] = _model(name)
    return _MODELS[name]


BATCH = 32                   # states per drawn example, projected at once


def _perturbed(data, seed: int, size: float) -> torch.Tensor:
    """BATCH training states moved by ``size`` (rad, Euclidean) in random directions."""
    g = torch.Generator().manual_seed(seed)
    q = data.q[torch.randint(0, len(data.q), (BATCH,), generator=g)]
    v = torch.randn(q.shape, generator=g, dtype=q.dtype)
    return q + size * v / v.norm(dim=-1, keepdim=True)


def _check(name: str, seed: int, size: float) -> None:
    data, model = model_of(name)
    first = tm.projection(model, _perturbed(data, seed, size))
    again = tm.projection(model, first.q)
    move = (again.q - first.q).abs().amax(-1)
    bad = first.converged & (move > IDEMPOTENT_TOL)     # only a closest point is a fixed point
    assert not bool(bad.any()), (name, seed, size, move[bad].tolist(),
                                 first.at_limit[bad].tolist())


@pytest.mark.parametrize("name", ["arm3_min_norm", "kuka_tray"])
@PROPERTY
@given(seed=st.integers(0, 2**31 - 1), size=st.floats(0.0, 0.3))
def test_projection_is_idempotent(name, seed, size):
    _check(name, seed, size)


@pytest.mark.integration
@pytest.mark.parametrize("name", ["kuka_min_norm_wide", "arm7_reach7"])
@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), size=st.floats(0.0, 0.3))
def test_projection_is_idempotent_at_joint_limits(name, seed, size):
    _check(name, seed, size)
