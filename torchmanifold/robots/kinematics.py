"""Batched kinematics over a reduced chain: link frame poses, dof axes, geometric Jacobians.

The numpy description of a robot (its :class:`~torchmanifold.robots.reduction.ReducedChain`,
lumped masses, joint map and limits) is turned once per (dtype, device) into
:class:`KinematicTensors`; the functions here compute on those.

Shapes: B batch, J active joints, R chain dofs, K reduced frames, F link frames, L point masses.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from torchmanifold.robots.mass import LumpedMasses
from torchmanifold.robots.reduction import ReducedChain


@dataclass
class KinematicTensors:
    """A robot's kinematic description at one dtype/device."""
    chain: object               # reduced pk.Chain at this dtype/device: frame 0 = URDF root, then movers
    sel: torch.Tensor           # (R, J) reduced-chain joint vector = q @ sel.T + const
    const: torch.Tensor         # (R,)
    dof_frames: torch.Tensor    # (R,) reduced frame index of each chain dof
    dof_axes: torch.Tensor      # (R, 3) axes in their frames
    dof_rev: torch.Tensor       # (R,) bool, revolute (else prismatic)
    anc: torch.Tensor           # (R, K) 1 where dof r moves reduced frame k
    anchor: torch.Tensor        # (F,) reduced frame each link frame is rigidly attached to
    const_T: torch.Tensor       # (F, 4, 4) constant anchor -> link frame transforms
    mass_k: torch.Tensor        # (L,) reduced frames carrying mass
    mass_m: torch.Tensor        # (L,) lumped masses
    mass_c: torch.Tensor        # (L, 3) lumped CoM in the reduced frame
    lower: torch.Tensor         # (J,)
    upper: torch.Tensor         # (J,)
    full_sel: torch.Tensor      # (n_chain, J)
    full_const: torch.Tensor    # (n_chain,)


def kinematic_tensors(reduced: ReducedChain, masses: LumpedMasses, sel: np.ndarray, const: np.ndarray,
                      lower: torch.Tensor, upper: torch.Tensor, dtype: torch.dtype,
                      device: torch.device) -> KinematicTensors:
    """The tensors of a robot at ``dtype``/``device`` (sel (n_chain, J), const (n_chain,): the
    full joint map; lower, upper (J,): the limits)."""
    kw = dict(dtype=dtype, device=device)
    J = sel.shape[1]
    return KinematicTensors(
        chain=copy.deepcopy(reduced.chain).to(dtype=dtype, device=device),
        sel=torch.tensor(reduced.sel, **kw).reshape(-1, J),
        const=torch.tensor(reduced.const, **kw),
        dof_frames=torch.tensor(reduced.dof_frames, dtype=torch.long, device=device),
        dof_axes=torch.tensor(reduced.dof_axes, **kw),
        dof_rev=torch.tensor(reduced.dof_rev, dtype=torch.bool, device=device),
        anc=torch.tensor(reduced.anc, **kw),
        anchor=torch.tensor(reduced.anchor, dtype=torch.long, device=device),
        const_T=torch.tensor(reduced.const_T, **kw),
        mass_k=torch.tensor(masses.frames, dtype=torch.long, device=device),
        mass_m=torch.tensor(masses.masses, **kw),
        mass_c=torch.tensor(masses.coms, **kw),
        lower=lower.to(**kw), upper=upper.to(**kw),
        full_sel=torch.tensor(sel, **kw), full_const=torch.tensor(const, **kw))


def moving_frames(t: KinematicTensors, q: torch.Tensor) -> torch.Tensor:
    """Poses of the reduced (moving) frames in the URDF-root frame: (K, B, 4, 4) for q (B, J).

    The frames of pytorch-kinematics' parsed chain (its static offsets and joint axes), in one
    batched evaluation of their local transforms (:class:`LeanChain`) and one product per frame,
    without its per-call dispatch; equal to its ``forward_kinematics_tensor`` to rounding (the
    tests compare them). Differentiable."""
    lean = lean_chain(t)
    th = torch.addmm(t.const, q, t.sel.T)[:, lean.joint, None, None]    # (B, K, 1, 1)
    local = (lean.base + th.sin() * lean.rot_sin + (1.0 - th.cos()) * lean.rot_cos
             + th * lean.shift)                                          # (B, K, 4, 4)
    world: list[torch.Tensor] = []
    for f, p in enumerate(lean.parent):
        world.append(local[:, f] if p < 0 else torch.bmm(world[p], local[:, f]))
    return torch.stack(world)


