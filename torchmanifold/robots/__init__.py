"""Robot models: URDF -> pytorch-kinematics chain with batched FK, Jacobians, limits and CoM.

pytorch-kinematics is imported only inside this subpackage.
"""
from torchmanifold.robots.robot import Robot
from torchmanifold.robots.transforms import rpy
from torchmanifold.robots.registry import available_robots, load_robot

__all__ = ["Robot", "load_robot", "available_robots", "rpy"]
