"""Tests of torchmanifold.robots: values against analytic kinematics, autograd, finite differences,
pytorch-kinematics' own full chain, and batched-vs-loop invariants."""
import math
import pickle
import re
import xml.etree.ElementTree as ET

import pytest
import torch

from torchmanifold.robots import Robot, available_robots, load_robot, rpy
from torchmanifold.robots.registry import NAO_FIXED_POSE, NAO_LEG_JOINTS, nao_urdf_path

DTYPES = [torch.float32, torch.float64]
TOL = {torch.float32: 2e-5, torch.float64: 1e-12}
L3 = 1.0 / 3.0


def rand_q(robot, n, dtype=torch.float64, seed=0, scale=0.8):
    """Random configurations inside the joint limits (scaled towards the middle)."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.lower, robot.upper
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * scale
    return (mid + half * (2 * torch.rand(n, robot.dof, generator=g, dtype=torch.float64) - 1)).to(dtype)


def rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        m = [[1, 0, 0], [0, c, -s], [0, s, c]]
    elif axis == "y":
        m = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    else:
        m = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    return torch.tensor(m, dtype=torch.float64)


def autograd_jac(fn, q):
    """(B, m, J) Jacobian of a per-sample function fn: (B, J) -> (B, m)."""
    J = torch.autograd.functional.jacobian(lambda x: fn(x).sum(0), q)    # (m, B, J)
    return J.permute(1, 0, 2)


def fd_angular(robot, q, frame=None, h=1e-6):
    """(B, 3, J) angular-velocity Jacobian from central differences of the rotation."""
    name = robot.tip if frame is None else frame
    R = robot.frame(q, name)[:, :3, :3]
    cols = []
    for i in range(robot.dof):
        e = torch.zeros_like(q)
        e[:, i] = h
        dR = (robot.frame(q + e, name)[:, :3, :3] - robot.frame(q - e, name)[:, :3, :3]) / (2 * h)
        W = dR @ R.transpose(-1, -2)                                        # skew(omega)
        cols.append(torch.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0],
                                 W[:, 1, 0] - W[:, 0, 1]], dim=-1) / 2)
    return torch.stack(cols, dim=-1)


@pytest.fixture(scope="module")
def arm3():
    return load_robot("arm3")


@pytest.fixture(scope="module")
def kuka():
    return load_robot("kuka")


@pytest.fixture(scope="module")
def nao():
    return load_robot("nao")


# ---------------------------------------------------------------------------------------------
# registry

def test_registry(arm3, kuka, nao):
    assert available_robots() == ["arm3", "kuka", "nao"]
    assert load_robot("arm3") is arm3
    assert (arm3.dof, kuka.dof, nao.dof) == (3, 7, 11)
    assert arm3.joint_names == ["joint1", "joint2", "joint3"]
    assert (arm3.root, arm3.tip, kuka.root, kuka.tip, nao.root, nao.tip) == \
        ("base", "tip", "base", "tip", "torso", "l_sole")
    with pytest.raises(ValueError, match="unknown robot 'pr2'.*arm3.*kuka.*nao"):
        load_robot("pr2")


def test_properties_are_copies(arm3):
    arm3.lower[0] = 5.0
    arm3.joint_names.append("x")
    assert arm3.lower[0].item() == pytest.approx(-math.pi)
    assert arm3.dof == 3


# ---------------------------------------------------------------------------------------------
# arm3

@pytest.mark.parametrize("dtype", DTYPES)
def test_arm3_fk_analytic(arm3, dtype):
    q = rand_q(arm3, 64, dtype, scale=1.0)
    T = arm3.fk(q)
    assert T.dtype == dtype and T.shape == (64, 4, 4)
    q1, q12, q123 = q[:, 0], q[:, 0] + q[:, 1], q.sum(1)
    x = L3 * (torch.cos(q1) + torch.cos(q12) + torch.cos(q123))
    y = L3 * (torch.sin(q1) + torch.sin(q12) + torch.sin(q123))
    tol = TOL[dtype]
    torch.testing.assert_close(arm3.position(q), torch.stack([x, y, torch.zeros_like(x)], -1), atol=tol, rtol=0)
    Rz = torch.stack([torch.stack([torch.cos(q123), -torch.sin(q123)], -1),
                      torch.stack([torch.sin(q123), torch.cos(q123)], -1)], -2)
    torch.testing.assert_close(T[:, :2, :2], Rz, atol=tol, rtol=0)
    torch.testing.assert_close(T[:, 3], torch.tensor([0, 0, 0, 1], dtype=dtype).expand(64, 4), atol=0, rtol=0)


def test_arm3_limits_and_mass(arm3):
    torch.testing.assert_close(arm3.lower, torch.full((3,), -math.pi, dtype=torch.float64))
    torch.testing.assert_close(arm3.upper, torch.full((3,), math.pi, dtype=torch.float64))
    assert arm3.total_mass == pytest.approx(3.0)
    q = torch.tensor([[0.0, 0.0, 0.0], [3.0, -3.0, 0.1], [3.2, 0.0, 0.0]], dtype=torch.float64)
    assert arm3.within_limits(q).tolist() == [True, True, False]


@pytest.mark.parametrize("dtype", DTYPES)
def test_arm3_com(arm3, dtype):
    torch.testing.assert_close(arm3.com(torch.zeros(2, 3, dtype=dtype)),
                               torch.tensor([[0.5, 0.0, 0.0]] * 2, dtype=dtype), atol=TOL[dtype], rtol=0)
    q = rand_q(arm3, 16, dtype, scale=1.0)
    c1, c12, c123 = torch.cos(q[:, 0]), torch.cos(q[:, :2].sum(1)), torch.cos(q.sum(1))
    s1, s12, s123 = torch.sin(q[:, 0]), torch.sin(q[:, :2].sum(1)), torch.sin(q.sum(1))
    x = L3 * (2.5 * c1 + 1.5 * c12 + 0.5 * c123) / 3
    y = L3 * (2.5 * s1 + 1.5 * s12 + 0.5 * s123) / 3
    torch.testing.assert_close(arm3.com(q), torch.stack([x, y, torch.zeros_like(x)], -1),
                               atol=TOL[dtype], rtol=0)


def test_arm3_second_derivatives(arm3):
    # standard autograd (not pytorch-kinematics' first-order analytical backward): d2x/dq1^2 = -x
    q = rand_q(arm3, 1, scale=1.0)[0]
    H = torch.autograd.functional.hessian(lambda v: arm3.position(v[None])[0, 0], q)
    assert H[0, 0].item() == pytest.approx(-arm3.position(q[None])[0, 0].item(), abs=1e-12)
    assert bool(torch.isfinite(H).all())


# ---------------------------------------------------------------------------------------------
# kuka

KUKA_CASES = [  # (q in degrees by joint index, tip position, tip rotation)
    ({}, (0.0, 0.0, 1.1785), torch.eye(3, dtype=torch.float64)),
    ({1: 90}, (0.868, 0.0, 0.3105), rot("y", math.pi / 2)),
    ({0: 90, 1: 90}, (0.0, 0.868, 0.3105), rot("z", math.pi / 2) @ rot("y", math.pi / 2)),
    ({3: 90}, (0.468, 0.0, 0.7105), rot("y", math.pi / 2)),
    ({1: 90, 3: -90}, (0.4, 0.0, 0.7785), torch.eye(3, dtype=torch.float64)),
    ({2: 90, 3: 90}, (0.0, 0.468, 0.7105), rot("z", math.pi / 2) @ rot("y", math.pi / 2)),
    ({5: 90}, (0.078, 0.0, 1.1005), rot("y", math.pi / 2)),
    ({6: 30}, (0.0, 0.0, 1.1785), rot("z", math.pi / 6)),
]


@pytest.mark.parametrize("dtype", DTYPES)
def test_kuka_known_configurations(kuka, dtype):
    q = torch.zeros(len(KUKA_CASES), 7, dtype=dtype)
    for b, (angles, _, _) in enumerate(KUKA_CASES):
        for j, deg in angles.items():
            q[b, j] = math.radians(deg)
    T = kuka.fk(q)
    tol = {torch.float32: 1e-6, torch.float64: 1e-14}[dtype]
    for b, (_, pos, R) in enumerate(KUKA_CASES):
        torch.testing.assert_close(T[b, :3, 3], torch.tensor(pos, dtype=dtype), atol=tol, rtol=0)
        torch.testing.assert_close(T[b, :3, :3], R.to(dtype), atol=tol, rtol=0)


def test_kuka_limits_and_mass(kuka):
    deg = torch.tensor([170, 120, 170, 120, 170, 120, 170], dtype=torch.float64)
    torch.testing.assert_close(kuka.upper, torch.deg2rad(deg))
    torch.testing.assert_close(kuka.lower, -torch.deg2rad(deg))
    assert 13.0 < kuka.total_mass < 17.0
    c = kuka.com(torch.zeros(1, 7, dtype=torch.float64))[0]
    assert abs(c[0]) < 1e-12 and abs(c[1]) < 1e-12 and 0.2 < c[2] < 0.8


def test_kuka_jacobian(kuka):
    q = rand_q(kuka, 5)
    J = kuka.jacobian(q)
    assert J.shape == (5, 6, 7)
    torch.testing.assert_close(J[:, :3], autograd_jac(kuka.position, q), atol=1e-12, rtol=0)
    torch.testing.assert_close(J[:, 3:], fd_angular(kuka, q), atol=1e-8, rtol=0)
    # the z axis of joint 1 is the base z axis at every configuration
    torch.testing.assert_close(J[:, 3:, 0], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(5, 3))


def test_kuka_jacobian_of_intermediate_frame(kuka):
    q = rand_q(kuka, 3, seed=1)
    J = kuka.jacobian(q, frame="link4")
    pos = lambda x: kuka.frame(x, "link4")[:, :3, 3]  # noqa: E731
    torch.testing.assert_close(J[:, :3], autograd_jac(pos, q), atol=1e-12, rtol=0)
    assert float(J[:, :, 4:].abs().max()) == 0.0        # joints beyond link4 do not move it
    torch.testing.assert_close(J[:, 3:], fd_angular(kuka, q, "link4"), atol=1e-8, rtol=0)


# ---------------------------------------------------------------------------------------------
# NAO

def test_nao_structure(nao):
    assert nao.joint_names == list(NAO_LEG_JOINTS)
    assert nao.ties == {"RHipYawPitch": ("LHipYawPitch", 1.0, 0.0)}
    fixed = nao.fixed_joint_positions
    for j, v in NAO_FIXED_POSE.items():
        assert fixed[j] == v
    # every constant joint sits inside its URDF limits
    root = ET.parse(nao_urdf_path()).getroot()
    for el in root.findall("joint"):
        lim = el.find("limit")
        if el.get("name") in fixed and lim is not None:
            assert float(lim.get("lower")) <= fixed[el.get("name")] <= float(lim.get("upper"))
    assert {"l_sole", "r_sole", "torso", "Head"} <= set(nao.link_names)


def test_nao_mass_and_com(nao):
    root = ET.parse(nao_urdf_path()).getroot()
    urdf_mass = sum(float(m.get("value")) for m in root.iter("mass"))
    assert nao.total_mass == pytest.approx(urdf_mass, rel=1e-12)
    assert 5.0 < nao.total_mass < 5.5
    q = torch.zeros(1, 11, dtype=torch.float64)
    c = nao.com(q)[0]
    l, r = nao.frame(q, "l_sole")[0, :3, 3], nao.frame(q, "r_sole")[0, :3, 3]
    torch.testing.assert_close(l * torch.tensor([1.0, -1.0, 1.0], dtype=torch.float64), r)  # mirror
    assert abs(c[1].item()) < 1e-6                               # symmetric pose
    assert -0.03 < (c[0] - l[0]).item() < 0.05                   # above the feet (foot ~ -0.05..0.10)
    assert (c[2] - l[2]).item() > 0.2                            # well above the soles


@pytest.mark.parametrize("frame", ["l_sole", "r_sole"])
def test_nao_jacobian_includes_tie(nao, frame):
    q = rand_q(nao, 4, seed=2)
    J = nao.jacobian(q, frame=frame)
    pos = lambda x: nao.frame(x, frame)[:, :3, 3]  # noqa: E731
    torch.testing.assert_close(J[:, :3], autograd_jac(pos, q), atol=1e-12, rtol=0)
    torch.testing.assert_close(J[:, 3:], fd_angular(nao, q, frame), atol=1e-8, rtol=0)
    # LHipYawPitch (column 0) moves both feet; only left joints move l_sole, only right ones r_sole
    assert float(J[:, :3, 0].norm(dim=1).min()) > 1e-3
    left, right = J[:, :, 1:6], J[:, :, 6:]
    if frame == "l_sole":
        assert float(right.abs().max()) == 0.0 and float(left.norm()) > 0.1
    else:
        assert float(left.abs().max()) == 0.0 and float(right.norm()) > 0.1
        # the r_sole column of LHipYawPitch is the tied RHipYawPitch's motion: axis (0, 1, 1)/sqrt2
        torch.testing.assert_close(J[:, 3:, 0], torch.tensor([0, 1, 1], dtype=torch.float64).div(2 ** 0.5)
                                   .expand(4, 3), atol=1e-6, rtol=0)


def test_nao_matches_full_pytorch_kinematics_chain(nao):
    q = rand_q(nao, 3, seed=3)
    full = nao.full_joint_positions(q)
    assert full.shape == (3, len(nao.chain_joint_names))
    names = nao.chain_joint_names
    torch.testing.assert_close(full[:, names.index("RHipYawPitch")], q[:, 0])
    T = nao.chain.forward_kinematics_tensor(full.float()).double()          # (F, B, 4, 4)
    idx = nao.chain.frame_to_idx
    Tt_inv = torch.linalg.inv(T[idx["torso"]])
    frames = nao.link_frames(q)
    assert set(frames) == set(nao.link_names)
    for name, M in frames.items():
        torch.testing.assert_close(M, Tt_inv @ T[idx[name]], atol=2e-6, rtol=0)


def test_nao_com_jacobian(nao, kuka):
    for robot in (nao, kuka):
        q = rand_q(robot, 3, seed=4)
        torch.testing.assert_close(robot.com_jacobian(q), autograd_jac(robot.com, q), atol=1e-12, rtol=0)


def test_moving_root_sole_to_sole():
    """root l_sole, tip r_sole: the path runs up the left leg and down the right one."""
    robot = Robot.from_urdf(nao_urdf_path(), "l_sole", "r_sole", name="nao_feet")
    expected = ["LAnkleRoll", "LAnklePitch", "LKneePitch", "LHipPitch", "LHipRoll", "LHipYawPitch",
                "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll"]
    assert robot.joint_names == expected                       # RHipYawPitch <mimic> -> tie
    assert robot.ties == {"RHipYawPitch": ("LHipYawPitch", 1.0, 0.0)}
    q = rand_q(robot, 3, seed=5)
    torch.testing.assert_close(robot.position(torch.zeros(1, 11, dtype=torch.float64)),
                               torch.tensor([[0.0, -0.1, 0.0]], dtype=torch.float64), atol=1e-12, rtol=0)
    J = robot.jacobian(q)
    torch.testing.assert_close(J[:, :3], autograd_jac(robot.position, q), atol=1e-12, rtol=0)
    torch.testing.assert_close(J[:, 3:], fd_angular(robot, q), atol=1e-8, rtol=0)
    torch.testing.assert_close(robot.com_jacobian(q), autograd_jac(robot.com, q), atol=1e-12, rtol=0)


# ---------------------------------------------------------------------------------------------
# shared invariants

@pytest.mark.parametrize("name", ["arm3", "kuka", "nao"])
def test_jacobian_matches_autograd(name):
    robot = load_robot(name)
    for dtype in DTYPES:
        q = rand_q(robot, 4, dtype, seed=6)
        tol = {torch.float32: 1e-5, torch.float64: 1e-12}[dtype]
        J = robot.jacobian(q)
        assert J.dtype == dtype
        torch.testing.assert_close(J[:, :3], autograd_jac(robot.position, q), atol=tol, rtol=0)


@pytest.mark.parametrize("name", ["arm3", "kuka", "nao"])
def test_batched_equals_loop(name):
    robot = load_robot(name)
    q = rand_q(robot, 6, seed=7)
    for fn in (robot.fk, robot.jacobian, robot.com, robot.com_jacobian,
               lambda x: robot.frame(x, robot.link_names[-1])):
        batched = fn(q)
        looped = torch.cat([fn(q[i:i + 1]) for i in range(q.shape[0])])
        torch.testing.assert_close(batched, looped, atol=1e-14, rtol=0)


@pytest.mark.parametrize("name", ["arm3", "kuka", "nao"])
def test_gradients_flow_and_input_untouched(name):
    robot = load_robot(name)
    q = rand_q(robot, 5, torch.float32, seed=8).requires_grad_()
    before = q.detach().clone()
    robot.position(q).sum().backward()
    assert q.grad is not None and bool(torch.isfinite(q.grad).all()) and float(q.grad.abs().sum()) > 0
    torch.testing.assert_close(q.detach(), before, atol=0, rtol=0)
    # the Jacobian is differentiable too
    q2 = rand_q(robot, 2, seed=9).requires_grad_()
    robot.jacobian(q2).square().sum().backward()
    assert bool(torch.isfinite(q2.grad).all())


def test_empty_batch_and_lists(kuka):
    assert kuka.fk(torch.zeros(0, 7)).shape == (0, 4, 4)
    assert kuka.jacobian(torch.zeros(0, 7, dtype=torch.float64)).shape == (0, 6, 7)
    out = kuka.position([[0.0] * 7])                          # lists become float64
    assert out.dtype == torch.float64
    torch.testing.assert_close(out, torch.tensor([[0.0, 0.0, 1.1785]], dtype=torch.float64))


def test_pickle_roundtrip(arm3):
    clone = pickle.loads(pickle.dumps(arm3))
    q = rand_q(arm3, 3)
    torch.testing.assert_close(clone.fk(q), arm3.fk(q))


# ---------------------------------------------------------------------------------------------
# rpy

def test_rpy_roundtrip():
    g = torch.Generator().manual_seed(0)
    ang = (torch.rand(20, 3, generator=g, dtype=torch.float64) * 2 - 1) * torch.tensor(
        [math.pi * 0.95, math.pi / 2 * 0.95, math.pi * 0.95], dtype=torch.float64)
    R = torch.stack([rot("z", y) @ rot("y", p) @ rot("x", r) for r, p, y in ang.tolist()])
    torch.testing.assert_close(rpy(R), ang, atol=1e-12, rtol=0)
    assert rpy(R.float()).dtype == torch.float32
    # round-off just past |sin(pitch)| = 1 is clamped, not NaN
    Ry = rot("y", math.pi / 2)[None].clone()
    Ry[0, 2, 0] = -1.0 - 2e-16
    assert rpy(Ry)[0, 1].item() == pytest.approx(math.pi / 2, abs=1e-12)
    with pytest.raises(ValueError, match=r"R: expected shape \(B, 3, 3\)"):
        rpy(torch.eye(3))


# ---------------------------------------------------------------------------------------------
# user URDFs and errors

SMALL_URDF = """<?xml version="1.0" encoding="utf-8"?>
<robot name="small">
  <link name="world"/>
  <link name="a"><inertial><origin xyz="0 0 0.5"/><mass value="2.0"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="b"/>
  <link name="c"/>
  <link name="side"/>
  <joint name="lift" type="prismatic">
    <parent link="world"/><child link="a"/>
    <origin xyz="0 0 1"/><axis xyz="0 0 1"/><limit lower="0" upper="0.5" effort="1" velocity="1"/>
  </joint>
  <joint name="spin" type="continuous">
    <parent link="a"/><child link="b"/>
    <origin xyz="0 0 1" rpy="0 0 1.5707963267948966"/>
  </joint>
  <joint name="tool" type="fixed">
    <parent link="b"/><child link="c"/>
    <origin xyz="0 0 0.25"/>
  </joint>
  <joint name="aside" type="revolute">
    <parent link="world"/><child link="side"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <transmission name="t1"><type>x</type><joint name="lift"><hardwareInterface>E</hardwareInterface></joint></transmission>
