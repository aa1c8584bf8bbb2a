"""The schema of a skill config (a ``skill/<name>.yaml``): typed dataclasses, validated by OmegaConf.

A skill YAML is merged onto :class:`SkillConfig`: a key the schema does not have, or a value of
the wrong type, is a ``ValueError`` naming the key (``skill.cost.wieghts: unknown key; ...``)
before anything is built. ``null`` (the default of every optional key) means "not given": the
builders of :mod:`.config` then use the default the field's comment names. What the schema cannot
say (which keys belong to which ``type``, sizes that depend on the robot, ranges) is checked by
those builders, again naming the key.

The same schema validates the package's skills (``torchmanifold/configs/skill/*.yaml``, read by
:func:`tm.load_skill` and by ``skill=<name>``), a user's skill YAMLs in ``--config-dir DIR/skill``,
and plain dicts handed to :func:`~.config.skill_from_config`. A rendered table of it:
:func:`schema_table`.
"""
from __future__ import annotations

import dataclasses
import inspect
import re
import typing
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional

from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from .oracle_settings import OracleSettings

__all__ = ["SkillConfig", "TaskConfig", "CostTermConfig", "CostConfig", "TargetsConfig",
           "OracleConfig", "ModelDefaults", "overrides_of", "validate", "prune", "schema_error",
           "schema_table", "field_docs"]


@dataclass
class ModelDefaults:
    """The model's defaults for a robot or a skill (``configs/model/default.yaml`` reads them:
    the skill's first, then the robot's, else d = 2, K = 10).

    Attributes:
        d: the manifold dimension, a positive integer or ``"auto"`` (null: not set here).
        num_kernels: K, the number of RBF kernels (null: not set here).
    """

    d: Any = None
    num_kernels: Optional[int] = None


@dataclass
class TaskConfig:
    """``skill.task``: the task map f(q), (B, D) -> (B, m).

    Attributes:
        type: ``"position"``: the tip position in the robot's root frame.
        axes: a subset of ``[x, y, z]`` in the order given, m = len(axes); null: all three.
    """

    type: str = "position"
    axes: Optional[List[str]] = None


@dataclass
class CostTermConfig:
    """One cost term, (B, D) -> (B,).

    Attributes:
        type: ``"joint_quadratic"`` (Σ_i w_i (q_i − c_i)²) or ``"tip_orientation"``
            (Σ_a (angle_a − target_a)² over roll/pitch/yaw of the tip frame in the root frame).
        weight: a factor on the term (default 1; inside a ``sum``, its share).
        weights: joint_quadratic: w (D,), null: ones. A cost ||w ∘ q||² has weights w².
        centre: joint_quadratic: c (D,), null: zeros; inside the joint limits.
        angles: tip_orientation: names from roll, pitch, yaw; null: ``[roll, pitch]`` (a tool
            kept level).
        target: tip_orientation: the angles' targets in radians, one per angle; null: zeros.
    """

    type: str = MISSING
    weight: Optional[float] = None
    weights: Optional[List[float]] = None
    centre: Optional[List[float]] = None
    angles: Optional[List[str]] = None
    target: Optional[List[float]] = None


@dataclass
class CostConfig(CostTermConfig):
    """``skill.cost``: J(q), what the oracle minimises: one term, or ``type: sum`` of ``terms``.

    Attributes:
        terms: ``type: sum``: the terms (each a :class:`CostTermConfig`), Σ_k weight_k term_k.
    """

    terms: Optional[List[CostTermConfig]] = None


@dataclass
class TargetsConfig:
    """``skill.targets``: the task-space targets (m numbers each). Random targets are drawn
    with the dataset's generator; a fixed set (grid, file) is a *pool*: datasets are random
    subsets of its solutions and the rest is the held-out set.

    Attributes:
        type: ``box``, ``disc``, ``annulus`` (planar tasks, m = 2), ``grid`` or ``file``.
        low, high: box, grid: the corners (m,), low < high on every axis.
        centre: box: the point min/max_distance are measured from; disc/annulus: the ring's
            centre (null: the origin).
        min_distance, max_distance: box: keep only targets this far from ``centre`` or closer.
        oversample, extra: box: each rejection round draws oversample · n + extra candidates
            (null: 2 and 8).
        radius: disc: its radius (inner radius 0).
        inner, outer: annulus: inner <= r <= outer, uniform by area.
        angles: disc/annulus: the polar ``[from, to]`` in radians (null: the full circle).
        num: grid: points per axis (m integers >= 2), meshgrid with the first axis slowest.
        path: file: an ``.npy`` (P, m) array or a ``.csv`` of P rows of m numbers (``#``
            comments allowed); a relative path is looked for beside the config file, then in
            the working directory.
    """

    type: str = MISSING
    low: Optional[List[float]] = None
    high: Optional[List[float]] = None
    centre: Optional[List[float]] = None
    min_distance: Optional[float] = None
    max_distance: Optional[float] = None
    oversample: Optional[int] = None
    extra: Optional[int] = None
    radius: Optional[float] = None
    inner: Optional[float] = None
    outer: Optional[float] = None
    angles: Optional[List[float]] = None
    num: Optional[List[int]] = None
    path: Optional[str] = None


