"""Reading the training config: the robot/skill pair and the model settings."""
from __future__ import annotations

from dataclasses import dataclass

from omegaconf import DictConfig

from ..manifold.fit import INITS, SOLVERS, check_sizes
from ..skills import Skill, available_skills, load_skill


class PipelineConfigError(ValueError):
    """A training config that names an impossible combination (a skill of another robot, a robot
    without skills, a bad model setting)."""


def _skills_by_robot() -> dict[str, list[str]]:
    """Registered skill names grouped by their robot's name (loads the skills' robots)."""
    out: dict[str, list[str]] = {}
    for name in available_skills():
        out.setdefault(load_skill(name).robot.name, []).append(name)
    return out


def _known_pairs() -> str:
    return "; ".join(f"robot={r}: {', '.join(s)}" for r, s in sorted(_skills_by_robot().items()))


def resolve_skill(cfg: DictConfig) -> Skill:
    """The skill ``cfg`` asks for, checked against its robot.

    ``cfg.robot.name`` is the robot; ``cfg.skill`` (``name``, ``robot``) the skill config, chosen
    by the robot's config unless ``skill=<name>`` overrides it.

    Raises:
        PipelineConfigError: no skill for the robot, or a skill of another robot.
        ValueError: a skill name the registry does not know (from :func:`tm.load_skill`).
    """
    robot = cfg.robot.name
    skill_cfg = cfg.get("skill")
    if skill_cfg is None or skill_cfg.get("name") is None:
        raise PipelineConfigError(
            f"robot={robot}: no skill chosen and the robot config names no default skill. "
            f"Choose one of the available robot/skill pairs: {_known_pairs()}")
    name = skill_cfg.name
    declared = skill_cfg.get("robot")
    if declared is not None and declared != robot:
        own = _skills_by_robot().get(robot)
        other = (f"pick a skill of {robot} ({', '.join(own)})" if own
                 else f"robot {robot} has no skill yet")
        raise PipelineConfigError(
            f"skill={name} is a skill of robot {declared!r}, but robot={robot} was chosen; "
            f"use robot={declared}, or {other}. Available pairs: {_known_pairs()}")
    try:
        skill = load_skill(name)
    except ValueError as exc:         # an unknown name: the registry lists the known ones
        raise PipelineConfigError(f"skill.name={name}: {exc}") from None
    if not isinstance(skill, Skill):     # learnt from demonstrations: no robot, no oracle
        raise PipelineConfigError(
            f"skill={name} is a set of demonstrations ({type(skill).__name__}), not a robot "
            f"skill train.py can solve; fit it with tm.fit_manifold(skill.dataset(), d=1) or "
            f"run python -m torchmanifold.experiments.table4. Available pairs: {_known_pairs()}")
    if skill.robot.name != robot:
        raise PipelineConfigError(
            f"skill={name} runs on robot {skill.robot.name!r} but robot={robot} was chosen "
            f"(configs/skill/{name}.yaml says robot: {declared!r}). Available pairs: "
            f"{_known_pairs()}")
    return skill


@dataclass(frozen=True)
class ModelConfig:
    """The checked ``cfg.model`` (see configs/model/default.yaml).

    Attributes:
        d: manifold dimension, or ``"auto"``.
        num_kernels, lam, restarts, neighbours, space, solver, max_iter, tol, init, batch_size,
            lr: as in :func:`tm.fit_manifold`.
    """

    d: int | str
    num_kernels: int
    lam: float
    restarts: int
    neighbours: int
    space: str
    solver: str
    max_iter: int
    tol: float
    init: str
    batch_size: int
    lr: float


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise PipelineConfigError(f"{name}: expected a positive integer, got {value!r}")
    return value


def _positive_float(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise PipelineConfigError(f"{name}: expected a positive number, got {value!r}")
    return float(value)


def check_model_sizes(num_points: int, dim: int, d: int, num_kernels: int, where: str) -> None:
    """:func:`fit.check_sizes` with the config's names and the data's context in the message."""
    try:
        check_sizes(num_points, dim, d, num_kernels)
    except ValueError as exc:
        raise PipelineConfigError(f"model.{exc} ({where}: D={dim}, N={num_points} points)"
                                  ) from None


def model_config(model: DictConfig) -> ModelConfig:
    """Check ``cfg.model`` and return it as a :class:`ModelConfig`."""
    d = model.d
    if not (d == "auto" or (isinstance(d, int) and not isinstance(d, bool) and d >= 1)):
        raise PipelineConfigError(f"model.d: expected a positive integer or 'auto', got {d!r}")
    if model.solver not in SOLVERS:
        raise PipelineConfigError(f"model.solver: expected one of {tuple(SOLVERS)}, got "
                                  f"{model.solver!r}")
    if model.space not in ("auto", "task", "state"):
        raise PipelineConfigError(f"model.space: expected 'auto', 'task' or 'state', "
                                  f"got {model.space!r}")
    init = model.get("init", "pca")
    if init not in INITS:
        raise PipelineConfigError(f"model.init: expected one of {INITS}, got {init!r}")
    tol = model.tol
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or tol < 0:
        raise PipelineConfigError(f"model.tol: expected a number >= 0, got {tol!r}")
    return ModelConfig(d=d, num_kernels=_positive_int("model.num_kernels", model.num_kernels),
                       lam=_positive_float("model.lambda", model["lambda"]),
                       restarts=_positive_int("model.restarts", model.restarts),
                       neighbours=_positive_int("model.neighbours", model.neighbours),
                       space=model.space, solver=model.solver,
                       max_iter=_positive_int("model.max_iter", model.max_iter), tol=float(tol),
                       init=init,
                       batch_size=_positive_int("model.batch_size", model.batch_size),
                       lr=_positive_float("model.lr", model.lr))
