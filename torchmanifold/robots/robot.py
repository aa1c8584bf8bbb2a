"""Robot kinematics over a pytorch-kinematics chain: FK, geometric Jacobians, joint limits, CoM.

A :class:`Robot` wraps the *whole* kinematic tree parsed from a URDF and exposes a state vector
q of shape (B, J) made of its *active* joints. Every other joint of the tree is either *tied* to an
active joint (value = multiplier * q_active + offset, e.g. NAO's RHipYawPitch copies LHipYawPitch;
URDF ``<mimic>`` tags become ties automatically, since pytorch-kinematics ignores them) or held at a
constant value. Poses are expressed in the frame of the robot's ``root`` link, which need not be the
URDF's root.

Shapes: B batch, J active joints (``robot.dof``).

Conventions (checked against pytorch-kinematics 0.10.0):

* a frame is named after its link; the world transform of a joint's child-link frame is
  ``T_parent @ origin @ motion(axis, q)``, so the joint's world axis is ``R_child @ axis`` and its
  world origin is the child frame's origin;
* computation runs on a *reduced* float64 pytorch-kinematics chain holding only the URDF root and
  the frames of active/tied joints; every other joint is folded, at its constant value, into
  constant transforms (NAO: 13 frames instead of 79, ~6x faster). ``Robot.chain`` is the full
  chain as pytorch-kinematics builds it, for inspection;
* joint origins and axes are read from the URDF text in float64 (``pk.build_chain_from_urdf``
  rounds them to float32, which would cap float64 forward kinematics at ~1e-8 accuracy);
* a joint without an ``<axis>`` turns about x, as the URDF specification says
  (pytorch-kinematics would use z);
* forward kinematics runs with standard autograd, so second derivatives are correct
  (pytorch-kinematics' default analytical backward is first-order only).
"""
from __future__ import annotations

import copy
import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import torch

from torchmanifold._checks import as_float_tensor, check_matrix
from torchmanifold.robots.transforms import _joint_motion, relative_pose
from torchmanifold.robots.urdf import _MOVABLE, _clean_urdf_text, _parse_urdf

__all__ = ["Robot"]


# ----------------------------------------------------------------------------------------------
# pure helpers
# ----------------------------------------------------------------------------------------------

def _build_reduced_chain(names, parent, offset, joints) -> "pk.Chain":
    """A float64 pytorch-kinematics chain of the frames that move (the rest folded into offsets).

    Args:
        names: K frame (link) names; names[0] is the root; parents precede children.
        parent: K parent positions (-1 for the root).
        offset: K (4, 4) float64 transforms parent frame -> joint frame (before the joint's motion).
        joints: K ``_JointInfo`` (None for the root).
    """
    import pytorch_kinematics as pk   # on first use: importing it imports matplotlib.pyplot (~0.7 s)

    f64 = torch.float64
    frames = []
    for k, name in enumerate(names):
        fr = pk.frame.Frame(name)
        fr.link = pk.frame.Link(name)
        if k == 0:
            fr.joint = pk.frame.Joint(dtype=f64)
        else:
            j = joints[k]
            fr.joint = pk.frame.Joint(
                j.name, offset=pk.Transform3d(matrix=torch.tensor(offset[k], dtype=f64).unsqueeze(0), dtype=f64),
                joint_type="prismatic" if j.type == "prismatic" else "revolute",
                axis=torch.tensor(j.axis, dtype=f64), dtype=f64)
            frames[parent[k]].children.append(fr)
        frames.append(fr)
    return pk.Chain(frames[0], dtype=f64)


# ----------------------------------------------------------------------------------------------
# per-(dtype, device) tensors
# ----------------------------------------------------------------------------------------------

@dataclass
class _Tensors:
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


