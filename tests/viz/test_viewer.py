"""The viewer's scene (fast tier, no browser): the nodes added for the robot's links, the
baseline ghost, traces, obstacles, data and rollouts; the poses are the library's forward
kinematics; the frame slider runs over the T waypoints; recordings are written."""
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import torchmanifold as tm
from torchmanifold.viz.geometry import link_poses

from .conftest import sweep

pytest.importorskip("viser", reason="the viz extra is not installed (pip install -e \".[viz]\")")


def _pose(handle) -> np.ndarray:
    from viser import transforms as vtf

    T = np.eye(4)
    T[:3, :3] = vtf.SO3(np.asarray(handle.wxyz)).as_matrix()
    T[:3, 3] = handle.position
    return T


def test_scene_of_a_plan(arm3, viewer_of):
    paths = sweep(arm3, b=2, t=7)
    v = viewer_of(arm3).show_path(paths)
    nodes = set(v.nodes)
    for link in ("link1", "link2", "link3"):          # a capsule per link, a ghost of each
        assert f"/robot/{link}" in nodes and f"/ghost/{link}" in nodes
    assert sum(n.startswith("/robot/") and "/part" in n for n in nodes) == 3
    for i in range(2):
        assert {f"/traces/geodesic/{i}/path", f"/traces/geodesic/{i}/baseline"} <= nodes
    assert (v.frame_slider.min, v.frame_slider.max) == (0, 6)       # T = 7 waypoints
    assert v.motions["geodesic"].num_queries == 2
    # the drawn links are where the library's forward kinematics puts them
    v.set_frame(4, query=1)
    want = link_poses(arm3, paths[1, 4:5], ["link3"])[0, 0]
    np.testing.assert_allclose(_pose(v.server.scene.get_handle_by_name("/robot/link3")), want,
                               atol=1e-5)
    # the ghost follows the joint-space straight line (= the path here: paths are straight)
    np.testing.assert_allclose(_pose(v.server.scene.get_handle_by_name("/ghost/link3")), want,
                               atol=1e-5)
    # only the selected query's trace is visible
    assert v.server.scene.get_handle_by_name("/traces/geodesic/1").visible
    assert not v.server.scene.get_handle_by_name("/traces/geodesic/0").visible


def test_tip_trace_is_the_tip_path(arm3, viewer_of):
    paths = sweep(arm3, b=1, t=5)
    v = viewer_of(arm3).show_path(paths, baseline=None)
    seg = np.asarray(v.server.scene.get_handle_by_name("/traces/geodesic/0/path").points)
    tips = arm3.position(paths[0]).numpy()
    np.testing.assert_allclose(seg[:, 0], tips[:-1], atol=1e-5)
    np.testing.assert_allclose(seg[:, 1], tips[1:], atol=1e-5)
    assert "/traces/geodesic/0/baseline" not in v.nodes


def test_geodesic_result_with_initial_baseline(arm3, viewer_of):
    paths = sweep(arm3, b=2, t=6)
    bent = paths.clone()
    bent[:, 1:-1, 0] += 0.2
    res = SimpleNamespace(path=paths, initial=bent, converged=torch.tensor([True, False]))
    v = viewer_of(arm3).show_path(res, baseline="initial")
    m = v.motions["geodesic"]
    np.testing.assert_allclose(m.baseline, bent.numpy())
    assert m.labels == ("query 0", "query 1 (not converged)")
    with pytest.raises(ValueError, match="baseline"):
        v.show_path(paths, baseline="unconstrained")
    with pytest.raises(ValueError, match="D=3"):
        v.show_path(torch.zeros(2, 5, 4))


def test_oracle_baseline_is_the_optimum_at_each_waypoint(arm3, viewer_of):
    """baseline="oracle": the ghost is the oracle's optimum for each waypoint's task point
    (on the training data's own states: those states themselves, to solver tolerance)."""
    skill = tm.load_skill("arm3_min_norm")
    data = skill.dataset(100, seed=0, progress=False)
    paths = data.q[:12].reshape(2, 6, 3)
    v = viewer_of(arm3).show_path(paths, baseline="oracle", skill=skill)
    m = v.motions["geodesic"]
    assert m.baseline.shape == (2, 6, 3) and m.baseline_name.startswith("the oracle's")
    np.testing.assert_allclose(m.baseline, paths.numpy(), atol=1e-5)
    off = paths.clone()
    off[:, :, 1] += 0.05                                  # off the optima: the ghost is not
    m = v.show_path(off, baseline="oracle", skill=skill, name="off").motions["off"]
    tips = skill.task(torch.as_tensor(m.baseline.reshape(-1, 3)))
    torch.testing.assert_close(tips, skill.task(off.reshape(-1, 3)), atol=1e-6, rtol=0)
    assert float(np.abs(m.baseline - off.numpy()).max()) > 1e-3
    with pytest.raises(ValueError, match="skill="):
        v.show_path(paths, baseline="oracle")


