"""Generating motions on a manifold learnt from demonstrations."""
import numpy as np
import pytest
import torch

import torchmanifold as tm
from torchmanifold.experiments.similarity import nearest_demo_dtw
from torchmanifold.planning.demonstration import DemonstrationPlanner
from torchmanifold.planning.steps import straight_line
from torchmanifold.planning.trajectory import path_length
from torchmanifold.planning.walk import HEAD_ON


def _fit(name, kernels):
    skill = tm.load_skill(name)
    data = skill.dataset(per_demo=100)
    model = tm.fit_manifold(data, d=1, num_kernels=kernels, seed=0, radius=1e-6 * skill.extent)
    return skill, data, model


@pytest.fixture(scope="module")
def angle():
    return _fit("lasa:Angle", 5)


@pytest.fixture(scope="module")
def snake():
    return _fit("lasa:Snake", 20)


def square(skill, size):
    off = torch.tensor([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=torch.float64)
    return skill.starts[0] + size * skill.extent * off


def shape_error(skill, traj):
    """DTW distance to the nearest demonstration, relative to the extent."""
    return nearest_demo_dtw(np.asarray(traj), skill.resampled(100).numpy()) / skill.extent


def test_walk_reaches_the_goal_like_the_demonstrations(angle):
    skill, data, model = angle
    planner = DemonstrationPlanner(model, data)
    assert planner.settings.method == "walk"
    starts = square(skill, 0.02)
    gen = planner.from_start(starts, skill.goal)
    assert gen.trajectory.shape == (9, 51, 2)
    assert torch.equal(gen.trajectory[:, 0], starts)
    assert torch.equal(gen.trajectory[:, -1], skill.goal.expand(9, 2))
    assert torch.equal(gen.trajectory[:, 1], gen.projected)
    assert bool((gen.projection_distance <= 0.03 * skill.extent).all())
    assert bool(gen.converged.all())
    # about one step of ℓ per demonstration sample (100 per demonstration)
    assert bool(((gen.iterations > 80) & (gen.iterations < 130)).all())
    assert shape_error(skill, gen.trajectory).max() < 0.04     # the demonstrations are 0.037 apart
    assert gen.manifold_error.max() < 0.3                       # the segments follow the field


def test_walk_projects_starts_from_their_nearest_training_state(snake):
    """The walk's start projection is §IV-C's update from the nearest training state, one
    iteration: on that state's tangent line, and close to the iterated tm.projection."""
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data)
    starts = square(skill, 0.02)
    gen = planner.from_start(starts, skill.goal)
    a = model.anchors[torch.cdist(starts, model.anchors).argmin(1)]
    u = model(a).detach()[..., 0]
    u = u / u.norm(dim=1, keepdim=True)
    off = gen.projected - a
    assert torch.allclose(off, u * (off * u).sum(1, keepdim=True), atol=1e-12)   # on the line
    assert torch.allclose(gen.projection_distance, (starts - gen.projected).norm(dim=1))
    full = tm.projection(model, starts, start=a).q
    assert float((full - gen.projected).norm(dim=1).max()) < 0.2 * model.mean_edge_length
    # the replay planner keeps the iterated projection
    graph = DemonstrationPlanner(model, data, method="graph").from_start(starts, skill.goal)
    assert float((graph.projected - full).norm(dim=1).max()) < 1e-3 * model.mean_edge_length


def test_walk_follows_a_winding_shape(snake):
    """Snake winds away from its goal and back twice: a straight shortcut (what Algorithm 1's
    goal-directed steps and the geodesic's length term pull towards) is far from it, the walk
    is close to it and as long as the demonstrations."""
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data)
    starts = square(skill, 0.02)
    gen = planner.from_start(starts, skill.goal)
    assert bool(gen.converged.all())
    assert torch.equal(gen.trajectory[:, -1], skill.goal.expand(9, 2))
    walk = shape_error(skill, gen.trajectory)
    shortcut = shape_error(skill, straight_line(gen.projected, skill.goal.expand(9, 2), 50))
    assert walk.max() < 0.03 and shortcut.min() > 0.1      # success needs < 0.05
    demo_length = path_length(skill.resampled(100)).mean()
    assert bool((path_length(gen.trajectory) > 0.9 * demo_length).all())
    assert bool((path_length(gen.trajectory) < 1.2 * demo_length).all())


def test_walk_keeps_its_heading_where_a_demonstration_loops_back():
    """One Saeghe demonstration loops back through the others the other way: oriented by the
    nearest training state alone the walk turns round there and shuttles to the step cap."""
    skill, data, model = _fit("lasa:Saeghe", 20)
    gen = DemonstrationPlanner(model, data).from_start(square(skill, 0.004), skill.goal)
    assert torch.equal(gen.trajectory[:, -1], skill.goal.expand(9, 2))
    assert bool((gen.iterations < 200).all())           # ~100 steps, not the cap (~300)
    assert shape_error(skill, gen.trajectory).max() < 0.05


