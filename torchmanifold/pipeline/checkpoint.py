"""The model ``plan.py`` plans with: a checkpoint written by ``train.py`` (its robot and skill
rebuilt from the configs stored in it), checked against the configured skill."""
from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from ..manifold.model import CheckpointError, TangentSpaceModel
from .config import _robot, explicit_choices, resolve_skill
from .faults import unreadable_reason
from .schema import PipelineConfigError

log = logging.getLogger(__name__)

__all__ = ["checkpoint_file", "skill_of_checkpoint", "load_checked_model"]


def checkpoint_file(path: Path) -> Path:
    """A checkpoint path, or a (train.py run) directory holding one."""
    if path.is_dir():
        for candidate in (path / "checkpoints" / "model.pt", path / "model.pt"):
            if candidate.is_file():
                return candidate
    return path


def _load_model(path: Path) -> TangentSpaceModel:
    try:
        return TangentSpaceModel.load(path)
    except CheckpointError as exc:
        # a file torch cannot read: why in a few words, not torch's advice
        unreadable = "cannot read checkpoint" in str(exc) and exc.__context__ is not None
        what = (f"the file cannot be read: {unreadable_reason(exc.__context__)}" if unreadable
                else str(exc))
        raise PipelineConfigError(
            f"checkpoint={path}: {what}. Give a model.pt written by train.py (e.g. "
            f"outputs/train/<date>/<time>/checkpoints/model.pt), or checkpoint=null to train "
            f"one first") from None


def skill_of_checkpoint(cfg: DictConfig, path) -> tuple[object, TangentSpaceModel]:
    """The skill to plan with for a checkpoint, and the loaded model.

    A checkpoint written by train.py holds its robot and skill configs
    (``meta["robot_config"]``, ``meta["skill_config"]``): the robot is rebuilt from the URDF at
    the recorded absolute path (``urdf_path``; a URDF whose content hash differs from the recorded
    ``urdf_sha256`` is an error) and the skill from its config, whatever ``cfg.robot`` /
    ``cfg.skill`` say, unless ``robot=`` / ``skill=`` were given on the command line: then they
    must name the checkpoint's. Older checkpoints (no configs in meta) use the configured skill,
    checked against the model's skill name, robot name and D (:func:`load_checked_model`).

    Raises:
        PipelineConfigError: an unreadable checkpoint, an explicit robot=/skill= that contradicts
            it (naming both), a changed or missing URDF, a demonstration skill's checkpoint.
    """
    from ..skills.config import skill_from_config

    path = checkpoint_file(Path(path))
    model = _load_model(path)
    meta = model.meta or {}
    rcfg, scfg = meta.get("robot_config"), meta.get("skill_config")
    if scfg is None:                       # a checkpoint from before configs were stored
        skill = resolve_skill(cfg)
        return skill, load_checked_model(path, skill, model=model)
    explicit = explicit_choices()
    m_robot = (rcfg or {}).get("name")
    for group, mine in (("robot", m_robot), ("skill", scfg.get("name"))):
        if group not in explicit:
            continue
        node = cfg.get(group)
        given = node.get("name") if node is not None else None
        if given != mine:
            raise PipelineConfigError(
                f"{group}={explicit[group]} contradicts checkpoint={path}: the model was trained "
                f"on {group} {mine!r} (robot {m_robot!r}, skill {scfg.get('name')!r}), the "
                f"command line asks for {group} {given!r}; drop {group}= to plan with the "
                f"checkpoint's {group}, or give a checkpoint of {group} {given!r}")
    if scfg.get("type") == "demonstrations" or rcfg is None:
        raise PipelineConfigError(
            f"checkpoint={path} is a model of the demonstration skill {scfg.get('name')!r} (no "
            f"robot, no oracle); plan.py plans robot skills. Use "
            f"tm.DemonstrationPlanner (python -m torchmanifold.experiments.table4)")
    if scfg.get("type") == "python" and not scfg.get("factory"):
        scfg = _with_factory(scfg)
    try:
        robot = _robot(rcfg, None)
        skill = skill_from_config(scfg, robot)
    except ValueError as exc:
        raise PipelineConfigError(f"checkpoint={path}: its {exc}") from None
    log.info("checkpoint %s: robot %s (URDF %s, sha256 %s...) and skill %s from its configs",
             path, robot.name, rcfg.get("urdf_path"), robot.urdf_sha256[:12], skill.name)
    return skill, load_checked_model(path, skill, model=model)


def _with_factory(scfg: dict) -> dict:
    """A ``type: python`` skill config of a checkpoint written before skill configs named their
    ``factory``: the shipped skill's factory of the same name."""
    from ..skills.registry import available_skills, skill_config

    if scfg.get("name") in available_skills():
        return {**scfg, "factory": skill_config(scfg["name"]).get("factory")}
    return scfg


def load_checked_model(path, skill, model: TangentSpaceModel | None = None) -> TangentSpaceModel:
    """Load a checkpoint and check that it is a model of ``skill``.

    Args:
        path: a ``model.pt`` file, or a directory holding ``checkpoints/model.pt`` or
            ``model.pt``.
        skill: the configured skill.
        model: the checkpoint, already loaded (else it is read from ``path``).

    Raises:
        PipelineConfigError: a missing or unreadable checkpoint, or a model of another skill,
            robot or state dimension (a model without skill metadata is checked by D only).
    """
    path = checkpoint_file(Path(path))
    if model is None:
        model = _load_model(path)
    meta = model.meta or {}
    m_skill, m_robot = meta.get("skill"), meta.get("robot")
    configured = f"skill={skill.name} (robot={skill.robot.name}, D={skill.dim})"
    found = (f"skill {m_skill!r} (robot {m_robot!r}, D={model.dim})"
             if m_skill or m_robot else f"a model of a D={model.dim} state space")
    if ((m_skill is not None and m_skill != skill.name)
            or (m_robot is not None and m_robot != skill.robot.name) or model.dim != skill.dim):
        hint = (f"; plan with robot={m_robot} skill={m_skill}" if m_skill and m_robot else "")
        raise PipelineConfigError(
            f"checkpoint={path} is a model of {found}, but the config asks for {configured}"
            f"{hint}, or give a checkpoint of {skill.name}")
    if m_skill is None:
        log.warning("checkpoint %s names no skill (a model fitted outside train.py?); "
                    "only its state dimension D=%d was checked against %s", path, model.dim,
                    skill.name)
    return model
