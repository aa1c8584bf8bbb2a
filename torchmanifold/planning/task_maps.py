"""Task maps for the planners: a task map's points and its Jacobian.

A task map takes states (S, D) to task points (S, m) (the task point) or (S, P, m) (robot
points, fk mode); the planners evaluate it and, for manifold inverse kinematics, its Jacobian.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch


def _task_points(task: Callable, q: torch.Tensor) -> torch.Tensor:
    """task(q) as robot points: (S, D) -> (S, P, m)."""
    x = task(q)
    return x[:, None] if x.dim() == 2 else x


def task_jacobian(task: Callable, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The task point and its Jacobian by autograd, one backward pass per task coordinate.

    Args:
        task: (S, D) -> (S, m), differentiable; q: (S, D).

    Returns:
        ((S, m) task points, (S, m, D) Jacobians).
    """
    with torch.enable_grad():
        q = q.detach().requires_grad_(True)
        x = task(q)
        rows = [torch.autograd.grad(x[:, k].sum(), q, retain_graph=k + 1 < x.shape[1])[0]
                for k in range(x.shape[1])]
    return x.detach(), torch.stack(rows, 1)


def link_points(robot, links: Sequence[str], dims: Sequence[int] | None = None) -> Callable:
    """A robot-points map for fk mode: the origins of named link frames.

    Args:
        robot: a :class:`torchmanifold.Robot`; links: link names (see ``robot.link_names``).
        dims: the task coordinates kept, e.g. (0, 1) for a planar arm; default all three.

    Returns:
        points(q): (S, D) -> (S, P, m) with P = len(links).
    """
    links = list(links)
    dims = list(dims) if dims is not None else [0, 1, 2]

    def points(q):
        frames = robot.link_frames(q, links)
        return torch.stack([frames[n][:, :3, 3][:, dims] for n in links], 1)

    return points


__all__ = ["link_points", "task_jacobian"]
