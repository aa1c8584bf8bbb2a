"""Skills from configs: a plain dict (``configs/skill/<name>.yaml``) -> :class:`Skill`.

The schema (every key is checked; an unknown key, type or a value of the wrong size is a
``ValueError`` naming the key, before any oracle work)::

    name: reach4                  # the skill's name (required; cache files and checkpoints use it)
    robot: planar4                # the robot config it belongs to (required)
    version: "1"                  # optional: bump it when the data should be regenerated
    task: {type: position, axes: [x, y]}          # the task map f(q); default {type: position}
    cost:                         # J(q), what the oracle minimises; one term or a sum of terms
      type: sum
      terms:
        - {type: joint_quadratic, weight: 1.0, weights: [1, 1, 1, 1], centre: [0.3, 0.5, 0.5, 0.3]}
        - {type: tip_orientation, weight: 0.5, angles: [roll, pitch]}
    targets: {type: box, low: [0.2, 0.25], high: [0.5, 0.6]}   # the task-space targets
    oracle: {starts: 16}          # optional: tm.OracleSettings fields
    initial: zeros                # optional: extra oracle starts, "zeros" or a list of states

Task types:

- ``position``: the tip position in the root frame, ``axes`` a subset of ``[x, y, z]`` in the
  order given (default all three): m = len(axes).

Cost terms (each may carry ``weight``, a factor inside a ``sum``):

- ``joint_quadratic``: Σ_i w_i (q_i − c_i)², ``weights`` (D,) default ones, ``centre`` (D,)
  default zeros. (A cost ||w ∘ q||² has weights w².)
- ``tip_orientation``: Σ_a (angle_a − target_a)² over the roll/pitch/yaw angles of the tip
  frame (:func:`tm.robots.rpy`, in the root frame) named in ``angles`` (default ``[roll,
  pitch]``: a tool kept level, as kuka_tray's J2), ``target`` default zeros.
- ``sum``: Σ_k weight_k · term_k over ``terms``.

Target types (random targets are drawn with the dataset's generator; a fixed set is a *pool*:
datasets are random subsets of its solutions and the rest is the held-out set):

- ``box``: uniform in ``low`` < ``high`` (m,); optional rejection of targets closer than
  ``min_distance`` or farther than ``max_distance`` from ``centre`` (m,) (default the origin);
  each rejection round draws ``oversample`` · n + ``extra`` candidates (defaults 2 and 8).
- ``disc`` / ``annulus``: planar tasks (m = 2): uniform by area in the ring ``inner`` <= r <=
  ``outer`` (``disc``: ``radius``, inner 0) around ``centre`` (default the origin), optionally
  within the polar ``angles: [from, to]`` (radians).
- ``grid``: the pool of the ``num`` (m,) points per axis from ``low`` to ``high`` (meshgrid,
  first axis slowest).
- ``file``: the pool of targets in ``path``, an ``.npy`` (P, m) array or a ``.csv`` of P rows
  of m numbers (``#`` comments allowed); a relative path is looked for beside the config file.

Skills whose cost YAML cannot say (NAO's) name Python code instead: ``type: python`` with the
skill ``name`` of the registry (:func:`tm.load_skill`) or ``factory: "module:function"``, a
function ``(robot) -> Skill``. Demonstration skills (no robot, no oracle) have
``type: demonstrations``; :func:`demonstration_from_config` reads them.

No Hydra here: plain dicts in, skills out.
"""
from __future__ import annotations

import copy
import importlib
import math
import os
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from ..robots import rpy
from .oracle import OracleSettings
from .skill import Skill

__all__ = ["skill_from_config", "check_skill_config", "build_task", "build_cost",
           "build_targets", "demonstration_from_config", "reachable_fraction", "SKILL_TYPES",
           "TASK_TYPES", "COST_TYPES", "TARGET_TYPES", "AXES", "ANGLES"]

SKILL_TYPES = ("config", "python", "demonstrations")
TASK_TYPES = ("position",)
COST_TYPES = ("joint_quadratic", "tip_orientation", "sum")
TARGET_TYPES = ("box", "disc", "annulus", "grid", "file")
AXES = ("x", "y", "z")
ANGLES = ("roll", "pitch", "yaw")

