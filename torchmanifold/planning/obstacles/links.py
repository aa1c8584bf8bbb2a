"""The robot as a chain of capsules for obstacle checks in fk mode: the origins of its link
frames, joined by segments (the links), each with a radius the user may set.

``link_chain(skill)`` builds it for a Skill whose task point is its robot's tip position (all the
shipped arm and KUKA skills): the chain runs from the base through every link frame to the tip,
in the task coordinates the skill keeps (x, y for the planar arm).
"""
from __future__ import annotations

from typing import Sequence

import torch


class LinkChain:
    """Robot points along every link: (S, D) -> (S, P, m) frame origins, consecutive ones joined
    by a capsule (segment) of radius ``radius[p]`` between points p and p+1.

    Args:
        robot: a :class:`torchmanifold.Robot`; names: the link frames in chain order (base to
            tip); dims: the task coordinates kept; radius: a number (every link) or P−1 numbers
            (task units, >= 0).
    """

    capsules = True

    def __init__(self, robot, names: Sequence[str], dims: Sequence[int], radius=0.0):
        self.robot, self.names, self.dims = robot, list(names), list(dims)
        if len(self.names) < 2:
            raise ValueError(f"link_points: a chain needs at least two link frames, got "
                             f"{self.names!r}")
        r = torch.as_tensor(radius, dtype=torch.float64).reshape(-1)
        if r.numel() == 1:
            r = r.expand(len(self.names) - 1).clone()
        if r.numel() != len(self.names) - 1 or not bool(torch.isfinite(r).all()) \
                or bool((r < 0).any()):
            raise ValueError(f"link_radius: expected a number >= 0 or {len(self.names) - 1} "
                             f"numbers >= 0 (one per link of {self.names}), got {radius!r}")
        self.radius = r

    @property
    def num_links(self) -> int:
        return len(self.names) - 1

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        frames = self.robot.link_frames(q, self.names)
        return torch.stack([frames[n][:, :3, 3][:, self.dims] for n in self.names], 1)

    def __repr__(self) -> str:
        return f"LinkChain({self.names}, dims={self.dims})"


def task_dims(skill, probe: torch.Tensor) -> list[int] | None:
    """The tip-position coordinates a skill's task point is made of, or None when its task is
    not a selection of the tip position (probe: (S, D) states)."""
    robot = getattr(skill, "robot", None)
    if robot is None or not hasattr(robot, "position"):
        return None
    with torch.no_grad():
        x = skill.task(probe)
        p = robot.position(probe)
    dims = []
    for k in range(x.shape[1]):
        match = [j for j in range(p.shape[1]) if torch.allclose(x[:, k], p[:, j], atol=1e-9)]
        if not match:
            return None
        dims.append(match[0])
    return dims


def link_chain(skill, probe: torch.Tensor, radius=0.0, names: Sequence[str] | None = None
               ) -> LinkChain | None:
    """The robot of ``skill`` as a :class:`LinkChain` (every link frame, base to tip), or None
    when the skill's task point is not its robot's tip position."""
    dims = task_dims(skill, probe)
    if dims is None:
        return None
    robot = skill.robot
    if names is None:
        names = _dedup(robot, chain_names(robot), probe[:1])
    return LinkChain(robot, names, dims, radius)


def chain_names(robot) -> list[str]:
    """The link frames on the tree path from the robot's root frame to its tip, in order."""
    names = list(robot.link_names)
    parents = getattr(robot, "_parents", None)
    index = getattr(robot, "_frame_to_idx", None)
    if parents is None or index is None:
        return names
    path = [names[f] for f in parents[index[robot.tip]]] + [robot.tip]
    root = path.index(robot.root) if robot.root in path else 0
    return path[root:]


def _dedup(robot, names: list[str], q: torch.Tensor) -> list[str]:
    """Drop frames whose origin coincides with the previous one's at every configuration (a
    zero-length link, e.g. a joint frame at its parent's origin)."""
    probe = torch.cat([q, q + 0.37, q - 0.61]).to(q)
    with torch.no_grad():
        frames = robot.link_frames(probe, names)
    keep = [names[0]]
    for n in names[1:]:
        if (frames[n][:, :3, 3] - frames[keep[-1]][:, :3, 3]).norm(dim=-1).max() > 1e-9:
            keep.append(n)
    return keep


__all__ = ["LinkChain", "link_chain", "task_dims"]
