"""Skills from configs: a skill config (a ``skill/<name>.yaml``, or a plain dict) -> :class:`Skill`.

The schema — every key with its type, default and meaning — is :class:`.schema.SkillConfig`; a
config is first merged onto it (an unknown key or a value of the wrong type is a ``ValueError``
naming the key), then built here, where what depends on the robot (one weight per joint, a
centre inside the limits) or on the type (which keys a ``box`` takes) is checked, again naming
the key, before any oracle work. An example::

    name: reach4
    robot: planar4
    task: {type: position, axes: [x, y]}
    cost:
      type: sum
      terms:
        - {type: joint_quadratic, weights: [1, 1, 1, 1], centre: [0.3, 0.5, 0.5, 0.3]}
        - {type: tip_orientation, weight: 0.5, angles: [roll, pitch]}
    targets: {type: box, low: [0.2, 0.25], high: [0.5, 0.6]}
    oracle: {starts: 16}
    initial: zeros

The types a config names — task ``position``; cost terms ``joint_quadratic``,
``tip_orientation``, ``sum``; targets ``box``, ``disc``, ``annulus``, ``grid``, ``file``
(:mod:`.targets`) — are the Python this module holds; the shipped skills themselves are YAML
files only (``torchmanifold/configs/skill/``, read by :func:`tm.load_skill`). Skills whose cost
YAML cannot say (NAO's) name Python code: ``type: python`` with ``factory: "module:function"``.
Demonstration skills (no robot, no oracle) have ``type: demonstrations``;
:func:`demonstration_from_config` reads them.

No Hydra here: plain dicts in, skills out.
"""
from __future__ import annotations

import importlib
import inspect
import os
from typing import Callable, Mapping, Sequence

import torch

from ..robots import rpy
from ._values import integer as _int
from ._values import keys as _keys
from ._values import kind as _type
from ._values import mapping as _mapping
from ._values import names as _names
from ._values import number as _number
from ._values import vector as _vector
from .oracle_settings import OracleSettings
from .schema import validate
from .skill import Skill
from .targets import TARGET_TYPES, build_targets

__all__ = ["skill_from_config", "check_skill_config", "build_task", "build_cost", "cost_terms",
           "build_targets", "demonstration_from_config", "reachable_fraction", "SKILL_TYPES",
           "TASK_TYPES", "COST_TYPES", "TARGET_TYPES", "AXES", "ANGLES"]

SKILL_TYPES = ("config", "python", "demonstrations")
TASK_TYPES = ("position",)
COST_TYPES = ("joint_quadratic", "tip_orientation", "sum")
AXES = ("x", "y", "z")
ANGLES = ("roll", "pitch", "yaw")

# the top-level keys of each skill type (the schema holds the union)
_SKILL_KEYS = {"config": ("name", "robot", "type", "version", "task", "cost", "targets",
                          "oracle", "initial", "model_defaults"),
               "python": ("name", "robot", "type", "factory", "model_defaults"),
               "demonstrations": ("name", "type", "source", "shape", "per_demo", "radius",
                                  "model_defaults")}
_COST_KEYS = {"joint_quadratic": ("type", "weight", "weights", "centre"),
              "tip_orientation": ("type", "weight", "angles", "target"),
              "sum": ("type", "weight", "terms")}


def check_skill_config(spec: Mapping) -> dict:
    """Validate a skill config against :class:`.schema.SkillConfig` and check its type.

    Returns:
        A plain dict without null entries, ``type`` filled in (``"config"`` by default).

    Raises:
        ValueError: not a mapping, a missing name, an unknown key or a value of the wrong type,
            an unknown skill type or a key that type does not take, a missing robot / cost /
            targets.
    """
    spec = validate(spec)
    if not spec.get("name"):
        raise ValueError(f"skill.name: required, expected a string, got {spec.get('name')!r}")
    spec.setdefault("type", "config")
    kind = _type("skill", spec, SKILL_TYPES)
    _keys("skill", spec, _SKILL_KEYS[kind])
    if kind != "demonstrations" and not spec.get("robot"):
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


def cost_terms(spec: Mapping, robot) -> list[Callable[[torch.Tensor], torch.Tensor]]:
    """The terms of a ``sum`` cost (each with its weight), or the one term: (B, D) -> (B,) each
    (kuka_tray's J1 and J2 of Table I, for instance).

    Raises:
        ValueError: as :func:`build_cost`.
    """
    node = _mapping("skill.cost", spec, "a cost")
    if node.get("type") != "sum":
        return [build_cost(node, robot)]
    return [build_cost(t, robot) for t in node.get("terms") or ()]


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


def _call_factory(factory: Callable, robot):
    """``factory(robot)``, or ``factory()`` for a function without a required positional
    parameter (a skill that loads its own robot, as NAO's do)."""
    required = [p for p in inspect.signature(factory).parameters.values()
                if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return factory(robot) if required else factory()


def skill_from_config(spec: Mapping, robot, base_dirs: Sequence[str | os.PathLike] = ()):
    """Build a :class:`Skill` from a skill config (see the module docstring).

    Args:
        spec: the config, a plain mapping.
        robot: the :class:`Robot` the skill runs on; its name must be ``spec["robot"]``.
        base_dirs: where a relative target file is looked for (the config file's directory
            first); the working directory is tried last.

    Returns:
        Skill: the skill (a ``type: python`` config: whatever the factory builds, checked
        to run on a robot of the same name).

    Raises:
        ValueError: naming the key: an unknown type or key, a demonstration skill (no robot:
            :func:`demonstration_from_config`), a skill of another robot, weights or centre of
            the wrong length, an empty box, a target file that is not found, ...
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
        if spec.get("factory") is None:
            raise ValueError(f"skill.factory: required for type python: 'module:function' "
                             f"building skill {spec['name']}")
        skill = _call_factory(_factory(spec["factory"]), robot)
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
