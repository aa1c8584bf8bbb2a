"""Baselines the paper compares against: quintic interpolation in joint space (Table I),
GMM/GMR and DMPs learnt from demonstrations (Tables III–IV).

The quintic planner is part of the core; the GMR and DMP baselines need the ``lfd`` extra
(``pip install 'torchmanifold[lfd]'``) and their modules load on first access of their names.
"""
from .._lazy import lazy_names
from .quintic import QuinticController, QuinticSettings, QuinticTrajectory, quintic

_LAZY = {"DMPBaseline": ".dmp", "DMPRollout": ".dmp", "DMPSettings": ".dmp",
         "GMRBaseline": ".gmr", "GMRRollout": ".gmr", "GMRSettings": ".gmr"}

__all__ = ["DMPBaseline", "DMPRollout", "DMPSettings", "GMRBaseline", "GMRRollout", "GMRSettings",
           "QuinticController", "QuinticSettings", "QuinticTrajectory", "quintic"]


__getattr__, __dir__ = lazy_names(__name__, _LAZY, globals(), __all__)
