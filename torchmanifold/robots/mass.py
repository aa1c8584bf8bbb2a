"""Link masses of a robot lumped per reduced frame, for its centre of mass.

Within a reduced frame every attached link is rigid, so its links' masses add up to one point
mass at their common centre of mass, in that frame's coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from torchmanifold.robots.reduction import ReducedChain
from torchmanifold.robots.urdf import LinkInfo


@dataclass(frozen=True)
class LumpedMasses:
    """L point masses, one per reduced frame that carries mass (float64 numpy)."""
    frames: list                # (L,) reduced frames carrying mass
    masses: np.ndarray          # (L,) lumped masses (kg)
    coms: np.ndarray            # (L, 3) lumped centres of mass in their reduced frame
    total: float                # sum of all link masses (kg)


def lump_masses(link_names: Sequence[str], links: Mapping[str, LinkInfo],
                reduced: ReducedChain) -> LumpedMasses:
    """The URDF ``<inertial>`` masses of ``link_names`` (F frames) lumped per reduced frame."""
    K = reduced.num_frames
    Mk, Sk = np.zeros(K), np.zeros((K, 3))
    for f, lname in enumerate(link_names):
        link = links.get(lname)
        if link is not None and link.mass > 0.0:
            k = reduced.anchor[f]
            C = reduced.const_T[f]
            Mk[k] += link.mass
            Sk[k] += link.mass * (C[:3, :3] @ link.com + C[:3, 3])
    frames = [k for k in range(K) if Mk[k] > 0.0]
    return LumpedMasses(frames=frames, masses=Mk[frames],
                        coms=(Sk[frames] / Mk[frames, None]).reshape(-1, 3), total=float(Mk.sum()))
