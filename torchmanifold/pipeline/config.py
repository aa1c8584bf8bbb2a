"""Reading the training config: the robot and skill (from their YAML configs) and the model
settings.

Where config files are: Hydra's config search path (``HydraConfig.get().runtime.config_sources``:
the repository's configs/, every ``--config-dir`` / ``hydra.searchpath`` entry and the package's
``pkg://torchmanifold.configs`` (the shipped skills), in Hydra's order), or, outside a Hydra run,
the repository's configs/ and the package's. A robot's relative ``urdf`` (and a skill's relative
target ``file``) is resolved against
the directory of the config file that holds it, then against the working directory.

The skill: ``skill=<name>`` chooses ``skill/<name>.yaml``; without it the robot config's
``skill`` key names the default, read from ``skill/<that name>.yaml`` on the search path; a robot
config with neither is an error listing the skill configs there.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..manifold.fit import check_sizes
from ..robots.registry import (available_robots, load_robot, resolve_urdf, robot_config,
                               robot_from_config)
from ..skills import Skill
from ..skills.cache import CacheError
from ..skills.config import demonstration_from_config, reachable_fraction, skill_from_config
from ..skills.schema import prune
from .schema import PipelineConfigError

log = logging.getLogger(__name__)

#: the repository's configs/ (used outside a Hydra run)
REPO_CONFIGS = Path(__file__).resolve().parents[2] / "configs"
#: the package's configs (the shipped skills), ``pkg://torchmanifold.configs`` on the search path
PACKAGE_CONFIGS = Path(__file__).resolve().parents[1] / "configs"


# ---------------------------------------------------------------------------- search path
def _hydra():
    from hydra.core.hydra_config import HydraConfig

    return HydraConfig.get() if HydraConfig.initialized() else None


def config_dirs() -> list[Path]:
    """The directories of the config search path, in Hydra's order (see the module docstring)."""
    hc = _hydra()
    dirs = []
    if hc is not None:
        for src in hc.runtime.config_sources:
            if src.schema == "file" and src.path:
                dirs.append(Path(src.path))
            elif src.schema == "pkg" and src.path:
                dirs.append(_package_dir(src.path))
    if not dirs:
        dirs = [REPO_CONFIGS]
    if PACKAGE_CONFIGS not in dirs:      # a hydra.searchpath override that left it out
        dirs.append(PACKAGE_CONFIGS)
    return [d for d in dirs if d.is_dir()]


def _package_dir(module: str) -> Path:
    """The directory of a ``pkg://`` search path entry (an installed package's folder)."""
    import importlib.resources

    try:
        return Path(str(importlib.resources.files(module.replace("/", "."))))
    except (ModuleNotFoundError, TypeError):
        return Path(module)


def group_file(group: str, name: str) -> Path | None:
    """The first ``<dir>/<group>/<name>.yaml`` on the search path, or None."""
    for d in config_dirs():
        f = d / group / f"{name}.yaml"
        if f.is_file():
            return f
    return None


def _choice(group: str, fallback: str | None) -> str | None:
    hc = _hydra()
    if hc is not None:
        choice = hc.runtime.choices.get(group)
        if choice:
            return str(choice)
    return fallback


def explicit_choices() -> dict[str, str]:
    """``robot=`` / ``skill=`` given on the command line (Hydra's ``overrides.task``); empty
    outside a Hydra run."""
    hc = _hydra()
    out: dict[str, str] = {}
    if hc is None:
        return out
    for item in hc.overrides.task:
        key, sep, value = str(item).lstrip("+~").partition("=")
        if sep and key in ("robot", "skill", "robot.name", "skill.name"):
            out[key.split(".")[0]] = value
    return out


def _given(key: str) -> bool:
    """Whether ``key=...`` was given on the command line (False outside a Hydra run)."""
    hc = _hydra()
    return hc is not None and any(str(o).lstrip("+~").partition("=")[0] == key
                                  for o in hc.overrides.task)


def skill_configs() -> dict[str, list[str]]:
    """The skill configs on the search path grouped by their robot (``-`` for demonstration
    skills): {robot: [skill file names]}."""
    out: dict[str, list[str]] = {}
    seen = set()
    for d in config_dirs():
        for f in sorted((d / "skill").glob("*.yaml")):
            if f.stem in seen:
                continue
            seen.add(f.stem)
            try:
                node = OmegaConf.load(f)
                robot = node.get("robot") or "-"
            except Exception:      # an unreadable file is reported when it is chosen
                robot = "?"
            out.setdefault(str(robot), []).append(f.stem)
    return out


def _known_pairs(first: str | None = None) -> str:
    """The skill configs by robot, ``first``'s (the chosen robot's) first."""
    pairs = sorted(skill_configs().items(), key=lambda kv: (kv[0] != first, kv[0] == "-", kv[0]))
    return "; ".join(f"robot={r}: {', '.join(s)}" if r != "-" else f"no robot: {', '.join(s)}"
                     for r, s in pairs)


