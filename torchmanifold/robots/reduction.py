"""Chain reduction: the joints that never move folded into constant transforms.

The reduced chain is a float64 pytorch-kinematics chain holding only the URDF root and the frames
of active/tied joints (NAO: 13 frames instead of 79); every other link frame is rigidly attached
to its nearest reduced ancestor (its *anchor*) by a constant transform.

Shapes: F link frames of the URDF tree, K reduced frames, R chain dofs (active and tied joints),
J active joints.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import torch

from torchmanifold.robots.transforms import joint_motion
from torchmanifold.robots.urdf import JointInfo, LinkInfo


@dataclass(frozen=True)
class ReducedChain:
    """The reduced chain of a robot and how each link frame hangs off it (float64 numpy)."""
    chain: object               # pk.Chain: frame 0 = URDF root, then the frames that move
    sel: np.ndarray             # (R, J) reduced-chain joint vector = q @ sel.T + const
    const: np.ndarray           # (R,)
    anchor: np.ndarray          # (F,) reduced frame each link frame is rigidly attached to
    const_T: np.ndarray         # (F, 4, 4) constant anchor -> link frame transforms
    dof_frames: list            # (R,) reduced frame index of each chain dof
    dof_axes: np.ndarray        # (R, 3) axes in their frames
    dof_rev: list               # (R,) bool, revolute (else prismatic)
    anc: np.ndarray             # (R, K) 1 where dof r moves reduced frame k

    @property
    def num_frames(self) -> int:
        """K, the number of reduced frames."""
        return self.anc.shape[1]


def reduce_chain(link_names: Sequence[str], parents: list[list[int]],
                 child_joint: Mapping[str, JointInfo], links: Mapping[str, LinkInfo],
                 jinfo: Mapping[str, JointInfo], chain_joint_names: Sequence[str],
                 sel: np.ndarray, const: np.ndarray) -> ReducedChain:
    """Fold every joint that is neither active nor tied, at its constant value, into constant
    transforms, and build the reduced chain of the rest.

    Args:
        link_names: F link frame names in pytorch-kinematics' frame order (parents first).
        parents: F ancestor index lists (root first, the frame itself last).
        child_joint: ``{link: joint}`` for every link but the root.
        links, jinfo: the URDF's links and joints.
        chain_joint_names: n_chain movable joint names, in the rows' order of sel/const.
        sel, const: (n_chain, J), (n_chain,) the joint map (a joint with a zero row is constant).
    """
    F = len(link_names)
    cj_index = {n: k for k, n in enumerate(chain_joint_names)}
    axis_of = {j: jinfo[j].axis for j in chain_joint_names}
    rel_set = {chain_joint_names[k] for k in range(len(chain_joint_names)) if np.any(sel[k] != 0.0)}
    value_of = {j: float(const[k]) for k, j in enumerate(chain_joint_names)}
    fjoint = [None] + [child_joint[link_names[f]] for f in range(1, F)]
    parent_of = [-1] + [p[-2] for p in parents[1:]]
    kept = [0] + [f for f in range(1, F) if fjoint[f].name in rel_set]   # parents precede children
    kept_pos = {f: i for i, f in enumerate(kept)}
    anchor = np.zeros(F, dtype=np.int64)     # nearest kept ancestor (inclusive), as a kept index
    const_T = np.tile(np.eye(4), (F, 1, 1))  # anchor frame -> frame f, constant
    red_parent, red_offset = [-1] * len(kept), [np.eye(4)] * len(kept)
    for f in range(1, F):
        ji = fjoint[f]
        link = links.get(link_names[f])
        base = const_T[parent_of[f]] @ (link.origin if (link is not None and link.origin is not None)
                                        else np.eye(4)) @ ji.origin
        if f in kept_pos:
            anchor[f] = kept_pos[f]
            red_parent[kept_pos[f]] = int(anchor[parent_of[f]])
            red_offset[kept_pos[f]] = base
        else:
            anchor[f] = anchor[parent_of[f]]
            const_T[f] = base @ joint_motion(ji.type, axis_of.get(ji.name), value_of.get(ji.name, 0.0))
    red = build_reduced_chain([link_names[f] for f in kept], red_parent, red_offset,
                               [None] + [fjoint[f] for f in kept[1:]])
    # reduced chain joint order -> rows of sel
    red_order = list(red.get_joint_parameter_names())
    red_rows = [cj_index[j] for j in red_order]
    red_frame_of = {red.idx_to_frame[i]: i for i in range(len(kept))}
    kept_to_red = np.array([red_frame_of[link_names[f]] for f in kept])
    frame_of_joint = {child_joint[link_names[f]].name: f for f in range(1, F)}
    dof_frames = [red_frame_of[link_names[frame_of_joint[j]]] for j in red_order]
    red_parents = [[int(i) for i in p] for p in red.parents_indices]
    K = len(kept)
    anc = np.zeros((len(red_order), K))                                  # dof r moves reduced frame k
    for k in range(K):
        on = set(red_parents[k])
        for r, fr in enumerate(dof_frames):
            anc[r, k] = fr in on
    return ReducedChain(
        chain=red, sel=sel[red_rows], const=const[red_rows], anchor=kept_to_red[anchor], const_T=const_T,
        dof_frames=dof_frames, dof_axes=np.array([axis_of[j] for j in red_order]).reshape(-1, 3),
        dof_rev=[jinfo[j].type != "prismatic" for j in red_order], anc=anc)


def build_reduced_chain(names, parent, offset, joints) -> "pk.Chain":
    """A float64 pytorch-kinematics chain of the frames that move (the rest folded into offsets).

    Args:
        names: K frame (link) names; names[0] is the root; parents precede children.
        parent: K parent positions (-1 for the root).
        offset: K (4, 4) float64 transforms parent frame -> joint frame (before the joint's motion).
        joints: K ``JointInfo`` (None for the root).
    """
    import pytorch_kinematics as pk   # on first use: importing it imports matplotlib.pyplot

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
