"""err_M along faces of the joint-limit box where several joints are held at once."""
import torch

import torchmanifold as tm
from torchmanifold.manifold.limits import JointLimits
from torchmanifold.planning import steps
from torchmanifold.planning.frames import TangentField, tangent_frames


def field_and_limits():
    g = torch.Generator().manual_seed(0)
    dim, d, k = 3, 2, 12
    centres = torch.randn(k, dim, generator=g, dtype=torch.float64)
    theta = torch.randn(dim, d, k, generator=g, dtype=torch.float64)
    anchors = torch.randn(20, dim, generator=g, dtype=torch.float64)
    model = tm.TangentSpaceModel(centres, 1.5, d, anchors, theta=theta, mean_edge_length=0.2)
    ones = torch.ones(dim, dtype=torch.float64)
    return TangentField(model, torch.float64, torch.device("cpu")), JointLimits(-ones, ones, 1e-9)


def edge_path(t: int = 6) -> torch.Tensor:
    """Interior waypoints on the box's edge q0 = q1 = 1 (two joints held), running along q2."""
    path = torch.zeros(1, t, 3, dtype=torch.float64)
    path[0, :, 2] = torch.linspace(-0.5, 0.5, t, dtype=torch.float64)
    path[0, 1:-1, :2] = 1.0
    path[0, [0, -1], :2] = 0.9
    return path


def test_err_m_step_along_an_edge_is_zero_not_nan():
    # along the edge the masked tangent space has one direction left for d = 2 (H's two rows of
    # the held joints are zeroed): every segment along it lies in it, the kinks carry no
    # residual, so err_M is 0 and so is its step (it came out NaN from the rank-deficient R)
    field, limits = field_and_limits()
    path = edge_path()
    assert float(steps.manifold_error(field, path, limits)[0]) < 1e-12        # was 0.41
    fix = steps.bounded_manifold_step(field, limits, path, tangent_frames(field, path[:, 1:-1]))
    assert bool(torch.isfinite(fix).all())
    assert float(fix.abs().max()) < 1e-12
    assert float(fix[..., :2].abs().max()) == 0.0                     # the held joints stay


def test_edge_query_leaves_its_batch_neighbours_as_they_are_alone():
    field, limits = field_and_limits()
    g = torch.Generator().manual_seed(3)
    inside = 0.3 * torch.randn(1, 6, 3, generator=g, dtype=torch.float64)   # no bound touched
    both = torch.cat([edge_path(), inside])
    fix_both = steps.bounded_manifold_step(field, limits, both, tangent_frames(field, both[:, 1:-1]))
    fix_alone = steps.bounded_manifold_step(field, limits, inside,
                                            tangent_frames(field, inside[:, 1:-1]))
    assert bool(torch.isfinite(fix_both).all())
    assert float(fix_alone.abs().max()) > 0
    assert torch.allclose(fix_both[1:], fix_alone, atol=1e-12, rtol=0)