def frames_world(t: KinematicTensors, Tk: torch.Tensor, f) -> torch.Tensor:
    """World poses of link frames f (int or (n,) index tensor): (B, 4, 4) or (n, B, 4, 4)."""
    C = t.const_T[f]
    return Tk[t.anchor[f]] @ (C.unsqueeze(-3) if C.dim() == 3 else C)


def dof_geometry(t: KinematicTensors, Tk: torch.Tensor):
    """World axes a and origins o of the chain dofs: (R, B, 3) each."""
    Td = Tk[t.dof_frames]
    a = (Td[..., :3, :3] @ t.dof_axes[:, None, :, None]).squeeze(-1)
    return a, Td[..., :3, 3]


def point_columns(t: KinematicTensors, a, o, p, mask) -> torch.Tensor:
    """(R, B, 3) ∂p/∂θ_r of a world point p (B, 3) per chain dof r (a_r × (p − o_r) revolute,
    a_r prismatic), from the dof axes a and origins o (R, B, 3); 0 for the dofs not in mask (R,)
    (those that do not move p)."""
    rev = t.dof_rev[:, None, None]
    return torch.where(rev, torch.cross(a, p.unsqueeze(0) - o, dim=-1), a) * mask[:, None, None]


def world_jacobian(t: KinematicTensors, a, o, p, mask) -> torch.Tensor:
    """(B, 6, J) world-frame geometric Jacobian of point p (B, 3) moved by the dofs in mask (R,)."""
    ang = torch.where(t.dof_rev[:, None, None], a, torch.zeros_like(a)) * mask[:, None, None]
    cols = torch.cat([point_columns(t, a, o, p, mask), ang], dim=-1)   # (R, B, 6)
    return torch.einsum("rbk,rj->bkj", cols, t.sel)


def com_world(t: KinematicTensors, Tk: torch.Tensor, total_mass: float):
    """World positions of the point masses cw (L, B, 3) and the centre of mass c (B, 3)."""
    Tm = Tk[t.mass_k]                                                    # (L, B, 4, 4)
    cw = (Tm[..., :3, :3] @ t.mass_c[:, None, :, None]).squeeze(-1) + Tm[..., :3, 3]  # (L, B, 3)
    c = torch.einsum("l,lbk->bk", t.mass_m, cw) / total_mass
    return cw, c


def com_world_jacobian(t: KinematicTensors, a, o, cw, total_mass: float) -> torch.Tensor:
    """(B, 3, J) world-frame Jacobian of the centre of mass, from the dof axes a and origins o
    (R, B, 3) and the point masses' world positions cw (L, B, 3)."""
    w = t.anc[:, t.mass_k] * t.mass_m                                    # (R, L)
    S = torch.einsum("rl,lbk->rbk", w, cw)                               # (R, B, 3)
    msum = w.sum(dim=1)[:, None, None]                                   # (R, 1, 1)
    rev = t.dof_rev[:, None, None]
    lin = torch.where(rev, torch.cross(a, S - msum * o, dim=-1), msum * a) / total_mass
    return torch.einsum("rbk,rj->bkj", lin, t.sel)


def point_derivatives(t: KinematicTensors, a, o, p, mask):
    """A world point's Jacobian and Hessian, from the dof axes a and origins o (R, B, 3), the
    point p (B, 3) and the dofs that move it, mask (R,).

    For dofs r, s that both move p, r moving s's frame (r = s included): ∂²p/∂θ_r∂θ_s =
    a_r × (a_s × (p − o_s)) for two revolute dofs, a_r × a_s for a revolute r and prismatic s,
    0 when r is prismatic (Jacobi's identity gives the symmetric form).

    Returns:
        (B, 3, J) ∂p/∂q and (B, 3, J, J) ∂²p/∂q² (ties included through ``sel``).
    """
    col = point_columns(t, a, o, p, mask)                                # ∂p/∂θ_s
    r_dim = a.shape[0]
    # pair (r, s): a_r × col_s where r is revolute and moves s's frame (r an ancestor of s)
    upstream = t.anc[:, t.dof_frames] * t.dof_rev[:, None] * mask[:, None] * mask[None, :]
    a_rs = a[:, None].expand(r_dim, r_dim, *a.shape[1:])
    c_rs = col[None].expand(r_dim, r_dim, *col.shape[1:])
    h = torch.cross(a_rs, c_rs, dim=-1) * upstream[:, :, None, None]     # (R, R, B, 3)
    h = h + h.transpose(0, 1) * (1.0 - torch.eye(r_dim, dtype=h.dtype, device=h.device)
                                 )[:, :, None, None]
    jac = torch.einsum("rbk,rj->bkj", col, t.sel)
    hess = torch.einsum("rsbk,ri,sj->bkij", h, t.sel, t.sel)
    return jac, hess


