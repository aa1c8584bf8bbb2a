"""How robots are drawn: capsules along the links (arm3, KUKA, NAO without its meshes), the
URDF's visual meshes (the STL fixture), the viz extra kept optional."""
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

import torchmanifold as tm

from .conftest import MESH_URDF, sweep

pytest.importorskip("trimesh", reason="the viz extra is not installed (pip install -e \".[viz]\")")


def test_arm3_capsules_join_the_joints(arm3):
    from torchmanifold.viz import robot_geometry

    g = robot_geometry(arm3)
    assert g.kind == "capsules" and "no visuals" in g.reason
    assert g.links == ("link1", "link2", "link3")
    lengths = [float(np.linalg.norm(b - a)) for _, a, b in g.segments]
    np.testing.assert_allclose(lengths, [1 / 3] * 3, atol=1e-12)    # three links of 1/3 m
    assert g.radius == pytest.approx(0.035 * 1.0)                    # 3.5 % of the 1 m reach
    for part in g.parts:              # each capsule lies within radius of its segment
        _, a, b = next(s for s in g.segments if s[0] == part.link)
        v = part.vertices.astype(np.float64)
        t = np.clip((v - a) @ (b - a) / np.dot(b - a, b - a), 0, 1)
        d = np.linalg.norm(v - (a + t[:, None] * (b - a)), axis=1)
        assert d.max() <= g.radius * (1 + 1e-5) and d.max() >= 0.9 * g.radius


def test_kuka_capsules_reach_the_tip():
    from torchmanifold.viz import robot_geometry
    from torchmanifold.viz.geometry import link_poses

    kuka = tm.load_robot("kuka")
    g = robot_geometry(kuka)
    q = sweep(kuka, b=1, t=1)[0]
    T = dict(zip(g.links, link_poses(kuka, q, g.links)[0]))
    ends = [T[link][:3, :3] @ b + T[link][:3, 3] for link, _, b in g.segments]
    # some capsule ends at the flange: the drawn arm reaches the planner's tip
    tip = kuka.position(q)[0].numpy()
    assert min(np.linalg.norm(e - tip) for e in ends) < 1e-9


def test_nao_capsules_without_its_meshes(tmp_path, monkeypatch):
    pytest.importorskip("qibullet", reason="NAO needs the nao extra")
    from torchmanifold.viz import robot_geometry

    monkeypatch.setenv("HOME", str(tmp_path))       # no ~/.qibullet: the meshes are absent
    nao = tm.load_robot("nao")
    g = robot_geometry(nao)
    assert g.kind == "capsules" and "mesh files not found" in g.reason
    assert {"LThigh", "RTibia", "LBicep", "Head"} <= set(g.links)     # legs, arms and head
    with pytest.raises(ValueError, match="mode: 'meshes'"):
        robot_geometry(nao, mode="meshes")


def test_nao_meshes_are_looked_for_in_qibullets_resources(tmp_path, monkeypatch):
    pytest.importorskip("qibullet", reason="NAO needs the nao extra")
    import trimesh

    from torchmanifold.robots.registry import nao_urdf_path
    from torchmanifold.viz.visuals import default_mesh_dirs, find_mesh

    monkeypatch.setenv("HOME", str(tmp_path))
    res = tmp_path / ".qibullet" / "1.4.6" / "meshes" / "nao"
    res.mkdir(parents=True)
    trimesh.creation.box(extents=[0.1, 0.1, 0.1]).export(res / "HeadYaw.obj")
    dirs = default_mesh_dirs(nao_urdf_path())
    assert dirs == [tmp_path / ".qibullet" / "1.4.6"]
    assert find_mesh("meshes/nao/HeadYaw.obj", dirs) == res / "HeadYaw.obj"
    assert find_mesh("meshes/nao/HeadPitch.obj", dirs) is None