def test_sphere_and_box_obstacles_with_clearance(arm3, viewer_of):
    skill = tm.load_skill("arm3_min_norm")
    obs = tm.Obstacles(shapes=[tm.Sphere([0.3, 0.45], 0.08), tm.Box([0.6, 0.0], [0.05, 0.1])],
                       task=skill, mode="fk", clearance=0.03)
    v = viewer_of(arm3).show_path(sweep(arm3)).show_obstacles(obs)
    nodes = set(v.nodes)
    assert {"/obstacles/sphere0", "/obstacles/sphere0_clearance", "/obstacles/box1",
            "/obstacles/box1_clearance"} <= nodes
    disc = v.server.scene.get_handle_by_name("/obstacles/sphere0")
    r = np.linalg.norm(np.asarray(disc.vertices)[:, :2] - [0.3, 0.45], axis=1)
    assert r.max() == pytest.approx(0.08, abs=1e-6)            # a disc of the task's plane
    shell = v.server.scene.get_handle_by_name("/obstacles/sphere0_clearance")
    r = np.linalg.norm(np.asarray(shell.vertices)[:, :2] - [0.3, 0.45], axis=1)
    assert r.max() == pytest.approx(0.11, abs=1e-6)            # radius + clearance
    box = np.asarray(v.server.scene.get_handle_by_name("/obstacles/box1").vertices)
    np.testing.assert_allclose(box[:, :2].min(0), [0.55, -0.1], atol=1e-6)
    np.testing.assert_allclose(box[:, :2].max(0), [0.65, 0.1], atol=1e-6)


def test_per_query_spheres_follow_the_query(arm3, viewer_of):
    skill = tm.load_skill("arm3_min_norm")
    centres = torch.tensor([[0.3, 0.4], [0.5, 0.1]], dtype=torch.float64)
    obs = tm.Obstacles(shapes=[tm.Sphere(centres, 0.05)], task=skill, mode="fk")
    v = viewer_of(arm3).show_path(sweep(arm3)).show_obstacles(obs)
    for q in (0, 1):
        v.set_frame(0, query=q)
        verts = np.asarray(v.server.scene.get_handle_by_name("/obstacles/sphere0").vertices)
        np.testing.assert_allclose(verts[:, :2].mean(0), centres[q].numpy(), atol=1e-6)


def test_state_space_obstacle_points(arm3, viewer_of):
    pts = sweep(arm3, b=1, t=4)[0]
    v = viewer_of(arm3).show_obstacles(tm.Obstacles(points=pts))
    cloud = v.server.scene.get_handle_by_name("/obstacles/points")
    np.testing.assert_allclose(np.asarray(cloud.points), arm3.position(pts).numpy(), atol=1e-5)


def test_training_data_as_tip_cloud(arm3, viewer_of):
    q = sweep(arm3, b=1, t=30)[0]
    data = tm.SkillData(q=q, x=arm3.position(q)[:, :2], traj=torch.arange(30),
                        cost=torch.linspace(0, 1, 30, dtype=torch.float64))
    v = viewer_of(arm3).show_data(data)
    cloud = v.server.scene.get_handle_by_name("/data/tips")
    np.testing.assert_allclose(np.asarray(cloud.points, np.float64), arm3.position(q).numpy(),
                               atol=1e-5)
    colors = np.asarray(cloud.colors)
    assert colors[0].tolist() == [40, 80, 200] and colors[-1].tolist() == [250, 210, 40]
    with pytest.raises(ValueError, match="data"):
        v.show_data(torch.zeros(5, 4))


def _rollout(robot, s: int = 21, a: int = 5, e: int = 8):
    states = sweep(robot, b=2, t=s)
    pushed = states[:, e] + 0.1
    return SimpleNamespace(states=states, times=torch.linspace(0, 2, s), perturbed_index=a,
                           released_index=e, pushed=pushed, reached=torch.tensor([True, False]),
                           final_error=torch.tensor([0.001, 0.2]))