</robot>
"""


def test_from_urdf_small(tmp_path, capsys):
    path = tmp_path / "small.urdf"
    path.write_text(SMALL_URDF)
    robot = Robot.from_urdf(path, "world", "c")
    assert "Unknown tag" not in capsys.readouterr().err
    assert robot.name == "small" and robot.joint_names == ["lift", "spin"] and robot.dof == 2
    torch.testing.assert_close(robot.lower, torch.tensor([0.0, -math.pi], dtype=torch.float64))
    torch.testing.assert_close(robot.upper, torch.tensor([0.5, math.pi], dtype=torch.float64))
    assert robot.fixed_joint_positions == {"aside": 0.0}
    q = torch.tensor([[0.2, math.pi / 2]], dtype=torch.float64)
    # spin has no <axis>: it turns about x (URDF default) of its frame, which is yawed by 90 deg,
    # so the 0.25 m tool offset along z ends up along +x
    T = robot.fk(q)
    R = rot("z", math.pi / 2) @ rot("x", math.pi / 2)
    torch.testing.assert_close(T[0, :3, :3], R, atol=1e-12, rtol=0)
    torch.testing.assert_close(T[0, :3, 3], torch.tensor([0.25, 0.0, 2.2], dtype=torch.float64),
                               atol=1e-12, rtol=0)
    J = robot.jacobian(q)
    torch.testing.assert_close(J[0, :, 0], torch.tensor([0, 0, 1, 0, 0, 0], dtype=torch.float64))  # prismatic
    torch.testing.assert_close(J[:, :3], autograd_jac(robot.position, q), atol=1e-12, rtol=0)
    torch.testing.assert_close(robot.com(q), torch.tensor([[0.0, 0.0, 1.7]], dtype=torch.float64))
    # explicit joints/fixed; a root that is not the URDF root
    r2 = Robot.from_urdf(path, "a", "c", name="sub")
    assert r2.joint_names == ["spin"] and r2.name == "sub"
    torch.testing.assert_close(r2.position(torch.zeros(1, 1, dtype=torch.float64)),
                               torch.tensor([[0.0, 0.0, 1.25]], dtype=torch.float64), atol=1e-12, rtol=0)
    r3 = Robot(SMALL_URDF, "world", "c", joints=["spin"], fixed={"lift": 0.5})
    torch.testing.assert_close(r3.position(torch.zeros(1, 1, dtype=torch.float64))[0, 2],
                               torch.tensor(2.75, dtype=torch.float64), atol=1e-12, rtol=0)


def test_errors(tmp_path, kuka, arm3):
    with pytest.raises(ValueError, match="path: URDF file .* does not exist"):
        Robot.from_urdf(tmp_path / "missing.urdf", "base", "tip")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ValueError, match="urdf: not well-formed XML"):
        Robot.from_urdf(bad, "a", "a")
    with pytest.raises(ValueError, match="is not a file"):
        Robot.from_urdf(tmp_path, "a", "b")  # a directory
    good = tmp_path / "small.urdf"
    good.write_text(SMALL_URDF)
    with pytest.raises(ValueError, match="root: 'nope' is not a link"):
        Robot.from_urdf(good, "nope", "c")
    with pytest.raises(ValueError, match="tip: 'hand' is not a link"):
        Robot.from_urdf(good, "world", "hand")
    with pytest.raises(ValueError, match="no movable joint on the path"):
        Robot.from_urdf(good, "b", "c")
    with pytest.raises(ValueError, match="fixed: 'aside' = 2.0 is outside its limits"):
        Robot(SMALL_URDF, "world", "c", fixed={"aside": 2.0})
    with pytest.raises(ValueError, match="ties: 'aside' follows 'nope'"):
        Robot(SMALL_URDF, "world", "c", ties={"aside": "nope"})
    with pytest.raises(ValueError, match="joints: 'elbow' is not a movable joint"):
        Robot(SMALL_URDF, "world", "c", joints=["elbow"])
    nomass = Robot(re.sub(r"<inertial>.*?</inertial>", "", SMALL_URDF, flags=re.S), "world", "c")
    with pytest.raises(ValueError, match="no <inertial> masses"):
        nomass.com(torch.zeros(1, 2))
    # q validation
    with pytest.raises(ValueError, match=r"q: expected shape \(B, 7\), got \(7,\); .*q\[None\]"):
        kuka.fk(torch.zeros(7))
    with pytest.raises(ValueError, match=r"got \(7,\); .*q\[None\]"):
        kuka.fk([0.0] * 7)
    with pytest.raises(ValueError, match="urdf: expected URDF text.*Robot.from_urdf"):
        Robot("robot.urdf", "base", "tip")
    with pytest.raises(ValueError, match=r"q: expected 7 columns"):
        kuka.fk(torch.zeros(2, 6))
    with pytest.raises(ValueError, match=r"q: expected shape \(B, 7\)"):
        kuka.jacobian(torch.zeros(2, 7, 1))
    with pytest.raises(ValueError, match="q: expected finite values"):
        kuka.position(torch.tensor([[0.0, float("nan"), 0, 0, 0, 0, 0]]))
    with pytest.raises(ValueError, match="q: expected finite values"):
        arm3.com(torch.tensor([[0.0, float("inf"), 0]]))
    with pytest.raises(ValueError, match="q: expected a float32 or float64 tensor, got dtype torch.int64"):
        kuka.fk(torch.zeros(1, 7, dtype=torch.long))
    with pytest.raises(ValueError, match="float32 or float64"):
        kuka.fk(torch.zeros(1, 7, dtype=torch.float16))
    with pytest.raises(ValueError, match="name: 'hand' is not a link of robot 'kuka'"):
        kuka.frame(torch.zeros(1, 7), "hand")
    with pytest.raises(ValueError, match="frame: 'hand' is not a link"):
        kuka.jacobian(torch.zeros(1, 7), frame="hand")