_PLAIN = (int, float, bool, str)


def overrides_of(settings, exclude: tuple[str, ...] = (), name: str | None = None):
    """A dataclass with one ``Optional`` field per field of the dataclass ``settings`` (minus
    ``exclude``), each defaulting to null ("keep the library's default"): the config block that
    overrides some of ``settings``' fields, derived from it so the two cannot drift apart.
    A field whose type is not one of int, float, bool, str (or Optional of one) is typed Any."""
    hints = typing.get_type_hints(settings)
    fields = []
    for f in dataclasses.fields(settings):
        if f.name in exclude:
            continue
        tp = hints[f.name]
        args = [a for a in (getattr(tp, "__args__", None) or (tp,)) if a is not type(None)]
        typed = args[0] if len(args) == 1 and args[0] in _PLAIN else Any
        fields.append((f.name, Optional[typed], dataclasses.field(default=None)))
    cls = dataclasses.make_dataclass(name or f"{settings.__name__}Overrides", fields)
    cls.__doc__ = (f"Overrides of :class:`{settings.__module__}.{settings.__name__}`; null keeps "
                   f"its default. Its documentation:\n\n{inspect.getdoc(settings) or ''}")
    return cls


#: ``skill.oracle``: :class:`tm.OracleSettings` fields; null keeps the default
OracleConfig = overrides_of(OracleSettings, name="OracleConfig")


@dataclass
class SkillConfig:
    """A skill config: what a ``skill/<name>.yaml`` may hold.

    ``type: config`` (the default) builds the skill from ``task``, ``cost`` and ``targets``;
    ``type: python`` names Python code (``factory``) for a skill whose cost YAML cannot say
    (NAO's); ``type: demonstrations`` is learnt from demonstrations (no robot, no oracle).

    Attributes:
        name: the skill's name (required; cache files and checkpoints use it).
        robot: the robot config it belongs to (required unless demonstrations; checked
            against ``robot.name``).
        type: ``config``, ``python`` or ``demonstrations`` (null: config).
        version: bump it when the data should be regenerated (null: ``"1"``).
        task: the task map (:class:`TaskConfig`; null: ``{type: position}``).
        cost: the cost J(q) (:class:`CostConfig`; required for type config).
        targets: the targets (:class:`TargetsConfig`; required for type config).
        oracle: :class:`tm.OracleSettings` overrides (:class:`OracleConfig`).
        initial: extra oracle starts: ``zeros``, one joint state (D numbers) or a list of them.
        factory: type python: ``"module:function"``, a function ``(robot) -> Skill``, or
            ``() -> Skill`` for one that loads its own robot.
        source: type demonstrations: ``lasa`` (with ``shape``) or ``pick_place``.
        shape: source lasa: one of the 30 LASA shapes.
        per_demo: type demonstrations: points per demonstration, evenly spaced by arc length
            (null: 100).
        radius: type demonstrations: the neighbourhood graph's start radius relative to the
            demonstrations' extent (null: 1e-6).
        model_defaults: the model's defaults for this skill (:class:`ModelDefaults`).
    """

    name: str = MISSING
    robot: Optional[str] = None
    type: Optional[str] = None
    version: Optional[str] = None
    task: Optional[TaskConfig] = None
    cost: Optional[CostConfig] = None
    targets: Optional[TargetsConfig] = None
    oracle: Optional[OracleConfig] = None
    initial: Any = None
    factory: Optional[str] = None
    source: Optional[str] = None
    shape: Optional[str] = None
    per_demo: Optional[int] = None
    radius: Optional[float] = None
    model_defaults: Optional[ModelDefaults] = None


def _node_fields(schema, key: str) -> list[str] | None:
    """The field names of the dataclass at the dotted ``key`` (``cost.terms[0]``) of ``schema``,
    or None where that is not a dataclass."""
    cls = schema
    for part in [p for p in re.split(r"\.|\[\d+\]", key) if p]:
        if not dataclasses.is_dataclass(cls):
            return None
        hints = typing.get_type_hints(cls)
        if part not in hints:
            return None
        cls = _inner(hints[part])
    return [f.name for f in dataclasses.fields(cls)] if dataclasses.is_dataclass(cls) else None