_SKILL_KEYS = {"config": ("name", "robot", "type", "version", "task", "cost", "targets",
                          "oracle", "initial", "model_defaults"),
               "python": ("name", "robot", "type", "factory", "model_defaults"),
               "demonstrations": ("name", "type", "source", "shape", "per_demo", "radius",
                                  "model_defaults")}
_TARGET_KEYS = {"box": ("type", "low", "high", "centre", "min_distance", "max_distance",
                        "oversample", "extra"),
                "disc": ("type", "centre", "radius", "angles"),
                "annulus": ("type", "centre", "inner", "outer", "angles"),
                "grid": ("type", "low", "high", "num"),
                "file": ("type", "path")}
_COST_KEYS = {"joint_quadratic": ("type", "weight", "weights", "centre"),
              "tip_orientation": ("type", "weight", "angles", "target"),
              "sum": ("type", "weight", "terms")}


# ---------------------------------------------------------------------------- checks
def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _mapping(key: str, value, what: str) -> dict:
    if not isinstance(value, Mapping):
        raise ValueError(f"{key}: expected a mapping ({what}), got {value!r}")
    return dict(value)


def _keys(key: str, node: dict, allowed: Sequence[str]) -> None:
    unknown = sorted(set(node) - set(allowed))
    if unknown:
        raise ValueError(f"{key}.{unknown[0]}: unknown key; expected keys of {key}: "
                         f"{', '.join(allowed)}")


def _type(key: str, node: dict, types: Sequence[str]) -> str:
    kind = node.get("type")
    if kind not in types:
        raise ValueError(f"{key}.type: unknown type {kind!r}; expected one of {', '.join(types)}")
    return kind


