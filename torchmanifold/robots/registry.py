"""Robots from configs: ``robot_from_config(spec)``, and the paper's named robots as instances of
the same schema: ``load_robot("arm3" | "kuka" | "nao")``.

A robot config (``configs/robot/<name>.yaml``, or a plain dict) names a URDF and the chain::

    name: planar4                 # a label (required)
    urdf: robots/planar4.urdf     # the URDF file (required), see resolve_urdf
    root: base                    # link every pose is expressed in (required)
    tip: tip                      # end-effector link (required)
    joints: [j1, j2, j3]          # optional: the active joints, in state order (default: the
                                  # movable joints on the path root -> tip)
    fixed: {j4: 0.3}              # optional: values of joints that are neither active nor tied
    ties: {j5: j1}                # optional: joint -> source joint, or [source, multiplier, offset]
    skill: reach4                 # optional: the robot's default skill (used by train.py)
    model_defaults: {d: 3}        # optional: the model's defaults for this robot (train.py)

``urdf`` is an absolute path, a path relative to a base directory (the config file's own
directory, see :func:`torchmanifold.pipeline.config`), or ``package://<python package>/<path>``:
a file inside an installed Python package, found without importing it (``package://qibullet/
robot_data/nao.urdf``). The URDFs of arm3 and kuka are package data
(``torchmanifold/robots/urdf/*.urdf``); NAO's is read from the ``qibullet`` package (H25 V5).
Nothing is downloaded.

Named robots are cached: ``load_robot(name)`` returns the same read-only :class:`Robot` object each
time (its properties hand out copies, and it has no mutators), so loading is cheap after the first
call.
"""
from __future__ import annotations

import copy
import functools
import importlib.util
import os
from pathlib import Path
from typing import Mapping, Sequence

from torchmanifold._extras import EXTRAS, locate
from torchmanifold.robots.robot import Robot

__all__ = ["load_robot", "available_robots", "robot_config", "robot_from_config",
           "resolve_urdf", "check_robot_config", "NAO_LEG_JOINTS", "NAO_FIXED_POSE",
           "ROBOT_KEYS", "PACKAGE_PREFIX"]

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

PACKAGE_PREFIX = "package://"
#: keys a robot config may hold (others are an error: a typo should not pass silently)
ROBOT_KEYS = ("name", "urdf", "root", "tip", "joints", "fixed", "ties", "skill",
              "model_defaults", "urdf_path", "urdf_sha256")

# the paper's robots, in the schema above (configs/robot/<name>.yaml hold the same; a test
# checks that they agree)
_CONFIGS: dict[str, dict] = {
    "arm3": {"name": "arm3", "urdf": "package://torchmanifold/robots/urdf/arm3.urdf",
             "root": "base", "tip": "tip", "skill": "arm3_min_norm"},
    "kuka": {"name": "kuka", "urdf": "package://torchmanifold/robots/urdf/kuka_lwr.urdf",
             "root": "base", "tip": "tip", "skill": "kuka_tray",
             "model_defaults": {"d": 4, "num_kernels": 20}},
    # NAO H25 V5: dof = 11 independent coordinates of the 12 leg joints. Root torso, tip l_sole;
    # r_sole and every other link through frame/jacobian(frame=...). RHipYawPitch := LHipYawPitch
    # (one motor on the real robot); the other joints hold NAO_FIXED_POSE.
    "nao": {"name": "nao", "urdf": "package://qibullet/robot_data/nao.urdf",
            "root": "torso", "tip": "l_sole", "joints": list(NAO_LEG_JOINTS),
            "ties": {"RHipYawPitch": "LHipYawPitch"}, "fixed": dict(NAO_FIXED_POSE),
            "skill": "nao_balance", "model_defaults": {"d": 4, "num_kernels": 20}},
}


def available_robots() -> list[str]:
    """Names accepted by :func:`load_robot` (``"arm3"``, ``"kuka"``, ``"nao"``), in a new
    list; listing them needs no optional extra."""
    return list(_CONFIGS)


def robot_config(name: str) -> dict:
    """The config dict of a named robot (a copy).

    Raises:
        ValueError: unknown name.
    """
    if not isinstance(name, str) or name not in _CONFIGS:
        raise ValueError(f"name: unknown robot {name!r}; known robots: {available_robots()}")
    return copy.deepcopy(_CONFIGS[name])


def _package_file(spec: str, key: str) -> Path:
    """``package://pkg/rel/path`` -> the file inside the installed package ``pkg`` (its first
    search location), located with importlib's finder so the package is not imported."""
    rest = spec[len(PACKAGE_PREFIX):]
    pkg, _, rel = rest.partition("/")
    if not pkg or not rel or not pkg.isidentifier():
        raise ValueError(f"{key}: {spec!r}: expected package://<python package>/<path inside it>")
    if pkg in EXTRAS:      # an optional package: the error names the extra that installs it
        return locate(pkg, key) / rel
    found = importlib.util.find_spec(pkg)
    if found is None or not found.submodule_search_locations:
        raise ValueError(f"{key}: {spec!r}: the Python package {pkg!r} is not installed")
    return Path(list(found.submodule_search_locations)[0]) / rel


def resolve_urdf(spec, base_dirs: Sequence[str | os.PathLike] = (), key: str = "urdf") -> Path:
    """The absolute path of a config's ``urdf`` entry.

    Args:
        spec: an absolute path, ``package://<package>/<path>``, or a relative path.
        base_dirs: directories a relative path is tried against, in order (the config file's
            own directory first); the working directory is tried last.
        key: the config key, for messages.

    Returns:
        The absolute path of an existing file.

    Raises:
        ValueError: not a string, an uninstalled package, or no such file (naming where it was
            looked for).
    """
    if not isinstance(spec, (str, os.PathLike)) or not str(spec):
        raise ValueError(f"{key}: expected the path of a URDF file, got {spec!r}")
    spec = str(spec)
    if spec.startswith(PACKAGE_PREFIX):
        candidates = [_package_file(spec, key)]
    else:
        p = Path(spec).expanduser()
        candidates = [p] if p.is_absolute() else [Path(b) / p for b in base_dirs] + [Path.cwd() / p]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    tried = ", ".join(str(c) for c in candidates)
    raise ValueError(f"{key}: URDF file {spec!r} does not exist (looked for {tried})")


