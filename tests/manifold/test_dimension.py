import torch

import torchmanifold as tm
from torchmanifold.manifold.dimension import elbow

from .test_fit import sphere_cap


def test_elbow_rule():
    assert elbow([0.5, 1e-4]) == 1                 # a surface in R^3
    assert elbow([1e-3, 1e-8]) == 0                # a curve
    assert elbow([0.7, 0.4, 0.01, 0.005, 0.002, 0.001]) == 2
    assert elbow([0.9, 0.5]) == 1                  # nothing flattens: D − 1


def test_sphere_cap_is_two_dimensional():
    x, _ = sphere_cap(250)
    model = tm.fit_manifold(x, d="auto", num_kernels=10)
    assert model.d == 2
    table = model.meta["dimension"]
    assert table["dims"] == [1, 2] and table["heldout_error"][1] < table["heldout_error"][0]


def test_helix_is_a_curve():
    s = torch.linspace(0, 3, 200, dtype=torch.float64)[:, None]
    x = torch.cat([torch.cos(s), torch.sin(s), 0.3 * s], dim=1)
    assert tm.fit_manifold(x, d="auto", num_kernels=10).d == 1


def test_arm3_min_norm_is_two_dimensional(arm3_data):
    _, _, data = arm3_data
    assert tm.fit_manifold(data, d="auto", num_kernels=10).d == 2
