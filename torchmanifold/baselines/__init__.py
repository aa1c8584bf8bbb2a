"""Baselines the paper compares against: quintic interpolation in joint space (Table I),
GMM/GMR and DMPs learnt from demonstrations (Tables III–IV)."""
from .dmp import DMPBaseline, DMPRollout, DMPSettings
from .gmr import GMRBaseline, GMRRollout, GMRSettings
from .quintic import QuinticController, QuinticSettings, QuinticTrajectory, quintic

__all__ = ["DMPBaseline", "DMPRollout", "DMPSettings", "GMRBaseline", "GMRRollout", "GMRSettings",
           "QuinticController", "QuinticSettings", "QuinticTrajectory", "quintic"]
