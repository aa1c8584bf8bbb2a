"""Planted manifolds for the planners: a plane (exact field), and fitted cylinder and sphere."""
import math

import pytest
import torch

import torchmanifold as tm


def unit_sphere_cap(n: int, seed: int, min_z: float = 0.2) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    u = torch.randn(6 * n, 3, generator=g, dtype=torch.float64)
    u = u / u.norm(dim=1, keepdim=True)
    return u[u[:, 2] > min_z][:n]


def cylinder_points(n: int, seed: int) -> torch.Tensor:
    """Radius 1, φ ∈ [0, π], z ∈ [0, 1.5]: (n, 3)."""
    g = torch.Generator().manual_seed(seed)
    phi = torch.rand(n, generator=g, dtype=torch.float64) * math.pi
    z = torch.rand(n, generator=g, dtype=torch.float64) * 1.5
    return torch.stack([phi.cos(), phi.sin(), z], 1)


def plane_model(dim: int = 3, d: int = 2, seed: int = 0):
    """A model whose tangent space is the same d-plane everywhere: H(x) = A Σ_k f_k(x).

    Returns (model, (D, d) orthonormal A).
    """
    g = torch.Generator().manual_seed(seed)
    a = torch.linalg.qr(torch.randn(dim, d, generator=g, dtype=torch.float64))[0]
    centres = torch.randn(8, dim, generator=g, dtype=torch.float64)
    theta = a[:, :, None].expand(dim, d, 8).clone()
    anchors = (a @ torch.randn(d, 50, generator=g, dtype=torch.float64)).T
    return tm.TangentSpaceModel(centres, 3.0, d, anchors, theta=theta, mean_edge_length=0.2), a


@pytest.fixture(scope="session")
def sphere_model():
    return tm.fit_manifold(unit_sphere_cap(400, seed=5), d=2, num_kernels=25, seed=0)


@pytest.fixture(scope="session")
def cylinder_model():
    return tm.fit_manifold(cylinder_points(300, seed=0), d=2, num_kernels=20, seed=0)