# ---------------------------------------------------------------------------- resolution
@dataclass
class Resolved:
    """The robot and skill a config asks for.

    Attributes:
        skill: a :class:`Skill`, or a :class:`DemonstrationSkill` (``kind == "demonstrations"``).
        robot: the :class:`Robot` (None for demonstrations).
        robot_config: the robot config as a plain dict, with ``urdf_path`` (the resolved
            absolute URDF path) and ``urdf_sha256`` (None for demonstrations).
        skill_config: the skill config as a plain dict (a target file's path made absolute).
        kind: ``"robot"`` or ``"demonstrations"``.
        per_demo, radius: demonstrations: points per demonstration and the graph's start
            radius relative to the extent.
    """

    skill: object
    robot: object | None
    robot_config: dict | None
    skill_config: dict
    kind: str = "robot"
    per_demo: int | None = None
    radius: float | None = None
    files: dict = field(default_factory=dict)


def _container(node) -> dict:
    """A config node as a plain dict without its null entries (null: not given)."""
    if isinstance(node, DictConfig):
        return prune(OmegaConf.to_container(node, resolve=True))
    return prune(dict(node))


def _skill_node(cfg: DictConfig, robot_cfg: dict | None) -> tuple[dict, Path | None]:
    """The skill config dict and its file: ``cfg.skill``, or the robot's default skill."""
    node = cfg.get("skill")
    if node is not None:
        spec = _container(node)
        if spec.get("name") is None:
            raise PipelineConfigError(f"skill.name: required; the skill config "
                                      f"{_choice('skill', '?')} has none")
        return spec, group_file("skill", _choice("skill", spec["name"]))
    robot = (robot_cfg or {}).get("name", "?")
    default = (robot_cfg or {}).get("skill")
    if default is None:
        raise PipelineConfigError(
            f"robot={robot}: no skill chosen and the robot config names no default skill "
            f"(robot.skill). Choose one with skill=<name>; skill configs on the search path: "
            f"{_known_pairs(robot)}")
    path = group_file("skill", default)
    if path is None:
        raise PipelineConfigError(
            f"robot.skill: robot {robot}'s default skill {default!r} has no config "
            f"skill/{default}.yaml on the search path ({', '.join(map(str, config_dirs()))}); "
            f"skill configs there: {_known_pairs(robot)}")
    return _container(OmegaConf.load(path)), path


def _robot(spec: dict, path: Path | None):
    """The robot of a config dict: the shared named robot when the dict is the package's."""
    name = spec.get("name")
    kinematic = ("name", "urdf", "root", "tip", "joints", "fixed", "ties")
    if name in available_robots() and all(spec.get(k) == robot_config(name).get(k)
                                          for k in kinematic):
        robot = load_robot(name)
        if spec.get("urdf_sha256") not in (None, robot.urdf_sha256):
            robot_from_config(spec)      # raises the hash mismatch, naming both
        return robot
    return robot_from_config(spec, base_dirs=[path.parent] if path is not None else [])


def resolve(cfg: DictConfig, *, check_reach: bool = True) -> Resolved:
    """Build the robot and the skill ``cfg`` asks for, checked against each other.

    Args:
        cfg: the composed config (``cfg.robot``, optional ``cfg.skill``, ``cfg.data``).
        check_reach: probe ``data.reach_check`` targets with the oracle (config skills only)
            and reject targets mostly out of reach.

    Raises:
        PipelineConfigError: naming the key: no skill, a skill of another robot, a URDF that does
            not exist, a link or joint not in it, a bad cost/target/task entry, targets out of
            reach (with the reachable share).
    """
    robot_cfg = _container(cfg.robot) if cfg.get("robot") is not None else None
    skill_cfg, skill_path = _skill_node(cfg, robot_cfg)
    base = [skill_path.parent] if skill_path is not None else []
    try:
        if skill_cfg.get("type") == "demonstrations":
            skill, per_demo, radius = demonstration_from_config(skill_cfg)
            given = explicit_choices()
            if "robot" in given:
                log.warning("robot=%s is not used: skill %s is learnt from demonstrations (no "
                            "robot)", given["robot"], skill.name)
            if _given("data.n"):
                log.warning("data.n is not used by demonstration skills: %s trains on "
                            "skill.per_demo=%d points per demonstration", skill.name, per_demo)
            return Resolved(skill, None, None, skill_cfg, "demonstrations", per_demo, radius)
        if robot_cfg is None:
            raise PipelineConfigError(f"robot: skill {skill_cfg.get('name')} needs a robot config "
                                      f"(robot=<name>)")
        declared = skill_cfg.get("robot")
        name = skill_cfg.get("name")
        robot_name = robot_cfg.get("name")
        if declared is not None and declared != robot_name:
            own = skill_configs().get(str(robot_name))
            other = (f"pick a skill of {robot_name} ({', '.join(own)})" if own
                     else f"robot {robot_name} has no skill config yet")
            raise PipelineConfigError(
                f"skill={name} is a skill of robot {declared!r}, but robot={robot_name} was "
                f"chosen (skill.robot: {declared}); use robot={declared}, or {other}. Skill "
                f"configs: {_known_pairs(robot_name)}")
        robot_path = group_file("robot", _choice("robot", robot_name))
        robot = _robot(robot_cfg, robot_path)
        skill = skill_from_config(skill_cfg, robot, base_dirs=base)
    except PipelineConfigError:
        raise
    except ValueError as exc:
        raise PipelineConfigError(str(exc)) from None
    if not robot_cfg.get("urdf_path"):
        robot_cfg["urdf_path"] = str(resolve_urdf(
            robot_cfg["urdf"], [robot_path.parent] if robot_path is not None else []))
    robot_cfg["urdf_sha256"] = robot.urdf_sha256
    targets = skill_cfg.get("targets") or {}
    if targets.get("type") == "file":      # absolute, so a checkpoint's config finds it again
        p = Path(targets["path"]).expanduser()
        if not p.is_absolute():
            p = next((b / p for b in base + [Path.cwd()] if (b / p).is_file()), p)
        targets["path"] = str(p.resolve())
    res = Resolved(skill, robot, robot_cfg, skill_cfg, "robot",
                   files={"robot": robot_path, "skill": skill_path})
    count = int((cfg.get("data") or {}).get("reach_check", 0) or 0)
    if check_reach and count > 0 and skill_cfg.get("type", "config") == "config":
        check_reachable(skill, count, int((cfg.get("data") or {}).get("seed", 0)))
    return res


