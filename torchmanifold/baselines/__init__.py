"""Baselines the paper compares against: quintic interpolation in joint space (Table I),
GMM/GMR and DMPs learnt from demonstrations (Tables III–IV).

The quintic planner is part of the core; the GMR and DMP baselines need the ``lfd`` extra
(``pip install 'torchmanifold[lfd]'``) and their modules load on first access of their names.
"""
from importlib import import_module

from .quintic import QuinticController, QuinticSettings, QuinticTrajectory, quintic

_LAZY = {"DMPBaseline": ".dmp", "DMPRollout": ".dmp", "DMPSettings": ".dmp",
         "GMRBaseline": ".gmr", "GMRRollout": ".gmr", "GMRSettings": ".gmr"}

__all__ = ["DMPBaseline", "DMPRollout", "DMPSettings", "GMRBaseline", "GMRRollout", "GMRSettings",
           "QuinticController", "QuinticSettings", "QuinticTrajectory", "quintic"]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
