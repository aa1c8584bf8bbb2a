"""Piecewise manifolds (interior + face pieces) on a planted kink with a known closest point.

The planted set is the plane z = x up to the bound z <= 1, continued along the bound:
{(x, y, min(x, 1))}, x ∈ [−1, 2], y ∈ [−1, 1] — two half-planes meeting at a kink, the shape of
a skill whose optimum saturates a joint limit. The closest point of the union is known exactly.
"""
import math
import warnings

import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning.piecewise import (PiecewiseManifold, fit_piecewise,
                                              project_piecewise)

LOWER = torch.tensor([-10.0, -10.0, -10.0], dtype=torch.float64)
UPPER = torch.tensor([10.0, 10.0, 1.0], dtype=torch.float64)


def kink_states(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = -1.0 + 3.0 * torch.rand(n, generator=g, dtype=torch.float64)
    y = -1.0 + 2.0 * torch.rand(n, generator=g, dtype=torch.float64)
    return torch.stack([x, y, x.clamp(max=1.0)], 1)


def closest(p: torch.Tensor) -> torch.Tensor:
    """The closest point of the planted set to each of (B, 3) points."""
    u = ((p[:, 0] + p[:, 2]) / 2).clamp(max=1.0)              # on the half-plane z = x <= 1
    inner = torch.stack([u, p[:, 1], u], 1)
    face = torch.stack([p[:, 0].clamp(min=1.0), p[:, 1], torch.ones_like(u)], 1)   # z = 1, x >= 1
    take = (face - p).norm(dim=1) < (inner - p).norm(dim=1)
    return torch.where(take[:, None], face, inner)


@pytest.fixture(scope="module")
def fitted():
    q = kink_states(240, 0)
    pm = fit_piecewise(q, 2, 10, lower=LOWER, upper=UPPER, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        single = tm.fit_manifold(q, 2, 10, lower=LOWER, upper=UPPER, seed=0)
    g = torch.Generator().manual_seed(1)
    inside = q[(q[:, 0] > -0.7) & (q[:, 0] < 1.7) & (q[:, 1].abs() < 0.7)][:40]
    states = inside + 0.05 * torch.randn(inside.shape, generator=g, dtype=torch.float64)
    return q, pm, single, states


def test_pieces(fitted):
    q, pm, _, _ = fitted
    assert isinstance(pm, PiecewiseManifold)
    assert pm.sides.tolist() == [[0, 0, 1]]
    on_face = int((q[:, 2] >= 1.0 - 1e-6).sum())
    assert pm.faces[0].anchors.shape[0] == on_face
    assert pm.interior.anchors.shape[0] == q.shape[0] - on_face
    assert torch.equal(pm.interior.upper, UPPER)


def test_projection_closer_than_one_smooth_model(fitted):
    _, pm, single, states = fitted
    truth = closest(states)
    res = project_piecewise(pm, states)
    assert bool(res.converged.all()) and not bool(res.fallback.any())
    assert bool((res.piece >= 0).any()) and bool((res.piece < 0).any())
    assert bool((res.q[:, 2] <= 1.0).all())
    err = (res.q - truth).norm(dim=1)
    one = (tm.project(single, states) - truth).norm(dim=1)
    rmse, rmse_one = float(err.pow(2).mean().sqrt()), float(one.pow(2).mean().sqrt())
    assert rmse < 1e-6                  # each piece is a plane, fitted exactly
    assert rmse_one > 1e-3              # one smooth field rounds the kink off
    assert torch.allclose(res.distance, (states - res.q).norm(dim=1))


def test_idempotent(fitted):
    _, pm, _, states = fitted
    p = project_piecewise(pm, states)
    again = project_piecewise(pm, p.q)
    assert float((again.q - p.q).abs().max()) < 1e-8
    assert torch.equal(again.piece, p.piece)


def test_small_faces_join_the_interior():
    q = kink_states(120, 2)
    pm = fit_piecewise(q, 2, 8, lower=LOWER, upper=UPPER, seed=0, min_face=10_000)
    assert pm.faces == [] and pm.sides.shape == (0, 3)
    assert pm.interior.anchors.shape[0] == 120
    res = project_piecewise(pm, q[:5] + 0.01)
    assert bool((res.piece == -1).all())


def test_bad_input(fitted):
    q, pm, single, states = fitted
    with pytest.raises(ValueError, match="lower, upper"):
        fit_piecewise(q, 2, 10)
    with pytest.raises(ValueError, match="data"):
        fit_piecewise(q.clamp(min=-10.0, max=1.0) * 0 + UPPER, 2, 10, lower=LOWER, upper=UPPER)
    with pytest.raises(ValueError, match="manifold"):
        project_piecewise(single, states)
    with pytest.raises(ValueError, match="support_radius"):
        project_piecewise(pm, states, support_radius=-1.0)
    with pytest.raises(ValueError, match="support_radius"):
        project_piecewise(pm, states, support_radius=math.nan)
    with pytest.raises(ValueError, match="q"):
        project_piecewise(pm, states[:, :2])
