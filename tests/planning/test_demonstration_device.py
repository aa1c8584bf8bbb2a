"""The demonstration planner's torch engine (what inputs off the CPU get): the same walks and
graph paths as the numpy/scipy engine, one host read per iteration, and on CUDA (skipped
without a GPU) the CPU's results."""
import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning import demonstration
from torchmanifold.planning.demonstration import DemonstrationPlanner

DEVICE_ATOL = 1e-9     # tests/conftest.py DEVICE_ATOL[float64]


@pytest.fixture(scope="module")
def snake():
    skill = tm.load_skill("lasa:Snake")
    data = skill.dataset(per_demo=100)
    model = tm.fit_manifold(data, d=1, num_kernels=20, seed=0, radius=1e-6 * skill.extent)
    return skill, data, model


def _starts(skill, size=0.01):
    off = torch.tensor([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=torch.float64)
    return skill.starts[0] + size * skill.extent * off


def _both(monkeypatch, fn):
    ref = fn()
    monkeypatch.setattr(demonstration, "CPU_ENGINE", "torch")
    got = fn()
    monkeypatch.setattr(demonstration, "CPU_ENGINE", "numpy")
    return ref, got


@pytest.mark.parametrize("method", ["walk", "graph"])
def test_torch_engine_equals_numpy(monkeypatch, snake, method):
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data, method=method, cross_weight=2.0)
    goals = skill.goal + 0.02 * skill.extent * torch.tensor([[1.0, 0.0], [0.0, -1.0]],
                                                            dtype=torch.float64)
    for call in (lambda: planner.from_start(_starts(skill), skill.goal),
                 lambda: planner.to_goal(skill.starts[0], goals)):
        ref, got = _both(monkeypatch, call)
        torch.testing.assert_close(got.trajectory, ref.trajectory, atol=1e-10, rtol=0)
        assert torch.equal(got.converged, ref.converged)
        assert torch.equal(got.iterations, ref.iterations)
    if method == "walk":
        assert int(ref.iterations.min()) > 20          # real walks, many steps


def test_torch_walk_that_cannot_arrive_equals_numpy(monkeypatch, snake):
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data, step_cap=1.0)
    ref, got = _both(monkeypatch, lambda: planner.to_goal(skill.goal, skill.starts[0][None]))
    assert not bool(ref.converged.any())
    # a walk of step_cap steps that drifts away: the engines' rounding (their row sums) grows
    # along it, to ~1e-11 of the extent
    torch.testing.assert_close(got.trajectory, ref.trajectory, atol=1e-10 * skill.extent, rtol=0)
    assert torch.equal(got.iterations, ref.iterations)


@pytest.mark.parametrize("method", ["walk", "graph"])
def test_torch_engine_reads_the_host_once_per_iteration(monkeypatch, host_syncs, snake, method):
    skill, data, model = snake
    monkeypatch.setattr(demonstration, "CPU_ENGINE", "torch")
    planner = DemonstrationPlanner(model, data, method=method)
    start, goal = _starts(skill)[:3], skill.goal.expand(3, 2).contiguous()
    planner.geodesics(start, goal)                      # build the cached tables
    with host_syncs() as s:
        if method == "walk":
            points, end, k = planner._walk_torch(start, goal, 400, planner.settings.step
                                                 * model.mean_edge_length,
                                                 model.mean_edge_length)
            steps = k
        else:
            anchors = planner._anchors
            from torchmanifold._ops import nearest
            i, j = nearest(start, anchors)[1], nearest(goal, anchors)[1]
            nodes = planner._graph_nodes_torch(i, j)
            steps = None
    if method == "walk":
        assert 20 < steps < 400 and s.total <= steps, (steps, s.counts)
    else:
        # Bellman–Ford rounds (<= N) and tree steps (the path's nodes): one read each, plus
        # torch.unique's
        assert s.total <= len(anchors) + nodes.shape[1] + 2, s.counts
        assert s.total < 3 * nodes.shape[1] + 10, s.counts     # not one per node of the graph


@pytest.mark.parametrize("method", ["walk", "graph"])
def test_device_inputs_get_the_cpus_motions(device, snake, method):
    if device.type == "cpu":
        pytest.skip("the CPU runs the numpy engine (test_torch_engine_equals_numpy)")
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data, method=method)
    ref = planner.from_start(_starts(skill), skill.goal)
    got = DemonstrationPlanner(model.to(device), data, method=method).from_start(
        _starts(skill).to(device), skill.goal.to(device))
    assert got.trajectory.device.type == device.type
    torch.testing.assert_close(got.trajectory.cpu(), ref.trajectory,
                               atol=DEVICE_ATOL, rtol=0)
    assert torch.equal(got.iterations.cpu(), ref.iterations)