def test_mesh_fixture_loads(mesh_robot):
    from torchmanifold.viz import robot_geometry

    g = robot_geometry(mesh_robot, urdf=MESH_URDF)
    assert g.kind == "meshes" and [p.link for p in g.parts] == ["base", "upper", "fore", "fore"]
    base, upper, fore, cyl = g.parts
    np.testing.assert_allclose(base.vertices.min(0), [-0.1, -0.1, -0.1], atol=1e-6)
    np.testing.assert_allclose(base.vertices.max(0), [0.1, 0.1, 0.0], atol=1e-6)   # origin z
    np.testing.assert_allclose(upper.vertices.max(0) - upper.vertices.min(0), [0.4, 0.08, 0.08],
                               atol=1e-6)
    # package://boxes/meshes/link.stl found beside the URDF, scaled by (1, 0.8, 0.8)
    np.testing.assert_allclose(fore.vertices.max(0) - fore.vertices.min(0), [0.4, 0.064, 0.064],
                               atol=1e-6)
    assert base.color == (128, 128, 128) and upper.color == (230, 128, 26)
    # a URDF cylinder is along its z axis, here at x = 0.4
    radial = np.linalg.norm(cyl.vertices[:, :2] - [0.4, 0.0], axis=1)
    assert radial.max() == pytest.approx(0.03, abs=1e-6)
    np.testing.assert_allclose(np.ptp(cyl.vertices[:, 2]), 0.1, atol=1e-6)
    assert robot_geometry(mesh_robot, urdf=MESH_URDF, mode="capsules").kind == "capsules"
    # without the URDF file the robot has no known visuals: capsules
    assert robot_geometry(mesh_robot).kind == "capsules"


def test_missing_mesh_falls_back_to_capsules(mesh_robot, tmp_path):
    from torchmanifold.viz import robot_geometry

    urdf = tmp_path / "boxes.urdf"
    urdf.write_text(MESH_URDF.read_text())            # its meshes/ folder is not beside it
    g = robot_geometry(mesh_robot, urdf=urdf)
    assert g.kind == "capsules" and "2 of 4 mesh files not found" not in g.reason
    assert "3 of 4 mesh files not found" in g.reason
    g = robot_geometry(mesh_robot, urdf=urdf, mesh_dirs=[MESH_URDF.parent])
    assert g.kind == "meshes"


def test_bad_arguments(arm3, tmp_path):
    from torchmanifold.viz import robot_geometry

    with pytest.raises(ValueError, match="mode"):
        robot_geometry(arm3, mode="wire")
    with pytest.raises(ValueError, match="mode: 'meshes'"):
        robot_geometry(arm3, mode="meshes")
    with pytest.raises(ValueError, match="urdf"):
        robot_geometry(arm3, urdf=tmp_path / "none.urdf")
    with pytest.raises(ValueError, match="radius"):
        robot_geometry(arm3, radius=-1.0)


def test_missing_extra_names_the_install_line(arm3, monkeypatch):
    from torchmanifold._extras import MissingExtraError
    from torchmanifold.viz import Viewer

    for name in [m for m in sys.modules if m == "viser" or m.startswith("viser.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "viser", None)
    with pytest.raises(MissingExtraError) as info:
        Viewer(arm3)
    assert info.value.extra == "viz" and info.value.name == "viser"
    assert 'pip install -e ".[viz]"' in str(info.value)
    assert "pip install 'torchmanifold[viz]'" in str(info.value)


def test_import_torchmanifold_does_not_import_the_extra():
    code = textwrap.dedent("""
        import sys
        import torchmanifold, torchmanifold.viz
        bad = [m for m in ("viser", "yourdfpy", "trimesh", "imageio", "playwright")
               if m in sys.modules]
        print(bad)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_save_animation_gif(arm3, tmp_path):
    import imageio.v3 as iio

    from torchmanifold.viz import save_animation

    paths = sweep(arm3, b=2, t=6)
    out = save_animation(arm3, paths, tmp_path / "plan.gif", query=1, size=(160, 120))
    frames = iio.imread(out)
    assert frames.shape[:3] == (6, 120, 160)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5   # it moved
    assert frames[0].std() > 5                                                     # not blank
    ro = SimpleRollout(arm3)
    frames = iio.imread(save_animation(arm3, ro, tmp_path / "ro.gif", every=4, size=(96, 96)))
    assert frames.shape[0] == 6          # frames 0, 4, ..., 20 (the last always)
    for bad, match in [({"path": tmp_path / "a.png"}, "path"), ({"query": 2}, "query"),
                       ({"every": 0}, "every"), ({"fps": 0}, "fps"), ({"size": (10, 10)}, "size")]:
        kw = {"path": tmp_path / "a.gif", **bad}
        with pytest.raises(ValueError, match=match):
            save_animation(arm3, paths, kw.pop("path"), **kw)


def SimpleRollout(robot, s: int = 21):
    from types import SimpleNamespace

    states = sweep(robot, b=1, t=s)
    return SimpleNamespace(states=states, times=torch.linspace(0, 2, s), perturbed_index=5,
                           released_index=5, pushed=states[:, 5] + 0.2,
                           reached=torch.tensor([True]), final_error=torch.tensor([1e-3]))
