"""Named skills: ``tm.load_skill(name)``."""
from __future__ import annotations

from .arm3 import arm3_min_norm, arm3_weighted
from .kuka import kuka_tray
from .nao import nao_balance, nao_walk_left, nao_walk_right
from .demonstrations import DemonstrationSkill
from .skill import Skill

# skills given by demonstrations (no robot, no oracle; §VIII): listed apart from the robot skills
# above, whose users (the training pipeline) load each one's robot
DEMONSTRATION_SKILLS = ("lasa:<Shape>", "pick_place")

_SKILLS = {
    "arm3_min_norm": arm3_min_norm,
    "arm3_weighted": arm3_weighted,
    "kuka_tray": kuka_tray,
    "nao_balance": nao_balance,
    "nao_walk_left": nao_walk_left,
    "nao_walk_right": nao_walk_right,
}


def available_skills() -> list[str]:
    """Names accepted by :func:`load_skill`."""
    return sorted(_SKILLS)


def load_skill(name: str) -> Skill | DemonstrationSkill:
    """A named skill of the paper's experiments: a :class:`Skill`, or a
    :class:`~torchmanifold.skills.demonstrations.DemonstrationSkill` for ``lasa:<Shape>`` (one of
    the 30 LASA handwriting shapes) and ``pick_place``.

    Raises:
        ValueError: for an unknown name (or LASA shape), listing the known ones.
    """
    if isinstance(name, str) and name.startswith("lasa:"):
        from .lasa import lasa_skill

        return lasa_skill(name[len("lasa:"):])
    if name == "pick_place":
        from .pick_place import pick_place

        return pick_place()
    if not isinstance(name, str) or name not in _SKILLS:
        raise ValueError(f"skill: unknown skill {name!r}; known skills: "
                         f"{', '.join(available_skills() + list(DEMONSTRATION_SKILLS))}")
    return _SKILLS[name]()