def test_walk_batched_equals_one_by_one(snake):
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data)
    starts = square(skill, 0.004)[[0, 4, 8]]
    both = planner.from_start(starts, skill.goal)
    for b in range(3):
        one = planner.from_start(starts[b:b + 1], skill.goal)
        assert torch.allclose(both.trajectory[b], one.trajectory[0], atol=1e-9)
        assert int(both.iterations[b]) == int(one.iterations[0])


def test_new_goals_end_at_the_goal(snake):
    skill, data, model = snake
    planner = DemonstrationPlanner(model, data)
    goals = skill.goal + 0.02 * skill.extent * torch.tensor([[1.0, 0.0], [0.0, -1.0]],
                                                            dtype=torch.float64)
    gen = planner.to_goal(skill.starts[0], goals)
    assert torch.equal(gen.trajectory[:, -1], goals)
    assert torch.equal(gen.trajectory[:, 0], skill.starts[0].expand(2, 2))
    assert torch.equal(gen.geodesic[:, -1], gen.projected)      # the walk arrived
    assert shape_error(skill, gen.trajectory).max() < 0.03


def test_walk_that_cannot_arrive_stops_safely_and_says_why(angle):
    skill, data, model = angle
    # the goal is the demonstrations' *start*: the oriented walk moves away from it and slides
    # off the data along the tangent line at the demonstrations' end
    planner = DemonstrationPlanner(model, data, step_cap=1.0, recover=False)
    gen = planner.to_goal(skill.goal, skill.starts[0][None])
    assert not bool(gen.converged.any())
    assert gen.reason == ["left the support"] and gen.status.tolist() == [1]
    assert not torch.allclose(gen.geodesic[0, -1], gen.projected[0])
    # its safe state: inside the support (3 ℓ of the training states)
    support = 3.0 * model.mean_edge_length
    assert float(torch.cdist(gen.geodesic[0], data.q).amin(1).max()) <= support
    # recovered (the default): the same walk continues along the demonstrations and arrives
    rec = DemonstrationPlanner(model, data, step_cap=1.0).to_goal(skill.goal,
                                                                 skill.starts[0][None])
    assert bool(rec.converged.all()) and rec.reason == ["left the support"]
    assert torch.equal(rec.geodesic[0, -1], rec.projected[0])
    assert float(torch.cdist(rec.geodesic[0], data.q).amin(1).max()) <= support
    # a walk that arrives says so
    ok = DemonstrationPlanner(model, data).from_start(skill.starts[:2], skill.goal)
    assert ok.reason == ["arrived", "arrived"] and ok.status.tolist() == [0, 0]


def test_graph_replay_and_its_optimisation(angle):
    skill, data, model = angle
    replay = DemonstrationPlanner(model, data, method="graph").from_start(square(skill, 0.02),
                                                                          skill.goal)
    assert torch.allclose(replay.trajectory[:, -1], skill.goal.expand(9, 2))
    assert shape_error(skill, replay.trajectory).max() < 0.04
    planner = DemonstrationPlanner(model, data, method="graph", max_iter=50)
    starts = square(skill, 0.004)[:3]
    both = planner.from_start(starts, skill.goal)
    one = planner.from_start(starts[1:2], skill.goal)
    assert torch.allclose(both.trajectory[1], one.trajectory[0], atol=1e-9)
    assert both.manifold_error.max() < 0.1
    assert shape_error(skill, both.trajectory).max() < 0.05


