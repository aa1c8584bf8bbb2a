"""Baselines the paper compares against: quintic interpolation in joint space (Table I)."""
from .quintic import QuinticController, QuinticSettings, QuinticTrajectory, quintic

__all__ = ["QuinticController", "QuinticSettings", "QuinticTrajectory", "quintic"]
