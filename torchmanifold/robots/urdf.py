"""Reading a URDF: joints (type, origin, axis, limits, mimic) and links (mass, CoM) in float64."""
from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_TRANSMISSION = re.compile(r"<transmission\b.*?</transmission\s*>|<transmission\b[^>]*/>", re.S)
_XML_DECL = re.compile(r"^\s*<\?xml[^>]*\?>")
MOVABLE = ("revolute", "continuous", "prismatic")
SUPPORTED = MOVABLE + ("fixed",)


def _floats(text: str | None, default, what: str) -> np.ndarray:
    if text is None:
        return np.asarray(default, dtype=np.float64)
    try:
        vals = [float(v) for v in text.split()]
    except ValueError:
        raise ValueError(f"urdf: {what}: expected numbers, got {text!r}") from None
    if len(vals) != len(default):
        raise ValueError(f"urdf: {what}: expected {len(default)} numbers, got {text!r}")
    return np.asarray(vals, dtype=np.float64)


def _origin_matrix(elem: ET.Element | None, what: str) -> np.ndarray:
    """4x4 float64 transform of a URDF ``<origin xyz rpy>`` (R = Rz(y) Ry(p) Rx(r))."""
    T = np.eye(4)
    if elem is None:
        return T
    xyz = _floats(elem.get("xyz"), (0.0, 0.0, 0.0), f"{what} origin xyz")
    r, p, y = _floats(elem.get("rpy"), (0.0, 0.0, 0.0), f"{what} origin rpy")
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    T[:3, 3] = xyz
    return T


@dataclass(frozen=True)
class JointInfo:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray          # (4, 4)
    axis: np.ndarray            # (3,) unit
    limits: tuple[float, float] | None
    mimic: tuple[str, float, float] | None   # (source joint, multiplier, offset)


@dataclass(frozen=True)
class LinkInfo:
    name: str
    origin: np.ndarray | None   # non-standard <origin> directly under <link> (pk honours it)
    mass: float
    com: np.ndarray             # (3,) inertial origin in the link frame


def parse_urdf(text: str):
    """Parse the parts of a URDF this module needs (joints, links, masses) with float64 precision."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"urdf: not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise ValueError(f"urdf: expected a <robot> root element, got <{root.tag}>")
    links: dict[str, LinkInfo] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if name is None:
            raise ValueError("urdf: a <link> has no name")
        inertial = el.find("inertial")
        mass, com = 0.0, np.zeros(3)
        if inertial is not None:
            m = inertial.find("mass")
            if m is not None:
                try:
                    mass = float(m.get("value", "0"))
                except ValueError:
                    raise ValueError(f"urdf: link {name!r}: bad mass {m.get('value')!r}") from None
                if not (math.isfinite(mass) and mass >= 0.0):
                    raise ValueError(f"urdf: link {name!r}: mass must be finite and >= 0, got {mass}")
            o = inertial.find("origin")
            if o is not None:
                com = _floats(o.get("xyz"), (0.0, 0.0, 0.0), f"link {name!r} inertial origin xyz")
        lo = el.find("origin")
        links[name] = LinkInfo(name, None if lo is None else _origin_matrix(lo, f"link {name!r}"), mass, com)
    joints: dict[str, JointInfo] = {}
    for el in root.findall("joint"):
        name, jtype = el.get("name"), el.get("type")
        if name is None:
            raise ValueError("urdf: a <joint> has no name")
        if jtype not in SUPPORTED:
            raise ValueError(f"urdf: joint {name!r} has type {jtype!r}; supported types are {list(SUPPORTED)}")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None or parent.get("link") is None or child.get("link") is None:
            raise ValueError(f"urdf: joint {name!r} needs <parent link=...> and <child link=...>")
        axis = np.array([1.0, 0.0, 0.0])  # URDF default
        ax = el.find("axis")
        if jtype in MOVABLE and ax is not None:
            axis = _floats(ax.get("xyz"), (1.0, 0.0, 0.0), f"joint {name!r} axis")
            n = float(np.linalg.norm(axis))
            if not n > 0.0:
                raise ValueError(f"urdf: joint {name!r} has a zero axis")
            axis = axis / n
        limits = None
        lim = el.find("limit")
        if jtype in ("revolute", "prismatic") and lim is not None and (
                lim.get("lower") is not None or lim.get("upper") is not None):
            try:
                limits = (float(lim.get("lower", "0")), float(lim.get("upper", "0")))
            except ValueError:
                raise ValueError(f"urdf: joint {name!r}: bad <limit>") from None
        mimic = None
        mi = el.find("mimic")
        if jtype in MOVABLE and mi is not None and mi.get("joint"):
            mimic = (mi.get("joint"), float(mi.get("multiplier", "1")), float(mi.get("offset", "0")))
        joints[name] = JointInfo(name, jtype, parent.get("link"), child.get("link"),
                                  _origin_matrix(el.find("origin"), f"joint {name!r}"), axis, limits, mimic)
    return root.get("name"), links, joints


def clean_urdf_text(text: str) -> str:
    """Drop the XML declaration (lxml rejects it in a str) and <transmission> blocks (noise)."""
    text = _XML_DECL.sub("", text, count=1)
    return _TRANSMISSION.sub("", text)


def full_chain(text: str):
    """The full pytorch-kinematics chain of cleaned URDF text (float32, all joints)."""
    import pytorch_kinematics as pk   # on first use: importing it imports matplotlib.pyplot

    try:
        return pk.build_chain_from_urdf(text)
    except Exception as exc:  # urdf_parser_py raises assorted errors on bad input
        raise ValueError(f"urdf: pytorch-kinematics could not build a chain "
                         f"({type(exc).__name__}: {exc})") from None


def read_urdf_file(path) -> str:
    """The text of the URDF file ``path``; ValueError naming ``path`` when it cannot be read."""
    try:
        p = Path(path)
    except TypeError:
        raise ValueError(f"path: expected a file path, got {type(path).__name__}") from None
    if not p.exists():
        raise ValueError(f"path: URDF file {str(p)!r} does not exist")
    if not p.is_file():
        raise ValueError(f"path: {str(p)!r} is not a file; expected a URDF file")
    try:
        return p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"path: could not read URDF file {str(p)!r} ({exc})") from None
