"""Named skills: ``tm.load_skill(name)``."""
from __future__ import annotations

from .arm3 import arm3_min_norm, arm3_weighted
from .kuka import kuka_tray
from .skill import Skill

_SKILLS = {
    "arm3_min_norm": arm3_min_norm,
    "arm3_weighted": arm3_weighted,
    "kuka_tray": kuka_tray,
}


def available_skills() -> list[str]:
    """Names accepted by :func:`load_skill`."""
    return sorted(_SKILLS)


def load_skill(name: str) -> Skill:
    """A named skill of the paper's experiments.

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    if not isinstance(name, str) or name not in _SKILLS:
        raise ValueError(f"skill: unknown skill {name!r}; known skills: {', '.join(available_skills())}")
    return _SKILLS[name]()