def test_bad_input(angle):
    skill, data, model = angle
    planner = DemonstrationPlanner(model, data)
    with pytest.raises(ValueError, match="start: expected shape"):
        planner.from_start(torch.zeros(2, 3, dtype=torch.float64), skill.goal)
    with pytest.raises(ValueError, match="start: expected finite"):
        planner.from_start(torch.full((1, 2), float("nan"), dtype=torch.float64), skill.goal)
    with pytest.raises(ValueError, match="start: expected 3 states like goal"):
        planner.to_goal(skill.starts[:2], torch.zeros(3, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="data: expected the training data"):
        DemonstrationPlanner(model, skill.dataset(per_demo=50))
    with pytest.raises(ValueError, match="trust"):
        DemonstrationPlanner(model, data, trust=0.0)
    with pytest.raises(ValueError, match="num_points"):
        DemonstrationPlanner(model, data, num_points=2)
    with pytest.raises(ValueError, match="method"):
        DemonstrationPlanner(model, data, method="replay")
    with pytest.raises(ValueError, match="step"):
        DemonstrationPlanner(model, data, step=1.5)


def test_motions_are_timed_from_the_demonstrated_speed(angle):
    skill, data, model = angle
    speed = skill.speeds(100)
    assert speed.shape == (len(data),) and bool((speed >= 0).all())
    planner = DemonstrationPlanner(model, data, speed=speed)
    gen = planner.from_start(square(skill, 0.02)[:3], skill.goal)
    timed = gen.timed
    assert torch.equal(timed.path, gen.trajectory)
    # each segment takes its length over the speed at the training state nearest its middle
    mid = 0.5 * (gen.trajectory[:, 1:] + gen.trajectory[:, :-1])
    v = speed[torch.cdist(mid, data.q[None].expand(3, -1, -1)).argmin(-1)]
    v = v.clamp_min(0.05 * float(speed.median()))
    seg = (gen.trajectory[:, 1:] - gen.trajectory[:, :-1]).norm(dim=-1)
    assert torch.allclose(timed.times[:, 1:] - timed.times[:, :-1], seg / v + 1e-9)
    assert torch.allclose(timed.times[:, 0], torch.zeros(3, dtype=torch.float64))
    # about as long as a demonstration (1000 samples every dt)
    demo = skill.dt * (skill.demonstrations.shape[1] - 1)
    assert bool(((timed.duration > 0.5 * demo) & (timed.duration < 2.0 * demo)).all())
    assert DemonstrationPlanner(model, data).from_start(skill.starts[:1], skill.goal).timed is None
    with pytest.raises(ValueError, match="speed"):
        DemonstrationPlanner(model, data, speed=speed[:-1])
    with pytest.raises(ValueError, match="support"):
        DemonstrationPlanner(model, data, support=0.0)


def test_blended_motions_start_at_the_start_and_arrive(angle):
    skill, data, model = angle
    planner = DemonstrationPlanner(model, data, blend=0.5)
    starts = square(skill, 0.02)[::2]                                           # 5 starts
    gen = planner.from_start(starts, skill.goal)
    assert torch.allclose(gen.geodesic[:, 0], starts) and torch.equal(gen.trajectory[:, 0], starts)
    assert torch.allclose(gen.trajectory[:, -1], skill.goal.expand(5, 2))
    assert bool(gen.converged.all()) and gen.reason == ["arrived"] * 5
    assert shape_error(skill, gen.trajectory).max() < 0.03
    # batched equals one by one
    one = torch.cat([planner.from_start(s[None], skill.goal).trajectory for s in starts])
    assert torch.allclose(one, gen.trajectory, atol=1e-9)
    # a start on a demonstration: its weight is that demonstration's walk (the others are
    # farther than many widths), so the motion is the plain planner's from that start
    plain = DemonstrationPlanner(model, data).from_start(skill.starts[:1], skill.goal)
    on = planner.from_start(skill.starts[:1], skill.goal)
    far = torch.cdist(skill.starts[:1], skill.starts[1:]).min() / (0.5 * planner.spread)
    if far > 4:
        assert torch.allclose(on.trajectory[:, 1:], plain.geodesic, atol=1e-6)
    with pytest.raises(ValueError, match="blend"):
        DemonstrationPlanner(model, data, blend=-1.0)


def _parallel(h, per=41):
    """Two straight demonstrations from x = 10 to x = 0, at y = 0 and y = h, and the model
    fitted on them."""
    x = torch.linspace(10.0, 0.0, per, dtype=torch.float64)
    demos = torch.stack([torch.stack([x, torch.full_like(x, y)], 1) for y in (0.0, h)])
    skill = tm.DemonstrationSkill(demos, name="parallel")
    data = skill.dataset(per_demo=per)
    return data, tm.fit_manifold(data, d=1, num_kernels=5, seed=0, radius=1e-6)


def test_blend_interpolates_two_parallel_demonstrations():
    """A start midway between two parallel demonstrations: equal weights, and the walks kept to
    their demonstration (y = 0 and y = h), so the blended motion is the midline y = h/2, while a
    start on one demonstration follows that one."""
    h = 0.1                       # closer than the samples: the learnt tangents are along x
    data, model = _parallel(h)
    planner = DemonstrationPlanner(model, data, blend=1.0)
    # the spread: every state is h from the other demonstration's nearest state
    assert planner.spread == pytest.approx(h)
    goal = torch.tensor([0.0, 0.5 * h], dtype=torch.float64)
    gen = planner.from_start(torch.tensor([[10.0, 0.5 * h]], dtype=torch.float64), goal)
    assert torch.allclose(gen.trajectory[0, :, 1], torch.full((51,), 0.5 * h,
                                                              dtype=torch.float64), atol=1e-9)
    xs = gen.trajectory[0, :, 0]
    assert bool((xs[1:] <= xs[:-1] + 1e-9).all()) and float(xs[-1]) == pytest.approx(0.0)
    assert gen.projected[0].tolist() == pytest.approx([10.0, 0.5 * h])
    # batched equals one by one, starts between and beside the demonstrations
    starts = torch.tensor([[10.0, 0.02], [9.0, 0.07], [10.0, 0.3]], dtype=torch.float64)
    both = planner.from_start(starts, goal).trajectory
    one = torch.cat([planner.from_start(s[None], goal).trajectory for s in starts])
    assert torch.allclose(both, one, atol=1e-9)


def test_walk_kept_to_its_demonstration():
    """Two parallel demonstrations closer than ℓ: a free walk projects from whichever training
    state is nearest, a walk with ``own`` only from its demonstration's, so it stays on it."""
    data, model = _parallel(0.1)
    planner = DemonstrationPlanner(model, data)
    assert 0.1 < model.mean_edge_length
    start = torch.tensor([[10.0, 0.0], [10.0, 0.1]], dtype=torch.float64)
    target = torch.tensor([[0.0, 0.0], [0.0, 0.1]], dtype=torch.float64)
    path, converged, _, status = planner.walk(start, target, own=torch.tensor([0, 1]))
    assert bool(converged.all()) and status.tolist() == [0, 0]
    assert torch.allclose(path[0, :, 1], torch.zeros(50, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(path[1, :, 1], torch.full((50,), 0.1, dtype=torch.float64), atol=1e-9)


def test_walk_kept_to_its_demonstration_follows_it_where_the_field_is_off():
    """LASA Angle (K = 20, all 7 demonstrations): near the corner of demonstration 7 the learnt
    tangent is about 80° off that demonstration's direction. A walk kept to it cannot hop to a
    demonstration the field fits better; stepping along H(q) it stalled there at the support
    limit ("oscillation"). It now steps and projects along the demonstration's own direction
    where the two are more than arccos HEAD_ON apart, and arrives."""
    skill, data, model = _fit("lasa:Angle", 20)
    planner = DemonstrationPlanner(model, data)
    ids = planner._demo_ids
    seven = data.q[ids == 6]
    u = planner._anchor_tangents[ids == 6]
    m = planner._directions()[ids == 6]
    cos = (u * m).sum(1)
    assert float(cos.min()) < 0.2 and bool((cos < HEAD_ON).any())
    own, off = planner._own_tangents()[ids == 6], cos < HEAD_ON
    assert torch.equal(own[~off], u[~off]) and torch.equal(own[off], m[off])
    start, goal = seven[:1], skill.goal[None]
    path, converged, steps, status = planner.walk(start, goal, own=torch.tensor([6]))
    assert status.tolist() == [0] and bool(converged.all())
    assert torch.equal(path[0, 0], start[0]) and torch.equal(path[0, -1], goal[0])
    # along demonstration 7 all the way: within a step of its polyline's states
    assert float(torch.cdist(path[0], seven).amin(1).max()) < 1.5 * model.mean_edge_length
    # every blended motion from the demonstrations' starts arrives, none with a failed walk
    gen = DemonstrationPlanner(model, data, blend=1.0).from_start(skill.starts, skill.goal)
    assert gen.reason == ["arrived"] * 7 and bool(gen.converged.all())
    # the free walk (own=None) is the learnt field's, as before: it does not use those tables
    free = planner.walk(start, goal)
    assert free[3].tolist() == [0] and ("walk_own", "cpu") in planner._cache


def test_demonstrated_speeds_at_the_resampled_points():
    """x = t²/2 sampled every dt: central differences give the speed t exactly inside; at the
    points evenly spaced by arc length s the speed is √(2 s), linear between samples."""
    dt = 0.01
    t = torch.arange(201, dtype=torch.float64) * dt
    demo = torch.stack([0.5 * t * t, torch.zeros_like(t)], -1)
    skill = tm.DemonstrationSkill(torch.stack([demo, 2.0 * demo]), dt=dt)
    raw = skill.speeds()
    assert torch.allclose(raw[1:200], t[1:200]) and torch.allclose(raw[201:], 2 * torch.cat(
        [torch.tensor([0.5 * dt], dtype=torch.float64), t[1:200], t[-1:] - 0.5 * dt]))
    speed = skill.speeds(11).reshape(2, 11)
    s = torch.linspace(0.0, 0.5 * 2.0 ** 2, 11, dtype=torch.float64)
    assert torch.allclose(speed[0, 1:-1], (2 * s[1:-1]).sqrt(), atol=dt)
    assert torch.allclose(speed[1, 1:-1], 2 * (2 * s[1:-1]).sqrt(), atol=2 * dt)
    with pytest.raises(ValueError, match="per_demo"):
        skill.speeds(1)
