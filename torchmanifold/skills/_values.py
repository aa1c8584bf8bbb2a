"""Value checks of the skill builders (:mod:`.config`, :mod:`.targets`): each names the config key
in its ``ValueError`` (``skill.cost.weights: expected 4 numbers ...``).

The schema (:mod:`.schema`) has already checked the keys and the value types; these check what it
cannot say: sizes that depend on the robot or the task, ranges, finiteness, names from a list.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import torch

__all__ = ["is_number", "mapping", "keys", "kind", "vector", "number", "integer", "names"]


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def mapping(key: str, value, what: str) -> dict:
    if not isinstance(value, Mapping):
        raise ValueError(f"{key}: expected a mapping ({what}), got {value!r}")
    return dict(value)


def keys(key: str, node: dict, allowed: Sequence[str]) -> None:
    unknown = sorted(set(node) - set(allowed))
    if unknown:
        raise ValueError(f"{key}.{unknown[0]}: unknown key; expected keys of {key}: "
                         f"{', '.join(allowed)}")


def kind(key: str, node: dict, types: Sequence[str]) -> str:
    kind = node.get("type")
    if kind not in types:
        raise ValueError(f"{key}.type: unknown type {kind!r}; expected one of {', '.join(types)}")
    return kind


def vector(key: str, value, length: int | None, what: str) -> torch.Tensor:
    """A list of finite numbers as a (length,) float64 tensor."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not all(
            is_number(v) for v in value):
        raise ValueError(f"{key}: expected a list of {length or 'm'} finite numbers ({what}), "
                         f"got {value!r}")
    if length is not None and len(value) != length:
        raise ValueError(f"{key}: expected {length} numbers ({what}), got {len(value)}: "
                         f"{list(value)!r}")
    if len(value) == 0:
        raise ValueError(f"{key}: expected at least one number ({what})")
    return torch.tensor([float(v) for v in value], dtype=torch.float64)


def number(key: str, value, *, positive: bool = False, minimum: float | None = None) -> float:
    if not is_number(value) or (positive and not value > 0) or (
            minimum is not None and value < minimum):
        want = "a positive number" if positive else (
            f"a number >= {minimum}" if minimum is not None else "a finite number")
        raise ValueError(f"{key}: expected {want}, got {value!r}")
    return float(value)


def integer(key: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{key}: expected an integer >= {minimum}, got {value!r}")
    return value


def names(key: str, value, allowed: Sequence[str]) -> list[str]:
    if isinstance(value, str) or not isinstance(value, Sequence) or not value or not all(
            v in allowed for v in value) or len(set(value)) != len(value):
        raise ValueError(f"{key}: expected a non-empty list of distinct names from "
                         f"{list(allowed)}, got {value!r}")
    return list(value)