#: a reachability probe below this share of solved targets is an error
MIN_REACHABLE = 0.5


def check_reachable(skill: Skill, count: int, seed: int = 0) -> float:
    """Probe ``count`` of the skill's targets with the oracle before the dataset is made.

    Raises:
        PipelineConfigError: fewer than :data:`MIN_REACHABLE` of them are reachable.
    """
    frac, tried = reachable_fraction(skill, count, seed)
    if frac < MIN_REACHABLE:
        raise PipelineConfigError(
            f"skill.targets: only {round(frac * tried)} of {tried} probe targets "
            f"({100 * frac:.0f} %) of skill {skill.name} are reachable by robot "
            f"{skill.robot.name} (its oracle found no joint state reaching them within the "
            f"joint limits); move the targets into the robot's workspace")
    if frac < 1.0:
        log.warning("skill %s: %.0f %% of %d probe targets are reachable; the oracle discards "
                    "the others while making the data", skill.name, 100 * frac, tried)
    return frac


def data_cached(skill: Skill, n: int, seed: int, cache_dir) -> bool:
    """Whether ``skill.dataset(n, seed, cache_dir=cache_dir)`` finds its n solved targets in
    the cache, so that the oracle will not run (and a reach probe would learn nothing): a
    skill without a target pool whose random stream is stored with enough solved rows. An
    unreadable or mismatched file counts as not cached (the dataset then reports it)."""
    if skill.pool is not None:
        return False
    files = skill._files("random", int(seed), skill.chunk_size, cache_dir)
    if files is None:
        return False
    try:
        blob = files.load()
    except CacheError:
        return False
    return blob is not None and int(blob["rows"]["ok"].sum()) >= int(n)


def resolve_skill(cfg: DictConfig) -> Skill:
    """The robot skill ``cfg`` asks for (:func:`resolve` without the reach probe).

    Raises:
        PipelineConfigError: as :func:`resolve`, or a demonstration skill.
    """
    res = resolve(cfg, check_reach=False)
    if res.kind != "robot":
        raise PipelineConfigError(
            f"skill={res.skill_config['name']} is a set of demonstrations "
            f"({type(res.skill).__name__}), not a robot skill with an oracle")
    return res.skill


def check_model_sizes(num_points: int, dim: int, d: int, num_kernels: int, where: str,
                      points_key: str = "data.n") -> None:
    """:func:`fit.check_sizes` with the config's names and the data's context in the message.

    Too few points for the kernels names both settings, the one given on the command line first
    (``data.n=3`` is the user's mistake when they wrote it, ``model.num_kernels`` when they wrote
    that).

    Args:
        num_points: N; dim: D; d: the manifold dimension; num_kernels: K.
        where: the skill, for the message.
        points_key: the setting that gives N (``data.n``, or ``skill.per_demo`` for
            demonstrations).

    Raises:
        PipelineConfigError: naming the settings.
    """
    try:
        check_sizes(num_points, dim, d, num_kernels)
    except ValueError as exc:
        if num_kernels > num_points and str(exc).startswith("num_kernels: ") and \
                num_kernels >= 2:
            pair = [(points_key, num_points), ("model.num_kernels", num_kernels)]
            if _given("model.num_kernels") and not _given(points_key):
                pair.reverse()
            first, second = (f"{k}={v}" for k, v in pair)
            fewer = f" or model.num_kernels <= {num_points}" if num_points >= 2 else ""
            raise PipelineConfigError(
                f"{first} with {second}: {num_kernels} kernels need at least as many points, "
                f"got {num_points} ({where}: D={dim}); give {points_key} >= {num_kernels}"
                f"{fewer}") from None
        raise PipelineConfigError(f"model.{exc} ({where}: D={dim}, N={num_points} points)"
                                  ) from None
