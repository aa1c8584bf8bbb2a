"""Joint roles of a :class:`~torchmanifold.robots.robot.Robot`: active, tied, fixed, and limits.

Every movable joint of the kinematic tree takes a value that is an affine function of the state
q (B, J) of active joints: ``values = q @ sel.T + const``, with ``sel`` (n_chain, J) and ``const``
(n_chain,). An active joint copies its column of q; a tied joint (explicit tie or URDF
``<mimic>``) follows its source with a multiplier and offset; every other joint holds a constant.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
import torch

from torchmanifold.robots.urdf import MOVABLE, JointInfo


def path_joints(parents: list[list[int]], frame_to_idx: Mapping[str, int], link_names: Sequence[str],
                child_joint: Mapping[str, JointInfo], root: str, tip: str) -> list[str]:
    """Joint names on the tree path root -> tip (upwards from root, then down to tip)."""
    pr = parents[frame_to_idx[root]]
    pt = parents[frame_to_idx[tip]]
    n = 0
    while n < min(len(pr), len(pt)) and pr[n] == pt[n]:
        n += 1
    up = [child_joint[link_names[f]].name for f in reversed(pr[n:])]
    down = [child_joint[link_names[f]].name for f in pt[n:]]
    return up + down


def active_joints(joints: Sequence[str] | None, path: list[str], jinfo: Mapping[str, JointInfo],
                  ties: Mapping[str, object] | None, chain_joint_names: Sequence[str],
                  root: str, tip: str) -> tuple[str, ...]:
    """The active joint names: ``joints`` checked against the chain, or by default the movable,
    untied, non-mimicking joints of ``path`` (the tree path root -> tip)."""
    if joints is None:
        joints = [j for j in path if jinfo[j].type in MOVABLE and (ties is None or j not in ties)
                  and jinfo[j].mimic is None]
        if not joints:
            raise ValueError(f"root/tip: there is no movable joint on the path {root!r} -> {tip!r}")
    joints = list(joints)
    for j in joints:
        if j not in chain_joint_names:
            raise ValueError(f"joints: {j!r} is not a movable joint of the chain "
                             f"(movable joints: {list(chain_joint_names)})")
    if len(set(joints)) != len(joints):
        raise ValueError(f"joints: duplicate names in {joints}")
    if not joints:
        raise ValueError("joints: expected at least one active joint")
    return tuple(joints)


def parse_ties(ties: Mapping[str, object] | None, chain_joint_names: Sequence[str],
               joints: Sequence[str]) -> dict[str, tuple[str, float, float]]:
    """``{joint: (source, multiplier, offset)}`` from ``{joint: source}`` or
    ``{joint: (source, multiplier, offset)}``; a source must be an active joint."""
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
        if j not in chain_joint_names:
            raise ValueError(f"ties: {j!r} is not a movable joint of the chain")
        if j in joints:
            raise ValueError(f"ties: {j!r} is an active joint; it cannot also be tied")
        if src not in joints:
            raise ValueError(f"ties: {j!r} follows {src!r}, which is not an active joint {list(joints)}")
        tie_map[j] = (src, mult, off)
    return tie_map


def check_fixed(fixed: Mapping[str, float] | None, chain_joint_names: Sequence[str],
                joints: Sequence[str], tie_map: Mapping[str, tuple], jinfo: Mapping[str, JointInfo]
                ) -> dict[str, float]:
    """``fixed`` as ``{joint: float}``, each a chain joint that is neither active nor tied, within
    its URDF limits."""
    out = dict(fixed or {})
    for j, v in out.items():
        if j not in chain_joint_names:
            raise ValueError(f"fixed: {j!r} is not a movable joint of the chain")
        if j in joints or j in tie_map:
            raise ValueError(f"fixed: {j!r} is active or tied; it cannot also be fixed")
        v = float(v)
        lim = jinfo[j].limits
        if not math.isfinite(v) or (lim is not None and not (lim[0] <= v <= lim[1])):
            raise ValueError(f"fixed: {j!r} = {v} is outside its limits {lim}")
        out[j] = v
    return out


def joint_map(chain_joint_names: Sequence[str], joints: Sequence[str],
              tie_map: Mapping[str, tuple[str, float, float]], fixed: Mapping[str, float],
              jinfo: Mapping[str, JointInfo]):
    """The affine map from active joints to every chain joint.

    Untied joints without a ``fixed`` value hold 0, or the limit nearest to 0 when 0 is outside
    their limits; a ``<mimic>`` joint follows its source's value (active, tied or constant).

    Returns:
        ``(sel, const, tied)``: sel (n_chain, J) and const (n_chain,) float64 arrays, and
        ``{joint: (active source, multiplier, offset)}`` for every chain joint tied to an active one.

    Raises:
        ValueError: ``<mimic>`` tags that form a cycle.
    """
    n_chain, J = len(chain_joint_names), len(joints)
    act = {j: i for i, j in enumerate(joints)}
    chain_set = set(chain_joint_names)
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
        elif jinfo[j].mimic is not None and jinfo[j].mimic[0] in chain_set:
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
    return sel, const, tied


def joint_limits(joints: Sequence[str], jinfo: Mapping[str, JointInfo]) -> tuple[torch.Tensor, torch.Tensor]:
    """(J,) float64 lower and upper limits of the active joints: the URDF ``<limit>``, or
    [-pi, pi] for a continuous joint or a revolute one without lower/upper.

    Raises:
        ValueError: an active prismatic joint without limits.
    """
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
    return torch.tensor(lower, dtype=torch.float64), torch.tensor(upper, dtype=torch.float64)
