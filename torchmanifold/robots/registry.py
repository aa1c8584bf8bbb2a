"""Named robots of the paper: ``load_robot("arm3" | "kuka" | "nao")``.

The URDFs of arm3 and kuka are package data (``torchmanifold/robots/urdf/*.urdf``); NAO's URDF is
read from the ``qibullet`` package (``qibullet/robot_data/nao.urdf``, H25 V5) without importing
qibullet (that would import pybullet). Nothing is downloaded.

Robots are cached: ``load_robot(name)`` returns the same read-only :class:`Robot` object each time
(its properties hand out copies, and it has no mutators), so loading is cheap after the first call.
"""
from __future__ import annotations

import functools
import importlib.resources
from pathlib import Path

from torchmanifold._extras import locate
from torchmanifold.robots.robot import Robot

__all__ = ["load_robot", "available_robots", "NAO_LEG_JOINTS", "NAO_FIXED_POSE"]

#: NAO's 11 independent leg coordinates (RHipYawPitch is tied to LHipYawPitch).
NAO_LEG_JOINTS = ("LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
                  "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll")

#: Constant pose of NAO's non-leg joints (radians): head straight, arms hanging beside the body
#: slightly forward and out, elbows a little bent, hands closed. Every value is inside the URDF
#: limits. Fingers/thumbs follow LHand/RHand through the URDF's <mimic> tags (closed: 0).
NAO_FIXED_POSE = {
    "HeadYaw": 0.0, "HeadPitch": 0.0,
    "LShoulderPitch": 1.4, "LShoulderRoll": 0.2, "LElbowYaw": -1.2, "LElbowRoll": -0.5,
    "LWristYaw": 0.0, "LHand": 0.0,
    "RShoulderPitch": 1.4, "RShoulderRoll": -0.2, "RElbowYaw": 1.2, "RElbowRoll": 0.5,
    "RWristYaw": 0.0, "RHand": 0.0,
}


def _package_urdf(filename: str) -> Path:
    return Path(str(importlib.resources.files("torchmanifold.robots") / "urdf" / filename))


def nao_urdf_path() -> Path:
    """Path of the NAO URDF shipped by qibullet (found without importing qibullet).

    Raises:
        MissingExtraError: qibullet (the ``nao`` extra) is not installed.
    """
    path = locate("qibullet", "robot 'nao' (qibullet/robot_data/nao.urdf)") / "robot_data" / "nao.urdf"
    if not path.is_file():
        raise ModuleNotFoundError(f"robot 'nao': qibullet is installed but {path} is missing", name="qibullet")
    return path


def _arm3() -> Robot:
    return Robot.from_urdf(_package_urdf("arm3.urdf"), "base", "tip", name="arm3")


def _kuka() -> Robot:
    return Robot.from_urdf(_package_urdf("kuka_lwr.urdf"), "base", "tip", name="kuka")


def _nao() -> Robot:
    """NAO H25 V5: dof = 11 independent coordinates of the 12 leg joints.

    Root ``torso``, tip ``l_sole``; ``r_sole`` and every other link are available through
    ``frame``/``jacobian(frame=...)``. RHipYawPitch := LHipYawPitch (one motor on the real robot);
    the other joints hold :data:`NAO_FIXED_POSE`.
    """
    return Robot.from_urdf(nao_urdf_path(), "torso", "l_sole", name="nao", joints=NAO_LEG_JOINTS,
                           ties={"RHipYawPitch": "LHipYawPitch"}, fixed=NAO_FIXED_POSE)


_BUILDERS = {"arm3": _arm3, "kuka": _kuka, "nao": _nao}


def available_robots() -> list[str]:
    """Names accepted by :func:`load_robot`."""
    return list(_BUILDERS)


@functools.lru_cache(maxsize=None)
def _load(name: str) -> Robot:
    return _BUILDERS[name]()


def load_robot(name: str) -> Robot:
    """Load a named robot.

    Args:
        name: ``"arm3"`` (planar 3-link arm, J=3), ``"kuka"`` (KUKA LWR, J=7) or ``"nao"``
            (NAO legs, J=11).

    Returns:
        The shared, read-only :class:`Robot` for that name.

    Raises:
        ValueError: unknown name.
        ModuleNotFoundError: ``"nao"`` without qibullet installed.
    """
    if not isinstance(name, str) or name not in _BUILDERS:
        raise ValueError(f"name: unknown robot {name!r}; known robots: {available_robots()}")
    return _load(name)
