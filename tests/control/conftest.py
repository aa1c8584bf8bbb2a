import pytest
import torch

import torchmanifold as tm


@pytest.fixture(scope="session")
def arm3_setup(arm3_data):
    """(skill, pool, model, start (6, 3), goal (6, 3)): starts and goals on the true manifold."""
    skill, pool, data = arm3_data
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    g = torch.Generator().manual_seed(3)
    idx = torch.randperm(len(pool), generator=g)[:12]
    return skill, pool, model, pool.q[idx[:6]], pool.q[idx[6:]]