class Robot:
    """A robot model: batched forward kinematics, geometric Jacobians, joint limits and CoM.

    The model is read-only once built; tensors returned by its properties are copies.

    Args:
        urdf: URDF *text* (use :meth:`from_urdf` for a file).
        root: link whose frame every pose, Jacobian and CoM is expressed in.
        tip: link whose pose :meth:`fk` returns.
        joints: active joint names, in state-vector order. Default: the movable joints on the
            path root -> tip (through the tree, so root need not be an ancestor of tip), except
            joints with a ``<mimic>`` tag, which become ties.
        ties: ``{joint: source}`` or ``{joint: (source, multiplier, offset)}``: a chain joint that
            follows the active joint ``source`` (value = multiplier * q_source + offset). URDF
            ``<mimic>`` tags are added automatically unless overridden here.
        fixed: ``{joint: value}`` constant values for joints that are neither active nor tied; each
            must lie within that joint's URDF limits. Joints not listed hold 0, or the limit nearest
            to 0 when 0 is outside their limits (mimicking joints follow their source's constant).
        name: a label; default the URDF's robot name.

    Joint limits: ``lower``/``upper`` come from the URDF ``<limit>``; a revolute joint without
    lower/upper attributes, and any continuous joint, gets [-pi, pi].
    """

    def __init__(self, urdf: str, root: str, tip: str, *, joints: Sequence[str] | None = None,
                 ties: Mapping[str, object] | None = None, fixed: Mapping[str, float] | None = None,
                 name: str | None = None):
        if not isinstance(urdf, str) or not urdf.lstrip().startswith("<"):
            raise ValueError("urdf: expected URDF text (a str starting with '<'); "
                             "to load a file use Robot.from_urdf(path, root, tip)")
        text = _clean_urdf_text(urdf)
        self._urdf_sha256 = hashlib.sha256(urdf.encode("utf-8")).hexdigest()
        robot_name, links, jinfo = _parse_urdf(text)
        if not jinfo:
            raise ValueError("urdf: the URDF has no <joint>; a robot needs at least one movable joint")
        import pytorch_kinematics as pk   # on first use, see _build_reduced_chain

        try:
            chain = pk.build_chain_from_urdf(text)
        except Exception as exc:  # urdf_parser_py raises assorted errors on bad input
            raise ValueError(f"urdf: pytorch-kinematics could not build a chain "
                             f"({type(exc).__name__}: {exc})") from None

        self._name = str(name if name is not None else (robot_name or "robot"))
        frame_to_idx = {str(k): int(v) for k, v in chain.frame_to_idx.items()}
        self._frame_to_idx = frame_to_idx
        self._link_names = tuple(chain.idx_to_frame[i] for i in range(len(frame_to_idx)))
        for what, link in (("root", root), ("tip", tip)):
            if not isinstance(link, str) or link not in frame_to_idx:
                known = ", ".join(self._link_names[:12]) + (", ..." if len(self._link_names) > 12 else "")
                why = "is not a link of the URDF" if link not in links else \
                    "is not connected to the URDF's kinematic tree"
                raise ValueError(f"{what}: {link!r} {why} (links: {known})")
        self._root, self._tip = root, tip
        self._root_idx, self._tip_idx = frame_to_idx[root], frame_to_idx[tip]
        parents = [[int(i) for i in p] for p in chain.parents_indices]
        self._parents = parents

        # joint of each frame (frame i != chain root is the child link of exactly one joint)
        child_joint = {j.child: j for j in jinfo.values()}
        chain_joint_names = list(chain.get_joint_parameter_names())
        self._chain_joint_names = tuple(chain_joint_names)
        n_chain = len(chain_joint_names)
        cj_index = {n: k for k, n in enumerate(chain_joint_names)}
        frame_of_joint = {child_joint[self._link_names[f]].name: f
                          for f in range(1, len(self._link_names))}

        # ---- active joints
        if joints is None:
            path = self._path_joints(root, tip, child_joint)
            joints = [j for j in path if jinfo[j].type in _MOVABLE and (ties is None or j not in ties)
                      and jinfo[j].mimic is None]
            if not joints:
                raise ValueError(f"root/tip: there is no movable joint on the path {root!r} -> {tip!r}")
        joints = list(joints)
        for j in joints:
            if j not in cj_index:
                raise ValueError(f"joints: {j!r} is not a movable joint of the chain "
                                 f"(movable joints: {chain_joint_names})")
        if len(set(joints)) != len(joints):
            raise ValueError(f"joints: duplicate names in {joints}")
        if not joints:
            raise ValueError("joints: expected at least one active joint")
        self._joint_names = tuple(joints)
        J = len(joints)
        act = {j: i for i, j in enumerate(joints)}

        # ---- ties and constants
        tie_map: dict[str, tuple[str, float, float]] = {}
        for j, spec in (ties or {}).items():
            if isinstance(spec, str):
                src, mult, off = spec, 1.0, 0.0
            else:
                try:
                    src, mult, off = spec
                    mult, off = float(mult), float(off)
                except (TypeError, ValueError):
                    raise ValueError(f"ties: {j!r}: expected a source joint name or (source, multiplier, "
                                     f"offset), got {spec!r}") from None
            if j not in cj_index:
                raise ValueError(f"ties: {j!r} is not a movable joint of the chain")
            if j in act:
                raise ValueError(f"ties: {j!r} is an active joint; it cannot also be tied")
            if src not in act:
                raise ValueError(f"ties: {j!r} follows {src!r}, which is not an active joint {list(joints)}")
            tie_map[j] = (src, mult, off)
        fixed = dict(fixed or {})
        for j, v in fixed.items():
            if j not in cj_index:
                raise ValueError(f"fixed: {j!r} is not a movable joint of the chain")
            if j in act or j in tie_map:
                raise ValueError(f"fixed: {j!r} is active or tied; it cannot also be fixed")
            v = float(v)
            lim = jinfo[j].limits
            if not math.isfinite(v) or (lim is not None and not (lim[0] <= v <= lim[1])):
                raise ValueError(f"fixed: {j!r} = {v} is outside its limits {lim}")
            fixed[j] = v

        sel = np.zeros((n_chain, J))
        const = np.zeros(n_chain)
        resolved: dict[str, tuple[int | None, float, float]] = {}   # joint -> (active idx, mult, off)

        def resolve(j: str, depth: int = 0) -> tuple[int | None, float, float]:
            if j in resolved:
                return resolved[j]
            if depth > n_chain:
                raise ValueError(f"urdf: <mimic> tags form a cycle through joint {j!r}")
            if j in act:
                r = (act[j], 1.0, 0.0)
            elif j in tie_map:
                src, m, o = tie_map[j]
                r = (act[src], m, o)
            elif j in fixed:
                r = (None, 0.0, fixed[j])
            elif jinfo[j].mimic is not None and jinfo[j].mimic[0] in cj_index:
                src, m, o = jinfo[j].mimic
                s_idx, s_m, s_o = resolve(src, depth + 1)
                r = (s_idx, m * s_m, m * s_o + o)
            else:
                lim = jinfo[j].limits
                r = (None, 0.0, 0.0 if lim is None else min(max(0.0, lim[0]), lim[1]))
            resolved[j] = r
            return r

        tied: dict[str, tuple[str, float, float]] = {}
        for k, j in enumerate(chain_joint_names):
            idx, m, o = resolve(j)
            const[k] = o
            if idx is not None:
                sel[k, idx] = m
                if j not in act:
                    tied[j] = (joints[idx], m, o)
        self._ties = tied
        self._sel_np, self._const_np = sel, const

        # ---- limits of the active joints
        lower, upper = [], []
        for j in joints:
            info = jinfo[j]
            if info.limits is not None:
                lo, hi = info.limits
            elif info.type == "prismatic":
                raise ValueError(f"urdf: active prismatic joint {j!r} has no <limit lower upper>")
            else:
                lo, hi = -math.pi, math.pi
            lower.append(lo)
            upper.append(hi)
        self._lower = torch.tensor(lower, dtype=torch.float64)
        self._upper = torch.tensor(upper, dtype=torch.float64)

        # ---- fold every joint that is neither active nor tied into constant transforms
        F = len(self._link_names)
        axis_of = {j: jinfo[j].axis for j in chain_joint_names}
        rel_set = {chain_joint_names[k] for k in range(n_chain) if np.any(sel[k] != 0.0)}
        value_of = {j: float(const[k]) for k, j in enumerate(chain_joint_names)}
        fjoint = [None] + [child_joint[self._link_names[f]] for f in range(1, F)]
        parent_of = [-1] + [p[-2] for p in parents[1:]]
        kept = [0] + [f for f in range(1, F) if fjoint[f].name in rel_set]   # parents precede children
        kept_pos = {f: i for i, f in enumerate(kept)}
        anchor = np.zeros(F, dtype=np.int64)     # nearest kept ancestor (inclusive), as a kept index
        const_T = np.tile(np.eye(4), (F, 1, 1))  # anchor frame -> frame f, constant
        red_parent, red_offset = [-1] * len(kept), [np.eye(4)] * len(kept)
        for f in range(1, F):
            ji = fjoint[f]
            link = links.get(self._link_names[f])
            base = const_T[parent_of[f]] @ (link.origin if (link is not None and link.origin is not None)
                                            else np.eye(4)) @ ji.origin
            if f in kept_pos:
                anchor[f] = kept_pos[f]
                red_parent[kept_pos[f]] = int(anchor[parent_of[f]])
                red_offset[kept_pos[f]] = base
            else:
                anchor[f] = anchor[parent_of[f]]
                const_T[f] = base @ _joint_motion(ji.type, axis_of.get(ji.name), value_of.get(ji.name, 0.0))
        self._anchor, self._const_T = anchor, const_T
        self._red = _build_reduced_chain([self._link_names[f] for f in kept], red_parent, red_offset,
                                         [None] + [fjoint[f] for f in kept[1:]])
        # reduced chain joint order -> rows of sel
        red_order = list(self._red.get_joint_parameter_names())
        red_rows = [cj_index[j] for j in red_order]
        self._red_sel, self._red_const = sel[red_rows], const[red_rows]
        red_frame_of = {self._red.idx_to_frame[i]: i for i in range(len(kept))}
        kept_to_red = np.array([red_frame_of[self._link_names[f]] for f in kept])
        self._anchor_red = kept_to_red[anchor]                               # (F,) reduced frame index
        self._dof_frames = [red_frame_of[self._link_names[frame_of_joint[j]]] for j in red_order]
        self._dof_axes = np.array([axis_of[j] for j in red_order]).reshape(-1, 3)
        self._dof_rev = [jinfo[j].type != "prismatic" for j in red_order]
        red_parents = [[int(i) for i in p] for p in self._red.parents_indices]
        K = len(kept)
        anc = np.zeros((len(red_order), K))                                  # dof r moves reduced frame k
        for k in range(K):
            on = set(red_parents[k])
            for r, fr in enumerate(self._dof_frames):
                anc[r, k] = fr in on
        self._anc_red = anc
        self._root_moves = bool(anc[:, self._anchor_red[self._root_idx]].any())
        self._root_is_base = self._root_idx == 0
        self._chain = chain

        # ---- masses, lumped per reduced frame (constant within it)
        Mk, Sk = np.zeros(K), np.zeros((K, 3))
        for f, lname in enumerate(self._link_names):
            link = links.get(lname)
            if link is not None and link.mass > 0.0:
                k = self._anchor_red[f]
                Mk[k] += link.mass
                Sk[k] += link.mass * (const_T[f, :3, :3] @ link.com + const_T[f, :3, 3])
        self._mass_k = [k for k in range(K) if Mk[k] > 0.0]
        self._mass_m = Mk[self._mass_k]
        self._mass_c = (Sk[self._mass_k] / Mk[self._mass_k, None]).reshape(-1, 3)
        self._total_mass = float(Mk.sum())
        self._cache: dict[tuple[torch.dtype, torch.device], _Tensors] = {}

    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, path: str | os.PathLike, root: str, tip: str, name: str | None = None,
                  **kwargs) -> "Robot":
        """Build a robot from a URDF file (meshes are not needed).

        Args:
            path: URDF file.
            root: base link (poses are expressed in its frame).
            tip: end-effector link.
            name: a label; default the URDF's robot name.
            **kwargs: ``joints``, ``ties``, ``fixed`` as in :class:`Robot`.

        Raises:
            ValueError: missing/unreadable file, malformed URDF, unknown root/tip, or no movable
                joint between them.
        """
        try:
            p = Path(path)
        except TypeError:
            raise ValueError(f"path: expected a file path, got {type(path).__name__}") from None
        if not p.exists():
            raise ValueError(f"path: URDF file {str(p)!r} does not exist")
        if not p.is_file():
            raise ValueError(f"path: {str(p)!r} is not a file; expected a URDF file")
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"path: could not read URDF file {str(p)!r} ({exc})") from None
        return cls(text, root, tip, name=name, **kwargs)

    def _path_joints(self, root: str, tip: str, child_joint) -> list[str]:
        """Joint names on the tree path root -> tip (upwards from root, then down to tip)."""
        pr = self._parents[self._frame_to_idx[root]]
        pt = self._parents[self._frame_to_idx[tip]]
        n = 0
        while n < min(len(pr), len(pt)) and pr[n] == pt[n]:
            n += 1
        up = [child_joint[self._link_names[f]].name for f in reversed(pr[n:])]
        down = [child_joint[self._link_names[f]].name for f in pt[n:]]
        return up + down

    # ------------------------------------------------------------------------------------------
    # properties
    @property
    def name(self) -> str:
        """Label of the robot."""
        return self._name

    @property
    def dof(self) -> int:
        """J, the number of active joints (length of the state vector)."""
        return len(self._joint_names)

    @property
    def joint_names(self) -> list[str]:
        """The J active joint names, in state-vector order."""
        return list(self._joint_names)

    @property
    def lower(self) -> torch.Tensor:
        """(J,) float64 lower joint limits."""
        return self._lower.clone()

    @property
    def upper(self) -> torch.Tensor:
        """(J,) float64 upper joint limits."""
        return self._upper.clone()

    @property
    def root(self) -> str:
        """Link whose frame results are expressed in."""
        return self._root

    @property
    def tip(self) -> str:
        """Link whose pose :meth:`fk` returns."""
        return self._tip

    @property
    def link_names(self) -> list[str]:
        """All link (frame) names of the kinematic tree."""
        return list(self._link_names)

    @property
    def chain_joint_names(self) -> list[str]:
        """All movable joints of the tree, in the column order of :meth:`full_joint_positions`."""
        return list(self._chain_joint_names)

    @property
    def ties(self) -> dict[str, tuple[str, float, float]]:
        """``{joint: (active source, multiplier, offset)}`` for every tied chain joint."""
        return dict(self._ties)

    @property
    def fixed_joint_positions(self) -> dict[str, float]:
        """Constant value of every chain joint that is neither active nor tied."""
        return {j: float(self._const_np[k]) for k, j in enumerate(self._chain_joint_names)
                if j not in self._ties and j not in self._joint_names}

    @property
    def chain(self):
        """The full pytorch-kinematics chain of the URDF (float32, all joints; for inspection).

        :class:`Robot` itself computes with a float64 copy reduced to the frames that move.
        """
        return self._chain

    @property
    def total_mass(self) -> float:
        """Sum of the URDF ``<inertial>`` masses of all links (kg)."""
        return self._total_mass

    @property
    def urdf_sha256(self) -> str:
        """SHA-256 of the URDF text the robot was built from (hex)."""
        return self._urdf_sha256

    def fingerprint(self) -> dict:
        """Everything about the robot that changes its kinematics, as plain JSON values: the
        URDF's content hash, root, tip, active joints, ties, fixed joint values and limits.
        Dataset caches and checkpoints key on it (two robots with equal fingerprints compute the
        same fk for the same state)."""
        return {"urdf_sha256": self._urdf_sha256, "root": self._root, "tip": self._tip,
                "joints": list(self._joint_names),
                "ties": {j: list(v) for j, v in sorted(self._ties.items())},
                "fixed": {j: round(v, 12) for j, v in sorted(self.fixed_joint_positions.items())},
                "lower": [round(float(v), 12) for v in self._lower],
                "upper": [round(float(v), 12) for v in self._upper]}

    def __repr__(self) -> str:
        return f"Robot(name={self._name!r}, dof={self.dof}, root={self._root!r}, tip={self._tip!r})"

    # ------------------------------------------------------------------------------------------
    # internals
    def _tensors(self, dtype: torch.dtype, device: torch.device) -> _Tensors:
        key = (dtype, device)
        t = self._cache.get(key)
        if t is None:
            kw = dict(dtype=dtype, device=device)
            t = _Tensors(
                chain=copy.deepcopy(self._red).to(dtype=dtype, device=device),
                sel=torch.tensor(self._red_sel, **kw).reshape(-1, self.dof),
                const=torch.tensor(self._red_const, **kw),
                dof_frames=torch.tensor(self._dof_frames, dtype=torch.long, device=device),
                dof_axes=torch.tensor(self._dof_axes, **kw),
                dof_rev=torch.tensor(self._dof_rev, dtype=torch.bool, device=device),
                anc=torch.tensor(self._anc_red, **kw),
                anchor=torch.tensor(self._anchor_red, dtype=torch.long, device=device),
                const_T=torch.tensor(self._const_T, **kw),
                mass_k=torch.tensor(self._mass_k, dtype=torch.long, device=device),
                mass_m=torch.tensor(self._mass_m, **kw),
                mass_c=torch.tensor(self._mass_c, **kw),
                lower=self._lower.to(**kw), upper=self._upper.to(**kw),
                full_sel=torch.tensor(self._sel_np, **kw), full_const=torch.tensor(self._const_np, **kw))
            self._cache[key] = t
        return t

    def _check_q(self, q) -> torch.Tensor:
        q = as_float_tensor("q", q)
        if q.dim() == 1:
            raise ValueError(f"q: expected shape (B, {self.dof}), got {tuple(q.shape)}; "
                             f"for a single configuration pass q[None]")
        return check_matrix("q", q, cols=self.dof, min_rows=0)

    def _check_frame(self, name, arg: str = "frame") -> int:
        if not isinstance(name, str) or name not in self._frame_to_idx:
            raise ValueError(f"{arg}: {name!r} is not a link of robot {self._name!r} (see robot.link_names)")
        return self._frame_to_idx[name]

    def _moving(self, q: torch.Tensor):
        """Poses of the reduced (moving) frames in the URDF-root frame: (K, B, 4, 4)."""
        t = self._tensors(q.dtype, q.device)
        th = q @ t.sel.T + t.const
        return t, t.chain.forward_kinematics_tensor(th, analytical_grad=False)

    @staticmethod
    def _frames_world(t: _Tensors, Tk: torch.Tensor, f) -> torch.Tensor:
        """World poses of link frames f (int or (n,) index tensor): (B, 4, 4) or (n, B, 4, 4)."""
        C = t.const_T[f]
        return Tk[t.anchor[f]] @ (C.unsqueeze(-3) if C.dim() == 3 else C)

    def _relative(self, T: torch.Tensor, Tr: torch.Tensor | None) -> torch.Tensor:
        """Express (..., B, 4, 4) world poses T in the root frame whose world pose is Tr (B, 4, 4)."""
        return T if Tr is None else relative_pose(T, Tr)

    def _root_pose(self, t: _Tensors, Tk: torch.Tensor) -> torch.Tensor | None:
        return None if self._root_is_base else self._frames_world(t, Tk, self._root_idx)

    @staticmethod
    def _dof_geometry(t: _Tensors, Tk: torch.Tensor):
        """World axes a and origins o of the chain dofs: (R, B, 3) each."""
        Td = Tk[t.dof_frames]
        a = (Td[..., :3, :3] @ t.dof_axes[:, None, :, None]).squeeze(-1)
        return a, Td[..., :3, 3]

    @staticmethod
    def _world_jacobian(t: _Tensors, a, o, p, mask) -> torch.Tensor:
        """(B, 6, J) world-frame geometric Jacobian of point p (B, 3) moved by the dofs in mask (R,)."""
        rev = t.dof_rev[:, None, None]
        lin = torch.where(rev, torch.cross(a, p.unsqueeze(0) - o, dim=-1), a)
        ang = torch.where(rev, a, torch.zeros_like(a))
        cols = torch.cat([lin, ang], dim=-1) * mask[:, None, None]       # (R, B, 6)
        return torch.einsum("rbk,rj->bkj", cols, t.sel)

    def _to_root(self, t: _Tensors, a, o, Tr, p, J_lin, J_ang=None):
        """Jacobian(s) of world point p relative to the (possibly moving) root, in root axes."""
        if Tr is None:
            return J_lin, J_ang
        if self._root_moves:
            Jr = self._world_jacobian(t, a, o, Tr[:, :3, 3], t.anc[:, t.anchor[self._root_idx]])
            wr = Jr[:, 3:]
            dp = (p - Tr[:, :3, 3]).unsqueeze(-1).expand_as(wr)
            J_lin = J_lin - Jr[:, :3] + torch.cross(dp, wr, dim=1)      # v_p - v_r - w_r x (p - r)
            if J_ang is not None:
                J_ang = J_ang - wr
        Rt = Tr[:, :3, :3].transpose(-1, -2)
        return Rt @ J_lin, (None if J_ang is None else Rt @ J_ang)

    # ------------------------------------------------------------------------------------------
    # public kinematics
    def fk(self, q) -> torch.Tensor:
        """Tip pose in the root frame.

        Args:
            q: (B, J) joint configurations, float32 or float64.

        Returns:
            (B, 4, 4) homogeneous transforms, same dtype/device as q.
        """
        return self.frame(q, self._tip)

    def position(self, q) -> torch.Tensor:
        """Tip position in the root frame.

        Args:
            q: (B, J) joint configurations.

        Returns:
            (B, 3) positions.
        """
        return self.fk(q)[:, :3, 3]

    def frame(self, q, name: str) -> torch.Tensor:
        """Pose of one link frame in the root frame.

        Args:
            q: (B, J) joint configurations.
            name: a link name (see :attr:`link_names`).

        Returns:
            (B, 4, 4) homogeneous transforms.
        """
        f = self._check_frame(name, "name")
        q = self._check_q(q)
        t, Tk = self._moving(q)
        return self._relative(self._frames_world(t, Tk, f), self._root_pose(t, Tk))

    def link_frames(self, q, names: Sequence[str] | None = None) -> dict[str, torch.Tensor]:
        """Poses of several link frames in the root frame (one FK pass).

        Args:
            q: (B, J) joint configurations.
            names: link names; default all of :attr:`link_names`.

        Returns:
            dict name -> (B, 4, 4) homogeneous transforms.
        """
        names = list(self._link_names) if names is None else list(names)
        idx = [self._check_frame(n, "names") for n in names]
        q = self._check_q(q)
        t, Tk = self._moving(q)
        fi = torch.tensor(idx, dtype=torch.long, device=q.device)
        T = self._relative(self._frames_world(t, Tk, fi), self._root_pose(t, Tk))
        return {n: T[i] for i, n in enumerate(names)}

    def jacobian(self, q, frame: str | None = None) -> torch.Tensor:
        """Geometric Jacobian of a link frame relative to the root, in root-frame axes.

        Rows are [linear velocity of the frame origin; angular velocity]; column j is the effect of
        active joint j, including the joints tied to it (times their multiplier). Differentiable.

        Args:
            q: (B, J) joint configurations.
            frame: link name; default the tip.

        Returns:
            (B, 6, J) Jacobian.
        """
        f = self._check_frame(self._tip if frame is None else frame, "frame")
        q = self._check_q(q)
        t, Tk = self._moving(q)
        a, o = self._dof_geometry(t, Tk)
        p = self._frames_world(t, Tk, f)[:, :3, 3]
        Jw = self._world_jacobian(t, a, o, p, t.anc[:, t.anchor[f]])
        J_lin, J_ang = self._to_root(t, a, o, self._root_pose(t, Tk), p, Jw[:, :3], Jw[:, 3:])
        return torch.cat([J_lin, J_ang], dim=1)

    def _com_world(self, q):
        if self._total_mass <= 0.0:
            raise ValueError(f"robot {self._name!r}: the URDF has no <inertial> masses, so no centre of mass")
        t, Tk = self._moving(q)
        Tm = Tk[t.mass_k]                                                    # (L, B, 4, 4)
        cw = (Tm[..., :3, :3] @ t.mass_c[:, None, :, None]).squeeze(-1) + Tm[..., :3, 3]  # (L, B, 3)
        c = torch.einsum("l,lbk->bk", t.mass_m, cw) / self._total_mass
        return t, Tk, cw, c

    def com(self, q) -> torch.Tensor:
        """Whole-body centre of mass in the root frame (all links; other joints at their constants).

        Args:
            q: (B, J) joint configurations.

        Returns:
            (B, 3) centre of mass.

        Raises:
            ValueError: the URDF has no masses.
        """
        q = self._check_q(q)
        t, Tk, _, c = self._com_world(q)
        Tr = self._root_pose(t, Tk)
        if Tr is None:
            return c
        return (Tr[:, :3, :3].transpose(-1, -2) @ (c - Tr[:, :3, 3]).unsqueeze(-1)).squeeze(-1)

    def com_jacobian(self, q) -> torch.Tensor:
        """Jacobian of :meth:`com` with respect to q.

        Args:
            q: (B, J) joint configurations.

        Returns:
            (B, 3, J) d com / d q, in root-frame axes.
        """
        q = self._check_q(q)
        t, Tk, cw, c = self._com_world(q)
        a, o = self._dof_geometry(t, Tk)
        w = t.anc[:, t.mass_k] * t.mass_m                                    # (R, L)
        S = torch.einsum("rl,lbk->rbk", w, cw)                               # (R, B, 3)
        msum = w.sum(dim=1)[:, None, None]                                   # (R, 1, 1)
        rev = t.dof_rev[:, None, None]
        lin = torch.where(rev, torch.cross(a, S - msum * o, dim=-1), msum * a) / self._total_mass
        Jc = torch.einsum("rbk,rj->bkj", lin, t.sel)
        J_lin, _ = self._to_root(t, a, o, self._root_pose(t, Tk), c, Jc)
        return J_lin

    def full_joint_positions(self, q) -> torch.Tensor:
        """Values of every movable joint of the tree (active, tied and constant).

        Args:
            q: (B, J) joint configurations.

        Returns:
            (B, n_chain) joint values, columns in :attr:`chain_joint_names` order.
        """
        q = self._check_q(q)
        t = self._tensors(q.dtype, q.device)
        return q @ t.full_sel.T + t.full_const

    def within_limits(self, q) -> torch.Tensor:
        """Whether each configuration lies within the joint limits (inclusive).

        Args:
            q: (B, J) joint configurations.

        Returns:
            (B,) bool.
        """
        q = self._check_q(q)
        t = self._tensors(q.dtype, q.device)
        return ((q >= t.lower) & (q <= t.upper)).all(dim=-1)