def in_root(Tr, p, jac, hess):
    """World point p (B, 3), Jacobian (B, 3, J), Hessian (B, 3, J, J) in a fixed root frame of
    world pose Tr (B, 4, 4; None: the world)."""
    if Tr is None:
        return p, jac, hess
    rt = Tr[:, :3, :3].transpose(-1, -2)
    return ((rt @ (p - Tr[:, :3, 3])[..., None]).squeeze(-1), rt @ jac,
            torch.einsum("bkl,blij->bkij", rt, hess))


# ---------------------------------------------------------------------------- lean chain
@dataclass
class LeanChain:
    """The reduced chain's local transforms as affine functions of the joint values.

    A frame's local transform is ``static @ motion(axis, θ)``; with Rodrigues' formula
    motion = I + sin θ K + (1 − cos θ) K² (revolute, K the axis' cross-product matrix) or
    I + θ P (prismatic, P the axis in the translation column), so the local transform is
    ``base + sin θ · rot_sin + (1 − cos θ) · rot_cos + θ · shift`` with the four (K, 4, 4)
    products precomputed (zero terms for a fixed frame).
    """
    joint: torch.Tensor         # (K,) chain dof driving each reduced frame (0 for a fixed one)
    parent: list                # (K,) parent frame of each frame (-1 for the root), parents first
    base: torch.Tensor          # (K, 4, 4) static offsets
    rot_sin: torch.Tensor       # (K, 4, 4) static @ K4 (revolute frames)
    rot_cos: torch.Tensor       # (K, 4, 4) static @ K4² (revolute frames)
    shift: torch.Tensor         # (K, 4, 4) static @ P4 (prismatic frames)
    revolute: bool              # every chain dof is revolute


def lean_chain(t: KinematicTensors) -> LeanChain:
    """The :class:`LeanChain` of ``t`` (built once per tensors, kept on them)."""
    lean = getattr(t, "_lean", None)
    if lean is not None:
        return lean
    c = t.chain
    static = c._static_offsets
    kind = c.joint_type_indices
    joint = c._joint_indices_clamped
    axes = c.axes[joint] if c.axes.shape[0] else torch.zeros(len(kind), 3).to(static)
    x, y, z = axes.unbind(-1)
    o = torch.zeros_like(x)
    k3 = torch.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(-1, 3, 3)
    k4 = torch.zeros_like(static)
    k4[:, :3, :3] = k3
    p4 = torch.zeros_like(static)
    p4[:, :3, 3] = axes
    rev = (kind == 1).to(static)[:, None, None]
    pris = (kind == 2).to(static)[:, None, None]
    lean = LeanChain(joint=joint, parent=[int(p) for p in c._direct_parent_idx],
                     base=static, rot_sin=static @ k4 * rev, rot_cos=static @ (k4 @ k4) * rev,
                     shift=static @ p4 * pris, revolute=bool(t.dof_rev.all()))
    object.__setattr__(t, "_lean", lean)
    return lean


def position_jacobian(robot, q: torch.Tensor, frame: str | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """A link frame's origin relative to the robot's root and its Jacobian, from one
    :func:`moving_frames` pass (the states are not checked: a solver's own).

    Args:
        robot: a :class:`~torchmanifold.robots.Robot`; q: (B, J) float32/float64 states.
        frame: link name; default the tip.

    Returns:
        ((B, 3) positions as ``robot.frame(q, frame)[:, :3, 3]``, (B, 3, J) their Jacobians as
        ``robot.jacobian(q, frame)[:, :3]``).
    """
    f = robot._tip_idx if frame is None else robot._check_frame(frame, "frame")
    t = robot._tensors(q.dtype, q.device)
    tk = moving_frames(t, q)
    pose = tk[t.anchor[f]] @ t.const_T[f]
    p = pose[:, :3, 3]
    a, o = dof_geometry(t, tk)
    lin = point_columns(t, a, o, p, t.anc[:, t.anchor[f]])               # (R, B, 3)
    tr = robot._root_pose(t, tk)
    j_lin = robot._to_root(t, a, o, tr, p, lin.permute(1, 2, 0) @ t.sel)[0]
    if tr is not None:
        p = robot._relative(pose, tr)[:, :3, 3]
    return p, j_lin