def _vector(key: str, value, length: int | None, what: str) -> torch.Tensor:
    """A list of finite numbers as a (length,) float64 tensor."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not all(
            _is_number(v) for v in value):
        raise ValueError(f"{key}: expected a list of {length or 'm'} finite numbers ({what}), "
                         f"got {value!r}")
    if length is not None and len(value) != length:
        raise ValueError(f"{key}: expected {length} numbers ({what}), got {len(value)}: "
                         f"{list(value)!r}")
    if len(value) == 0:
        raise ValueError(f"{key}: expected at least one number ({what})")
    return torch.tensor([float(v) for v in value], dtype=torch.float64)


def _number(key: str, value, *, positive: bool = False, minimum: float | None = None) -> float:
    if not _is_number(value) or (positive and not value > 0) or (
            minimum is not None and value < minimum):
        want = "a positive number" if positive else (
            f"a number >= {minimum}" if minimum is not None else "a finite number")
        raise ValueError(f"{key}: expected {want}, got {value!r}")
    return float(value)


def _int(key: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{key}: expected an integer >= {minimum}, got {value!r}")
    return value


def _names(key: str, value, allowed: Sequence[str]) -> list[str]:
    if isinstance(value, str) or not isinstance(value, Sequence) or not value or not all(
            v in allowed for v in value) or len(set(value)) != len(value):
        raise ValueError(f"{key}: expected a non-empty list of distinct names from "
                         f"{list(allowed)}, got {value!r}")
    return list(value)


def check_skill_config(spec: Mapping) -> dict:
    """Check a skill config's top-level keys and its type.

    Returns:
        A plain dict copy with ``type`` filled in (``"config"`` by default).

    Raises:
        ValueError: not a mapping, a missing name, an unknown type or key.
    """
    spec = copy.deepcopy(_mapping("skill", spec, "name, robot, task, cost, targets"))
    if not isinstance(spec.get("name"), str) or not spec["name"]:
        raise ValueError(f"skill.name: required, expected a string, got {spec.get('name')!r}")
    spec.setdefault("type", "config")
    kind = _type("skill", spec, SKILL_TYPES)
    _keys("skill", spec, _SKILL_KEYS[kind])
    if kind != "demonstrations" and (not isinstance(spec.get("robot"), str) or not spec["robot"]):
        raise ValueError(f"skill.robot: required, expected the name of the skill's robot, got "
                         f"{spec.get('robot')!r}")
    if kind == "config":
        for key in ("cost", "targets"):
            if key not in spec:
                raise ValueError(f"skill.{key}: required for a skill given by config")
    return spec


# ---------------------------------------------------------------------------- task
def build_task(spec: Mapping | None, robot) -> Callable[[torch.Tensor], torch.Tensor]:
    """The task map of ``skill.task``: (B, D) -> (B, m).

    Raises:
        ValueError: an unknown type or axis.
    """
    node = _mapping("skill.task", {"type": "position"} if spec is None else spec,
                    "{type: position, axes: [x, y, z]}")
    _type("skill.task", node, TASK_TYPES)
    _keys("skill.task", node, ("type", "axes"))
    if node.get("axes") is None:
        return robot.position
    idx = [AXES.index(a) for a in _names("skill.task.axes", node["axes"], AXES)]
    if idx == list(range(len(idx))):     # a leading slice: no gather, as the paper skills do
        k = len(idx)
        return lambda q: robot.position(q)[:, :k]
    return lambda q: robot.position(q)[:, idx]


# ---------------------------------------------------------------------------- cost
def _term(key: str, node, robot) -> tuple[float, Callable]:
    node = _mapping(key, node, f"a cost term: {{type: {'|'.join(COST_TYPES)}, ...}}")
    kind = _type(key, node, COST_TYPES)
    _keys(key, node, _COST_KEYS[kind])
    weight = _number(f"{key}.weight", node.get("weight", 1.0), minimum=0.0)
    dof = robot.dof
    if kind == "joint_quadratic":
        what = f"one per joint of robot {robot.name}, D={dof}"
        w = _vector(f"{key}.weights", node.get("weights", [1.0] * dof), dof, what)
        c = _vector(f"{key}.centre", node.get("centre", [0.0] * dof), dof, what)
        if bool((w < 0).any()):
            raise ValueError(f"{key}.weights: expected numbers >= 0, got {w.tolist()}")
        lower, upper = robot.lower.double(), robot.upper.double()
        if bool(((c < lower) | (c > upper)).any()):
            j = int(((c < lower) | (c > upper)).nonzero()[0])
            raise ValueError(f"{key}.centre: {robot.joint_names[j]} = {float(c[j]):.4g} is outside "
                             f"its limits [{float(lower[j]):.4g}, {float(upper[j]):.4g}]")
        return weight, lambda q: (w.to(q) * (q - c.to(q)).pow(2)).sum(-1)
    if kind == "tip_orientation":
        names = _names(f"{key}.angles", node.get("angles", ["roll", "pitch"]), ANGLES)
        idx = [ANGLES.index(a) for a in names]
        target = _vector(f"{key}.target", node.get("target", [0.0] * len(idx)), len(idx),
                         f"one per angle {names}, radians")

        def tilt(q):                      # (a - 0) is exact: the paper's J2 term by term
            angles = rpy(robot.fk(q)[:, :3, :3])
            t = target.to(q)
            out = (angles[:, idx[0]] - t[0]).pow(2)
            for k in range(1, len(idx)):
                out = out + (angles[:, idx[k]] - t[k]).pow(2)
            return out
        return weight, tilt
    terms = node.get("terms")
    if isinstance(terms, (str, bytes)) or not isinstance(terms, Sequence) or not terms:
        raise ValueError(f"{key}.terms: expected a non-empty list of cost terms, got {terms!r}")
    parts = [_term(f"{key}.terms[{i}]", t, robot) for i, t in enumerate(terms)]

    def total(q):
        out = None
        for w, f in parts:
            v = f(q) if w == 1.0 else w * f(q)
            out = v if out is None else out + v
        return out
    return weight, total


def build_cost(spec: Mapping, robot) -> Callable[[torch.Tensor], torch.Tensor]:
    """The cost of ``skill.cost``: (B, D) -> (B,).

    Raises:
        ValueError: an unknown type or key, weights/centre of the wrong length.
    """
    weight, cost = _term("skill.cost", spec, robot)
    return cost if weight == 1.0 else (lambda q: weight * cost(q))


# ---------------------------------------------------------------------------- targets
def _box_sampler(node: dict, m: int):
    key = "skill.targets"
    what = f"a point of the m={m} task space"
    low = _vector(f"{key}.low", node.get("low"), m, what)
    high = _vector(f"{key}.high", node.get("high"), m, what)
    if bool((low >= high).any()):
        i = int((low >= high).nonzero()[0])
        raise ValueError(f"{key}: empty or degenerate box: low[{i}] = {float(low[i])} >= "
                         f"high[{i}] = {float(high[i])}; expected low < high on every axis")
    centre = _vector(f"{key}.centre", node.get("centre", [0.0] * m), m, what)
    rmin = node.get("min_distance")
    rmax = node.get("max_distance")
    rmin = None if rmin is None else _number(f"{key}.min_distance", rmin, minimum=0.0)
    rmax = None if rmax is None else _number(f"{key}.max_distance", rmax, positive=True)
    if rmin is not None and rmax is not None and rmin >= rmax:
        raise ValueError(f"{key}: min_distance = {rmin} >= max_distance = {rmax}: no target "
                         f"can be drawn")
    over = _int(f"{key}.oversample", node.get("oversample", 2), 1)
    extra = _int(f"{key}.extra", node.get("extra", 8), 0)
    # the box corners farthest from and nearest to the centre bound what the rejection can keep
    far = torch.maximum((low - centre).abs(), (high - centre).abs()).norm()
    near = (torch.clamp(low - centre, min=0) + torch.clamp(centre - high, min=0)).norm()
    if (rmin is not None and rmin >= far) or (rmax is not None and rmax <= near):
        raise ValueError(f"{key}: no point of the box [{low.tolist()}, {high.tolist()}] lies "
                         f"between min_distance and max_distance of centre {centre.tolist()}")

    def sample(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        out, count = [], 0
        while count < n:
            x = low + torch.rand(over * n + extra, m, generator=generator,
                                 dtype=torch.float64) * (high - low)
            if rmin is not None or rmax is not None:
                r = (x - centre).norm(dim=1)
                keep = torch.ones(len(x), dtype=torch.bool)
                if rmin is not None:
                    keep &= r >= rmin
                if rmax is not None:
                    keep &= r <= rmax
                x = x[keep]
            out.append(x)
            count += len(x)
        return torch.cat(out)[:n]
    return sample


def _ring_sampler(node: dict, kind: str, m: int):
    key = "skill.targets"
    if m != 2:
        raise ValueError(f"{key}.type: {kind} targets need a planar task (m = 2, e.g. task: "
                         f"{{type: position, axes: [x, y]}}); this task has m = {m}")
    centre = _vector(f"{key}.centre", node.get("centre", [0.0, 0.0]), 2, "a point (x, y)")
    if kind == "disc":
        inner, outer = 0.0, _number(f"{key}.radius", node.get("radius"), positive=True)
    else:
        inner = _number(f"{key}.inner", node.get("inner"), minimum=0.0)
        outer = _number(f"{key}.outer", node.get("outer"), positive=True)
        if inner >= outer:
            raise ValueError(f"{key}: empty annulus: inner = {inner} >= outer = {outer}")
    a0, a1 = 0.0, 2 * math.pi
    if node.get("angles") is not None:
        a0, a1 = _vector(f"{key}.angles", node["angles"], 2, "[from, to] in radians").tolist()
        if not a0 < a1:
            raise ValueError(f"{key}.angles: expected from < to, got {[a0, a1]}")

    def sample(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        u = torch.rand(n, 2, generator=generator, dtype=torch.float64)
        r = torch.sqrt(inner ** 2 + u[:, 0] * (outer ** 2 - inner ** 2))   # uniform by area
        phi = a0 + u[:, 1] * (a1 - a0)
        return centre + torch.stack([r * torch.cos(phi), r * torch.sin(phi)], dim=1)
    return sample


def _grid_pool(node: dict, m: int) -> torch.Tensor:
    key = "skill.targets"
    what = f"a point of the m={m} task space"
    low = _vector(f"{key}.low", node.get("low"), m, what)
    high = _vector(f"{key}.high", node.get("high"), m, what)
    num = node.get("num")
    if isinstance(num, (str, bytes)) or not isinstance(num, Sequence) or len(num) != m:
        raise ValueError(f"{key}.num: expected {m} integers >= 2 (points per axis), got {num!r}")
    num = [_int(f"{key}.num[{i}]", v, 2) for i, v in enumerate(num)]
    if bool((low >= high).any()):
        i = int((low >= high).nonzero()[0])
        raise ValueError(f"{key}: degenerate grid: low[{i}] = {float(low[i])} >= high[{i}] = "
                         f"{float(high[i])}")
    axes = [torch.linspace(float(lo), float(hi), k, dtype=torch.float64)
            for lo, hi, k in zip(low, high, num)]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, m)


def _file_pool(node: dict, m: int, base_dirs) -> torch.Tensor:
    key = "skill.targets.path"
    spec = node.get("path")
    if not isinstance(spec, (str, os.PathLike)) or not str(spec):
        raise ValueError(f"{key}: expected the path of an .npy or .csv file, got {spec!r}")
    p = Path(spec).expanduser()
    candidates = [p] if p.is_absolute() else [Path(b) / p for b in base_dirs] + [Path.cwd() / p]
    path = next((c for c in candidates if c.is_file()), None)
    if path is None:
        raise ValueError(f"{key}: target file {str(spec)!r} does not exist (looked for "
                         f"{', '.join(str(c) for c in candidates)})")
    try:
        if path.suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        elif path.suffix == ".csv":
            arr = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
        else:
            raise ValueError(f"{key}: {str(path)!r}: expected an .npy or .csv file")
    except ValueError as exc:
        if str(exc).startswith(key):
            raise
        raise ValueError(f"{key}: could not read {str(path)!r} as numbers ({exc})") from None
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim == 1 and m == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != m or arr.shape[0] < 1:
        raise ValueError(f"{key}: {str(path)!r} holds an array of shape {arr.shape}; expected "
                         f"(P, {m}) targets of the m={m} task space")
    if not np.isfinite(arr).all():
        raise ValueError(f"{key}: {str(path)!r} holds NaN or Inf")
    return torch.from_numpy(arr.copy())


def build_targets(spec: Mapping, m: int, base_dirs: Sequence = ()
                  ) -> tuple[Callable | None, torch.Tensor | None]:
    """The targets of ``skill.targets`` for an m-dimensional task.

    Returns:
        (sampler ``(n, generator) -> (n, m)``, None) for random targets, or (None, (P, m) pool)
        for a fixed set.

    Raises:
        ValueError: an unknown type or key, values of the wrong size, an empty box or ring.
    """
    node = _mapping("skill.targets", spec, f"{{type: {'|'.join(TARGET_TYPES)}, ...}}")
    kind = _type("skill.targets", node, TARGET_TYPES)
    _keys("skill.targets", node, _TARGET_KEYS[kind])
    if kind == "box":
        return _box_sampler(node, m), None
    if kind in ("disc", "annulus"):
        return _ring_sampler(node, kind, m), None
    if kind == "grid":
        return None, _grid_pool(node, m)
    return None, _file_pool(node, m, base_dirs)


# ---------------------------------------------------------------------------- skills
def _oracle(node) -> OracleSettings:
    if node is None:
        return OracleSettings()
    node = _mapping("skill.oracle", node, "tm.OracleSettings fields")
    fields = set(OracleSettings.__dataclass_fields__)
    _keys("skill.oracle", node, sorted(fields))
    try:
        return OracleSettings(**node)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"skill.oracle: {exc}") from None


def _initial(node, robot) -> torch.Tensor | None:
    if node is None:
        return None
    if node == "zeros":
        return torch.zeros(1, robot.dof, dtype=torch.float64)
    rows = node if (isinstance(node, Sequence) and node and not isinstance(node[0], _NUM)
                    ) else [node]
    return torch.stack([_vector(f"skill.initial[{i}]", r, robot.dof,
                                f"a joint state of robot {robot.name}")
                        for i, r in enumerate(rows)])


_NUM = (int, float)


def _factory(path: str) -> Callable:
    mod, _, fn = str(path).partition(":")
    if not mod or not fn:
        raise ValueError(f"skill.factory: expected 'module:function', got {path!r}")
    try:
        return getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"skill.factory: cannot import {path!r} ({exc})") from None


def skill_from_config(spec: Mapping, robot, base_dirs: Sequence[str | os.PathLike] = ()):
    """Build a :class:`Skill` from a skill config (see the module docstring).

    Args:
        spec: the config, a plain mapping.
        robot: the :class:`Robot` the skill runs on; its name must be ``spec["robot"]``.
        base_dirs: where a relative target file is looked for (the config file's directory
            first); the working directory is tried last.

    Returns:
        The skill (``type: python``: whatever the registry or the factory builds, checked to
        run on a robot of the same name).

    Raises:
        ValueError: naming the key: an unknown type or key, a skill of another robot, weights or
            centre of the wrong length, an empty box, ...
    """
    spec = check_skill_config(spec)
    kind = spec["type"]
    if kind == "demonstrations":
        raise ValueError(f"skill.type: {spec['name']} is a demonstration skill (no robot); "
                         f"build it with demonstration_from_config")
    if spec["robot"] != robot.name:
        raise ValueError(f"skill.robot: skill {spec['name']} belongs to robot "
                         f"{spec['robot']!r}, but the robot given is {robot.name!r}")
    if kind == "python":
        if spec.get("factory") is not None:
            skill = _factory(spec["factory"])(robot)
        else:
            from .registry import load_skill     # the named skills of the paper
            skill = load_skill(spec["name"])
        if not isinstance(skill, Skill) or skill.robot.name != robot.name:
            raise ValueError(f"skill.factory: {spec['name']} built {skill!r}, expected a Skill "
                             f"of robot {robot.name!r}")
        return skill
    task = build_task(spec.get("task"), robot)
    m = task(torch.zeros(1, robot.dof, dtype=torch.float64)).shape[-1]
    cost = build_cost(spec["cost"], robot)
    sampler, pool = build_targets(spec["targets"], m, base_dirs)
    version = spec.get("version", "1")
    if not isinstance(version, (str, int)) or isinstance(version, bool):
        raise ValueError(f"skill.version: expected a string, got {version!r}")
    return Skill(robot, cost=cost, sampler=sampler, pool=pool, task=task, name=spec["name"],
                 version=str(version), oracle=_oracle(spec.get("oracle")),
                 initial=_initial(spec.get("initial"), robot),
                 spec={k: v for k, v in spec.items() if k != "model_defaults"})


def demonstration_from_config(spec: Mapping):
    """The :class:`DemonstrationSkill` of a ``type: demonstrations`` config.

    Keys: ``source`` (``lasa`` with ``shape``, or ``pick_place``), optional ``per_demo``
    (points per demonstration, default 100) and ``radius`` (the neighbourhood graph's start
    radius relative to the demonstrations' extent, default 1e-6): the LfD experiments' set-up.

    Returns:
        (the skill, per_demo, radius factor).

    Raises:
        ValueError: an unknown source or shape, a bad per_demo or radius.
    """
    spec = check_skill_config(spec)
    if spec["type"] != "demonstrations":
        raise ValueError(f"skill.type: expected 'demonstrations', got {spec['type']!r}")
    source = spec.get("source")
    if source == "lasa":
        from .lasa import lasa_skill, shapes

        shape = spec.get("shape")
        if shape not in shapes():
            raise ValueError(f"skill.shape: unknown LASA shape {shape!r}; expected one of "
                             f"{', '.join(shapes())}")
        skill = lasa_skill(shape)
    elif source == "pick_place":
        from .pick_place import pick_place

        skill = pick_place()
    else:
        raise ValueError(f"skill.source: expected 'lasa' (with shape) or 'pick_place', got "
                         f"{source!r}")
    per_demo = _int("skill.per_demo", spec.get("per_demo", 100), 2)
    radius = _number("skill.radius", spec.get("radius", 1e-6), positive=True)
    return skill, per_demo, radius


def reachable_fraction(skill: Skill, count: int = 16, seed: int = 0) -> tuple[float, int]:
    """A cheap reachability probe: the share of ``count`` targets (drawn from the sampler, or
    from the pool) that the oracle solves, with a generator of its own (the datasets do not
    change).

    Returns:
        (fraction solved, targets tried).
    """
    gen = torch.Generator().manual_seed(10_000 + seed)
    if skill.pool is not None:
        idx = torch.randperm(len(skill.pool), generator=gen)[:count]
        x = skill.pool[idx]
    else:
        x = skill.sample(count, gen)
    sol = skill.solve(x, generator=gen, warn_ties=False)
    return float(sol.ok.double().mean()), len(x)
