import math

import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning.trajectory import segment_lengths, timed_path


def arc(num: int, uneven: bool = False) -> torch.Tensor:
    """A quarter of the unit circle as a (1, num, 2) polyline."""
    t = torch.linspace(0, 1, num, dtype=torch.float64)
    if uneven:
        t = t ** 2
    phi = 0.5 * math.pi * t
    return torch.stack([phi.cos(), phi.sin()], -1)[None]


def test_resample_spaces_waypoints_evenly_and_keeps_the_ends():
    path = arc(400, uneven=True)
    out = tm.resample_path(path, 11)
    seg = segment_lengths(out)
    assert torch.allclose(seg, seg.mean(), rtol=1e-4)
    assert torch.equal(out[:, 0], path[:, 0]) and torch.equal(out[:, -1], path[:, -1])
    assert torch.allclose(tm.path_length(out), torch.tensor([2 * 10 * math.sin(math.pi / 40)],
                                                            dtype=torch.float64), rtol=1e-4)


def test_resample_handles_repeated_points_and_zero_length():
    path = torch.tensor([[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [3.0, 0.0]]],
                        dtype=torch.float64)
    out = tm.resample_path(path, 4)
    assert torch.allclose(out[0, :, 0], torch.tensor([0.0, 1.0, 2.0, 3.0], dtype=torch.float64))
    still = torch.ones(2, 5, 3, dtype=torch.float64)
    assert torch.equal(tm.resample_path(still, 7), torch.ones(2, 7, 3, dtype=torch.float64))


def test_time_parameterisation_starts_and_ends_at_rest():
    path = tm.resample_path(arc(200), 50)
    traj = tm.time_parameterise(path, 2.0)
    q0, v0 = traj.at(0.0)
    q1, v1 = traj.at(2.0)
    assert torch.allclose(q0[:, 0], path[:, 0]) and torch.allclose(q1[:, 0], path[:, -1])
    assert float(v0.abs().max()) == 0.0 and float(v1.abs().max()) == 0.0
    times, states, vel = traj.sample(2001)
    # speeds integrate to the arc length; the mid-point speed is the minimum-jerk peak 15/8 L/T
    dt = 2.0 / 2000
    travelled = (vel.norm(dim=-1)[:, 1:] + vel.norm(dim=-1)[:, :-1]).sum(-1) * dt / 2
    assert torch.allclose(travelled, traj.length, rtol=1e-3)
    assert torch.allclose(vel[0, 1000].norm(), 15 / 8 * traj.length[0] / 2.0, rtol=1e-3)
    # positions move monotonically forward along the path
    assert bool((segment_lengths(states) >= 0).all())
    s_along = (states[0] - path[0, 0]).norm(dim=-1)
    assert bool((s_along[1:] >= s_along[:-1] - 1e-12).all())


def test_time_parameterisation_per_query_durations_and_bad_input():
    path = torch.stack([tm.resample_path(arc(50), 10)[0], 2 * tm.resample_path(arc(50), 10)[0]])
    traj = tm.time_parameterise(path, torch.tensor([1.0, 4.0], dtype=torch.float64))
    q, _ = traj.at(torch.tensor([0.5, 2.0], dtype=torch.float64))
    mid = tm.resample_path(path, 3)[:, 1]
    assert torch.allclose(q[:, 0], mid, atol=1e-2)
    with pytest.raises(ValueError, match="duration"):
        tm.time_parameterise(path, 0.0)
    with pytest.raises(ValueError, match="duration"):
        tm.time_parameterise(path, torch.ones(3, dtype=torch.float64))
    with pytest.raises(ValueError, match="path"):
        tm.time_parameterise(path[:, :1], 1.0)
    with pytest.raises(ValueError, match="num_points"):
        tm.resample_path(path, 1)
    with pytest.raises(ValueError, match="t: expected"):
        traj.at(torch.ones(3, dtype=torch.float64))


def test_path_length_is_the_polyline_length_and_checks_its_input():
    path = torch.tensor([[[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]]], dtype=torch.float64)
    assert tm.path_length(path).tolist() == [6.0]
    assert tm.path_length(path[:, :1]).tolist() == [0.0]
    for bad in (path[0], path.int(), [[[0.0, 0.0]]]):
        with pytest.raises(ValueError, match="path: expected a float32 or float64 tensor"):
            tm.path_length(bad)


def test_timed_path_is_linear_in_time_between_its_sample_times():
    path = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]]], dtype=torch.float64)
    traj = timed_path(path, torch.tensor([[0.0, 1.0, 3.0]],
                                                                dtype=torch.float64))
    assert traj.duration.tolist() == [3.0] and traj.host_duration is None
    t = torch.tensor([[-1.0, 0.5, 1.0, 2.0, 3.0, 4.0]], dtype=torch.float64)
    ref, vel = traj.at(t)
    assert torch.allclose(ref[0], torch.tensor([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.0, 1.0],
                                                [1.0, 2.0], [1.0, 2.0]], dtype=torch.float64))
    # 1 unit/s along x on [0, 1), 1 unit/s along y on [1, 3), at rest outside (0, 3)
    assert torch.allclose(vel[0], torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0],
                                                [0.0, 0.0], [0.0, 0.0]], dtype=torch.float64))
    state, velocity = traj.state_at(2.0)
    assert state.tolist() == [[1.0, 1.0]] and velocity.tolist() == [[0.0, 1.0]]
    times, states, _ = traj.sample(4)
    assert torch.allclose(times, torch.tensor([[0.0, 1.0, 2.0, 3.0]], dtype=torch.float64))
    assert torch.allclose(states[0, 1], path[0, 1])


@pytest.mark.parametrize("times", [[[0.5, 1.0, 2.0]], [[0.0, 2.0, 1.0]], [[0.0, 0.0, 0.0]],
                                   [[0.0, 1.0]], [[0.0, float("nan"), 1.0]]])
def test_timed_path_rejects_bad_times(times):
    path = torch.zeros(1, 3, 2, dtype=torch.float64)
    with pytest.raises(ValueError, match="times"):
        timed_path(path, torch.tensor(times, dtype=torch.float64))