def _inner(tp):
    """The dataclass inside an ``Optional[X]`` / ``List[X]`` annotation (else ``tp``)."""
    if dataclasses.is_dataclass(tp):
        return tp
    for arg in getattr(tp, "__args__", ()) or ():
        inner = _inner(arg)
        if dataclasses.is_dataclass(inner):
            return inner
    return tp


def schema_error(exc: OmegaConfBaseException, prefix: str, schema=None) -> str:
    """One line for an OmegaConf validation error: ``<prefix>.<full key>: <what>``, with the
    expected keys of the node for an unknown key."""
    key = getattr(exc, "full_key", None) or ""
    where = f"{prefix}.{key}" if prefix and key else (prefix or key)
    msg = str(getattr(exc, "msg", None) or exc).splitlines()[0]
    if isinstance(exc, ConfigKeyError) and "not in" in msg:
        parent = key.rsplit(".", 1)[0] if "." in key else ""
        known = _node_fields(schema, parent) if schema is not None else None
        owner = f"{prefix}.{parent}" if parent else prefix
        hint = f"; expected keys of {owner}: {', '.join(known)}" if known else ""
        return f"{where}: unknown key{hint}"
    return f"{where}: {msg}"


def prune(value):
    """A plain container without its ``None`` entries (null: not given)."""
    if isinstance(value, dict):
        return {k: prune(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [prune(v) for v in value]
    return value


def validate(spec: Mapping | DictConfig, schema=SkillConfig, prefix: str = "skill") -> dict:
    """Merge ``spec`` onto ``schema`` and return it as a plain dict without null entries.

    Raises:
        ValueError: not a mapping, an unknown key or a value of the wrong type, naming the key
            (``<prefix>.<key>``).
    """
    if not isinstance(spec, (Mapping, DictConfig)):
        keys = ", ".join(f.name for f in dataclasses.fields(schema))
        raise ValueError(f"{prefix}: expected a mapping ({keys}), got {spec!r}")
    try:
        node = OmegaConf.merge(OmegaConf.structured(schema), spec)
        out = OmegaConf.to_container(node, resolve=True, throw_on_missing=True)
    except OmegaConfBaseException as exc:
        raise ValueError(schema_error(exc, prefix, schema)) from None
    return prune(out)


def _type_name(tp) -> str:
    if isinstance(tp, type) and not getattr(tp, "__args__", None):
        return tp.__name__
    text = str(tp).replace("typing.", "")
    return re.sub(r"[\w.]+\.(\w+)", r"\1", text)


def field_docs(schema) -> dict[str, str]:
    """The meaning of each field from the ``Attributes:`` sections of a dataclass's docstring and
    its bases' (``a, b: text`` documents both)."""
    out: dict[str, str] = {}
    for cls in reversed(schema.__mro__[:-1]):
        out.update(_attributes(cls.__doc__ or ""))
    return out


def _attributes(doc: str) -> dict[str, str]:
    doc = inspect.cleandoc(doc)
    out: dict[str, str] = {}
    if "Attributes:" not in doc:
        return out
    current: list[str] = []
    for line in doc.split("Attributes:", 1)[1].splitlines():
        if not line.strip():
            continue
        match = re.match(r"^    ([\w, ]+):\s*(.*)$", line)
        if match and not line.startswith("     "):
            current = [k.strip() for k in match.group(1).split(",")]
            for key in current:
                out[key] = match.group(2).strip()
        elif line.startswith("     ") and current:
            for key in current:
                out[key] = f"{out[key]} {line.strip()}"
        else:
            break
    return out


def schema_table(schema=SkillConfig, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, type, default, meaning) rows of a schema, nested dataclasses expanded: the table a
    docs page renders (``schema_table(SkillConfig)``, ``schema_table(RobotConfig)``)."""
    rows = []
    hints = typing.get_type_hints(schema)
    docs = field_docs(schema)
    for f in dataclasses.fields(schema):
        key = f"{prefix}{f.name}"
        tp = hints[f.name]
        default = "required" if f.default is MISSING else (
            "null" if f.default is None else repr(f.default))
        if f.default is dataclasses.MISSING and f.default_factory is not dataclasses.MISSING:
            default = "(see below)"
        inner = _inner(tp)
        rows.append((key, _type_name(tp), default, docs.get(f.name, "")))
        if dataclasses.is_dataclass(inner):
            rows += schema_table(inner, key + ".")
    return rows
