"""Task maps for the planners: a task map's points and its Jacobian.

A task map takes states (S, D) to task points (S, m) (the task point) or (S, P, m) (robot
points, fk mode); the planners evaluate it and, for manifold inverse kinematics, its Jacobian
(:class:`TaskMap`): analytic for a map that is a robot's tip position (a shipped Skill's task),
by autograd for any other differentiable callable.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch

from ..robots.kinematics import position_jacobian
from ..robots.robot import Robot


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


class TaskMap:
    """A task map (S, D) -> (S, m) with its Jacobian.

    Build one with :meth:`of`. ``key`` identifies the map (two TaskMaps of the same skill or
    callable have equal keys), for caches of its values.

    Attributes:
        fn: the map as given (a callable); key: a hashable identity of the map.
        robot: the robot whose tip position the map is (analytic Jacobian), or None (autograd).
    """

    def __init__(self, fn: Callable, key, robot: Robot | None = None):
        self.fn, self.key, self.robot = fn, key, robot

    @classmethod
    def of(cls, task, name: str = "task") -> "TaskMap":
        """The map of ``task``: a Skill (its ``task``), a Skill's ``task`` method, a Robot's
        ``position`` method, or any callable (S, D) -> (S, m) differentiable by autograd.

        Raises:
            TypeError: naming ``name``: neither a Skill nor a callable.
        """
        if isinstance(task, TaskMap):
            return task
        if not callable(task) and callable(getattr(task, "task", None)):
            task = task.task                                            # a Skill
        if not callable(task):
            raise TypeError(f"{name}: expected a Skill or a callable (S, D) -> (S, m), got "
                            f"{type(task).__name__}")
        owner, func = getattr(task, "__self__", None), getattr(task, "__func__", None)
        inner = task
        if owner is not None and getattr(func, "__qualname__", "") == "Skill.task" \
                and callable(getattr(owner, "_task", None)):
            inner = owner._task                 # Skill.task itself (not a subclass's override)
        robot = getattr(inner, "__self__", None)
        if isinstance(robot, Robot) and getattr(inner, "__func__", None) is Robot.position:
            return cls(task, ("position", id(robot)), robot)
        key = (id(owner), func) if owner is not None and func is not None else id(task)
        return cls(task, key)

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """Task points: (S, D) -> (S, m)."""
        if self.robot is not None:
            return position_jacobian(self.robot, q)[0]
        return self.fn(q)

    def value_and_jacobian(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """((S, m) task points, (S, m, D) Jacobians) at q (S, D), detached."""
        if self.robot is not None:
            return position_jacobian(self.robot, q)
        return task_jacobian(self.fn, q)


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


__all__ = ["TaskMap", "link_points", "task_jacobian"]
