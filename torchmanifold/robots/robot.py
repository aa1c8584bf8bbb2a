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
  constant transforms (NAO: 13 frames instead of 79). ``Robot.chain`` is the full
  chain as pytorch-kinematics builds it, for inspection;
* joint origins and axes are read from the URDF text in float64 (``pk.build_chain_from_urdf``
  rounds them to float32, which would cap float64 forward kinematics at ~1e-8 accuracy);
* a joint without an ``<axis>`` turns about x, as the URDF specification says
  (pytorch-kinematics would use z);
* forward kinematics runs with standard autograd, so second derivatives are correct
  (pytorch-kinematics' default analytical backward is first-order only).
"""
from __future__ import annotations

import hashlib
import os
from typing import Mapping, Sequence

import torch

from torchmanifold._checks import as_float_tensor, check_matrix
from torchmanifold.robots import joints as _joints
from torchmanifold.robots import kinematics as _kin
from torchmanifold.robots.mass import lump_masses
from torchmanifold.robots.reduction import reduce_chain
from torchmanifold.robots.transforms import relative_pose
from torchmanifold.robots.urdf import clean_urdf_text, full_chain, parse_urdf, read_urdf_file

__all__ = ["Robot"]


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

    Joint limits: ``lower``/``upper`` come from the URDF ``<limit>`` (rad for revolute, m for
    prismatic joints); a revolute joint without lower/upper attributes, and any continuous joint,
    gets [-pi, pi].

    The kinematics (:meth:`fk`, :meth:`position`, :meth:`jacobian`, :meth:`com`, ...) take (B, J)
    float32 or float64 configurations (a (J,) one is rejected: pass ``q[None]``) and return
    results in their dtype, on their device; they raise ``ValueError`` naming ``q`` for another
    shape or dtype, or NaN/Inf, and naming ``frame`` for an unknown link.

    Raises:
        ValueError: naming the argument: ``urdf`` not URDF text, malformed, or without a joint;
            ``root`` or ``tip`` not a connected link, or no movable joint between them;
            ``joints`` not movable joints of the chain, duplicated or empty; ``ties`` of unknown,
            active or untied sources; ``fixed`` values of unknown, active or tied joints, or
            outside the joint's limits.
    """

    def __init__(self, urdf: str, root: str, tip: str, *, joints: Sequence[str] | None = None,
                 ties: Mapping[str, object] | None = None, fixed: Mapping[str, float] | None = None,
                 name: str | None = None):
        if not isinstance(urdf, str) or not urdf.lstrip().startswith("<"):
            raise ValueError("urdf: expected URDF text (a str starting with '<'); "
                             "to load a file use Robot.from_urdf(path, root, tip)")
        text = clean_urdf_text(urdf)
        self._urdf_sha256 = hashlib.sha256(urdf.encode("utf-8")).hexdigest()
        robot_name, links, jinfo = parse_urdf(text)
        if not jinfo:
            raise ValueError("urdf: the URDF has no <joint>; a robot needs at least one movable joint")
        chain = full_chain(text)
        self._chain = chain
        self._name = str(name if name is not None else (robot_name or "robot"))
        self._frame_to_idx = {str(k): int(v) for k, v in chain.frame_to_idx.items()}
        self._link_names = tuple(chain.idx_to_frame[i] for i in range(len(self._frame_to_idx)))
        for what, link in (("root", root), ("tip", tip)):
            if not isinstance(link, str) or link not in self._frame_to_idx:
                known = ", ".join(self._link_names[:12]) + (", ..." if len(self._link_names) > 12 else "")
                why = "is not a link of the URDF" if link not in links else \
                    "is not connected to the URDF's kinematic tree"
                raise ValueError(f"{what}: {link!r} {why} (links: {known})")
        self._root, self._tip = root, tip
        self._root_idx, self._tip_idx = self._frame_to_idx[root], self._frame_to_idx[tip]
        self._parents = [[int(i) for i in p] for p in chain.parents_indices]
        # joint of each frame (frame i != chain root is the child link of exactly one joint)
        child_joint = {j.child: j for j in jinfo.values()}
        self._chain_joint_names = tuple(chain.get_joint_parameter_names())

        path = _joints.path_joints(self._parents, self._frame_to_idx, self._link_names, child_joint, root, tip)
        self._joint_names = _joints.active_joints(joints, path, jinfo, ties, self._chain_joint_names, root, tip)
        tie_map = _joints.parse_ties(ties, self._chain_joint_names, self._joint_names)
        fixed = _joints.check_fixed(fixed, self._chain_joint_names, self._joint_names, tie_map, jinfo)
        self._sel_np, self._const_np, self._ties = _joints.joint_map(
            self._chain_joint_names, self._joint_names, tie_map, fixed, jinfo)
        self._lower, self._upper = _joints.joint_limits(self._joint_names, jinfo)

        self._reduced = reduce_chain(self._link_names, self._parents, child_joint, links, jinfo,
                                     self._chain_joint_names, self._sel_np, self._const_np)
        self._root_moves = bool(self._reduced.anc[:, self._reduced.anchor[self._root_idx]].any())
        self._root_is_base = self._root_idx == 0
        self._masses = lump_masses(self._link_names, links, self._reduced)
        self._total_mass = self._masses.total
        self._cache: dict[tuple[torch.dtype, torch.device], _kin.KinematicTensors] = {}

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
        return cls(read_urdf_file(path), root, tip, name=name, **kwargs)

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
    def _tensors(self, dtype: torch.dtype, device: torch.device) -> _kin.KinematicTensors:
        key = (dtype, device)
        t = self._cache.get(key)
        if t is None:
            t = _kin.kinematic_tensors(self._reduced, self._masses, self._sel_np, self._const_np,
                                       self._lower, self._upper, dtype, device)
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
        """The tensors at q's dtype/device and the reduced frames' world poses (K, B, 4, 4)."""
        t = self._tensors(q.dtype, q.device)
        return t, _kin.moving_frames(t, q)

    def _relative(self, T: torch.Tensor, Tr: torch.Tensor | None) -> torch.Tensor:
        """Express (..., B, 4, 4) world poses T in the root frame whose world pose is Tr (B, 4, 4)."""
        return T if Tr is None else relative_pose(T, Tr)

    def _root_pose(self, t: _kin.KinematicTensors, Tk: torch.Tensor) -> torch.Tensor | None:
        return None if self._root_is_base else _kin.frames_world(t, Tk, self._root_idx)

    def _to_root(self, t: _kin.KinematicTensors, a, o, Tr, p, J_lin, J_ang=None):
        """Jacobian(s) of world point p relative to the (possibly moving) root, in root axes."""
        if Tr is None:
            return J_lin, J_ang
        if self._root_moves:
            Jr = _kin.world_jacobian(t, a, o, Tr[:, :3, 3], t.anc[:, t.anchor[self._root_idx]])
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
        return self._relative(_kin.frames_world(t, Tk, f), self._root_pose(t, Tk))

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
        T = self._relative(_kin.frames_world(t, Tk, fi), self._root_pose(t, Tk))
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
        a, o = _kin.dof_geometry(t, Tk)
        p = _kin.frames_world(t, Tk, f)[:, :3, 3]
        Jw = _kin.world_jacobian(t, a, o, p, t.anc[:, t.anchor[f]])
        J_lin, J_ang = self._to_root(t, a, o, self._root_pose(t, Tk), p, Jw[:, :3], Jw[:, 3:])
        return torch.cat([J_lin, J_ang], dim=1)

    def position_derivatives(self, q) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`position` (B, 3), its Jacobian (B, 3, J) and Hessian (B, 3, J, J) in closed
        form, one forward pass, root-frame axes. q: (B, J).

        Raises:
            ValueError: the root moves with q (it hangs below an active joint).
        """
        if self._root_moves:
            raise ValueError(f"robot {self._name!r}: the root {self._root!r} moves with q")
        t, Tk = self._moving(self._check_q(q))
        a, o = _kin.dof_geometry(t, Tk)
        p = _kin.frames_world(t, Tk, self._tip_idx)[:, :3, 3]
        jac, hess = _kin.point_derivatives(t, a, o, p, t.anc[:, t.anchor[self._tip_idx]])
        return _kin.in_root(self._root_pose(t, Tk), p, jac, hess)

    def _com_world(self, q):
        if self._total_mass <= 0.0:
            raise ValueError(f"robot {self._name!r}: the URDF has no <inertial> masses, so no centre of mass")
        t, Tk = self._moving(q)
        cw, c = _kin.com_world(t, Tk, self._total_mass)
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
        a, o = _kin.dof_geometry(t, Tk)
        Jc = _kin.com_world_jacobian(t, a, o, cw, self._total_mass)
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