def test_moving_obstacles_move_with_the_slider(arm3, viewer_of):
    """A callable t -> Obstacles (a moving sphere, as a controller takes it) is drawn at each
    frame's recorded time."""
    skill = tm.load_skill("arm3_min_norm")

    def at(t: float):
        return tm.Obstacles(shapes=[tm.Sphere([0.2 + 0.1 * t, 0.45], 0.05)], task=skill,
                            mode="fk", clearance=0.02)

    v = viewer_of(arm3).show_rollout(_rollout(arm3), obstacles=at)        # times 0 … 2 s
    centres = []
    for frame in (0, 10, 20):
        v.set_frame(frame)
        sphere = [n for n in v.nodes if n.startswith("/obstacles/") and "clearance" not in n][0]
        verts = np.asarray(v.server.scene.get_handle_by_name(sphere).vertices)
        centres.append(verts[:, 0].mean())
    np.testing.assert_allclose(np.diff(centres), [0.1, 0.1], atol=1e-3)   # 0.1 m per second
    with pytest.raises(TypeError, match="obstacles"):
        v.show_obstacles(lambda t: "not obstacles")


def test_rollout_marks_the_push_and_the_recovery(arm3, viewer_of):
    from torchmanifold.viz.viewer import AFTER, BEFORE, PUSH

    ro = _rollout(arm3)
    v = viewer_of(arm3).show_path(sweep(arm3)).show_rollout(ro)
    assert v.frame_slider.max == 20 and v.motions["rollout"].push == (5, 8)
    assert {"/traces/rollout/0/push", "/traces/rollout/0/push_end"} <= set(v.nodes)
    colors = np.asarray(v.server.scene.get_handle_by_name("/traces/rollout/0/path").colors)
    assert colors[0, 0].tolist() == list(BEFORE)       # before the push
    assert colors[6, 0].tolist() == list(PUSH)         # while pushed
    assert colors[-1, 0].tolist() == list(AFTER)       # the recovery
    end = np.asarray(v.server.scene.get_handle_by_name("/traces/rollout/0/push_end").position)
    np.testing.assert_allclose(end, arm3.position(ro.pushed[:1])[0].numpy(), atol=1e-5)
    assert v.motions["rollout"].labels[1].startswith("trial 1 (not reached")
    v.set_frame(3, motion="geodesic")                 # the plan is still there
    assert v.frame_slider.max == 8
    with pytest.raises(TypeError, match="rollout_result"):
        v.show_rollout(sweep(arm3))


@pytest.mark.parametrize("suffix, head", [(".html", b"<"), (".viser", None)])
def test_record(arm3, viewer_of, tmp_path, suffix, head):
    v = viewer_of(arm3).show_path(sweep(arm3, b=2, t=5))
    path = v.record(tmp_path / f"plan{suffix}", fps=5)
    data = path.read_bytes()
    assert len(data) > 1000
    if suffix == ".html":
        assert b"__VISER_EMBED_DATA__" in data and data.lstrip()[:1] == head
    else:      # viser's format: the uncompressed size (8 bytes, little endian), then zstd
        assert int.from_bytes(data[:8], "little") > len(data) // 4
        assert data[8:12] == b"\x28\xb5\x2f\xfd"
    assert v.frame_slider.value == 0
    with pytest.raises(ValueError, match="path"):
        v.record(tmp_path / "plan.mp4")
    with pytest.raises(ValueError, match="queries"):
        v.record(tmp_path / "plan.html", queries=[5])


def test_port_and_url(arm3, viewer_of):
    from torchmanifold.viz import free_port

    port = free_port()
    v = viewer_of(arm3, port=port)
    assert v.url == f"http://127.0.0.1:{port}"
    for bad in (0, 70000, "80", True):
        with pytest.raises(ValueError, match="port"):
            viewer_of(arm3, port=bad)
    with pytest.raises(ValueError, match="robot"):
        viewer_of("arm3")


def test_kuka_and_mesh_robot(viewer_of, mesh_robot):
    from .conftest import MESH_URDF

    kuka = tm.load_robot("kuka")
    v = viewer_of(kuka).show_path(sweep(kuka, b=1, t=4))
    assert v.geometry.kind == "capsules" and v.frame_slider.max == 3
    assert sum("/part" in n for n in v.nodes if n.startswith("/robot/")) == len(v.geometry.parts)
    m = viewer_of(mesh_robot, urdf=MESH_URDF).show_path(sweep(mesh_robot, b=1, t=4))
    assert m.geometry.kind == "meshes"
    assert {"/robot/base/part0", "/robot/upper/part1", "/robot/fore/part2",
            "/robot/fore/part3"} <= set(m.nodes)