def _names(key: str, value) -> list[str]:
    if isinstance(value, str) or not isinstance(value, Sequence) or not all(
            isinstance(v, str) for v in value):
        raise ValueError(f"{key}: expected a list of joint names, got {value!r}")
    return list(value)


def check_robot_config(spec: Mapping) -> dict:
    """Check the keys and value types of a robot config (not the URDF itself).

    Returns:
        A plain dict copy of ``spec``.

    Raises:
        ValueError: not a mapping, a missing or unknown key, or a value of the wrong type.
    """
    if not isinstance(spec, Mapping):
        raise ValueError(f"robot: expected a mapping with keys name, urdf, root, tip, got {spec!r}")
    spec = copy.deepcopy(dict(spec))
    unknown = sorted(set(spec) - set(ROBOT_KEYS))
    if unknown:
        raise ValueError(f"robot.{unknown[0]}: unknown key; a robot config has keys "
                         f"{', '.join(ROBOT_KEYS[:9])}")
    for key in ("name", "urdf", "root", "tip"):
        if not isinstance(spec.get(key), str) or not spec[key]:
            raise ValueError(f"robot.{key}: required, expected a string, got {spec.get(key)!r}")
    if spec.get("joints") is not None:
        spec["joints"] = _names("robot.joints", spec["joints"])
    for key in ("fixed", "ties"):
        if spec.get(key) is not None and not isinstance(spec[key], Mapping):
            raise ValueError(f"robot.{key}: expected a mapping joint -> value, got {spec[key]!r}")
    if spec.get("skill") is not None and not isinstance(spec["skill"], str):
        raise ValueError(f"robot.skill: expected a skill name, got {spec['skill']!r}")
    return spec


def robot_from_config(spec: Mapping, base_dirs: Sequence[str | os.PathLike] = ()) -> Robot:
    """Build a :class:`Robot` from a robot config (see the module docstring).

    Args:
        spec: the config, a plain mapping.
        base_dirs: where a relative ``urdf`` is looked for (the config file's directory first);
            the working directory is tried last. A config that records ``urdf_path`` (the
            resolved path, as checkpoints do) is read from there when that file exists, and one
            that records ``urdf_sha256`` must match the file's content hash.

    Returns:
        The robot, named ``spec["name"]``.

    Raises:
        ValueError: naming the key: a missing/unknown key, a URDF that does not exist or does not
            parse, a root/tip link or a joint that is not in the URDF, a fixed value outside its
            joint's limits, a URDF whose hash differs from ``urdf_sha256``.
    """
    spec = check_robot_config(spec)
    saved = spec.get("urdf_path")
    if saved and Path(saved).is_file():     # the path resolved when the config was first used
        path = Path(saved)
    else:
        path = resolve_urdf(spec["urdf"], base_dirs, key="robot.urdf")
    ties = None
    if spec.get("ties"):
        ties = {j: (v if isinstance(v, str) else tuple(v)) for j, v in spec["ties"].items()}
    try:
        robot = Robot.from_urdf(path, spec["root"], spec["tip"], name=spec["name"],
                               joints=spec.get("joints"), ties=ties,
                               fixed=spec.get("fixed") or None)
    except ValueError as exc:         # Robot names its argument: root, tip, joints, urdf, ...
        key, _, why = str(exc).partition(": ")
        raise ValueError(f"robot.{'urdf' if key == 'path' else key}: {why} (URDF {path})"
                         ) from None
    want = spec.get("urdf_sha256")
    if want is not None and want != robot.urdf_sha256:
        raise ValueError(
            f"robot.urdf_sha256: the URDF {path} has SHA-256 {robot.urdf_sha256[:12]}..., but the "
            f"config records {str(want)[:12]}... (the file the model was trained on has changed "
            f"since); restore that URDF, or train a new model on the current one")
    return robot


def nao_urdf_path() -> Path:
    """Path of the NAO URDF shipped by qibullet (found without importing qibullet).

    Raises:
        MissingExtraError: qibullet (the ``nao`` extra) is not installed.
    """
    try:
        return resolve_urdf(_CONFIGS["nao"]["urdf"], key="robot 'nao'")
    except ValueError as exc:
        raise ModuleNotFoundError(str(exc), name="qibullet") from None


@functools.lru_cache(maxsize=None)
def _load(name: str) -> Robot:
    if name == "nao":
        nao_urdf_path()          # ModuleNotFoundError without qibullet, as before
    return robot_from_config(_CONFIGS[name])


def load_robot(name: str) -> Robot:
    """Load a named robot.

    Args:
        name: ``"arm3"`` (planar 3-link arm, J=3), ``"kuka"`` (KUKA LWR, J=7) or ``"nao"``
            (NAO legs, J=11).

    Returns:
        Robot: the shared, read-only robot of that name.

    Raises:
        ValueError: an unknown name (naming ``name``, listing the known ones).
        MissingExtraError: ``"nao"`` without qibullet (the ``nao`` extra) installed; a
            ``ModuleNotFoundError``.
    """
    if not isinstance(name, str) or name not in _CONFIGS:
        raise ValueError(f"name: unknown robot {name!r}; known robots: {available_robots()}")
    return _load(name)
