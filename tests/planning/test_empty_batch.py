"""An empty batch (B = 0) is a valid query: every solver returns empty results of the right
shapes, dtype and device instead of failing on a reshape."""
import torch

import torchmanifold as tm

from .conftest import plane_model


def test_solvers_answer_an_empty_batch_with_empty_results():
    model, _ = plane_model()
    empty = torch.zeros(0, 3, dtype=torch.float64)
    res = tm.geodesic(model, empty, empty, num_points=7)
    assert res.path.shape == (0, 7, 3) and res.path.dtype == torch.float64
    assert res.length.shape == res.converged.shape == res.iterations.shape == (0,)
    proj = tm.projection(model, empty)
    assert proj.q.shape == (0, 3) and proj.distance.shape == proj.converged.shape == (0,)
    assert tm.project(model, empty).shape == (0, 3)
    assert tm.manifold_distance(model, empty).shape == (0,)
    blocked = tm.geodesic(model, empty, empty, num_points=7,
                          obstacles=tm.Obstacles(points=torch.zeros(1, 3, dtype=torch.float64),
                                                 clearance=0.1))
    assert blocked.path.shape == (0, 7, 3) and blocked.clear.shape == (0,)
