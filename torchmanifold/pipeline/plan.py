"""``run(cfg)``: everything ``python plan.py`` does, callable from tests and notebooks.

1. check the planner settings; with a ``checkpoint``, load it and rebuild its robot and skill
   from the configs train.py stored in it (:func:`skill_of_checkpoint`; an explicit ``robot=``
   or ``skill=`` that contradicts them is an error, a changed URDF too); older checkpoints and
   ``checkpoint=null`` use the configured skill (as ``train.py`` does); then check the queries,
   before anything slow runs;
2. with ``checkpoint=null`` train a model first with the same config
   (:func:`torchmanifold.pipeline.train.run`, into ``<run dir>/train/``); every model is checked
   to be one of that skill (its robot, skill and state dimension);
3. build the start/goal states: random oracle solutions, task-space targets solved by the
   oracle, or explicit joint states (``queries.mode``);
4. plan all queries with one batched :func:`tm.geodesic` call and give each path a minimum-jerk
   time parameterisation (:func:`tm.time_parameterise`);
5. write ``paths.npz``, ``summary.json`` and ``paths.png`` into ``paths.output_dir`` (each
   atomically), and log the figure and the numbers to TensorBoard.

``paths.npz`` holds, for B queries of T waypoints in a D-dimensional state space and an
m-dimensional task space (S time samples):

==================  ============  =========================================================
path, initial       (B, T, D)     the planned paths and their initial paths (Algorithm 1)
start, goal         (B, D)        the query states (path[:, 0] and path[:, -1])
task_path           (B, T, m)     the task points of the waypoints (``skill.task``)
start_target,       (B, m)        the task-space targets the start/goal states solve
goal_target                       (modes ``random`` and ``targets`` only)
length              (B,)          polyline length
converged           (B,) bool     the planner's step tolerance was met
iterations          (B,) int      optimisation iterations
manifold_error      (B,)          share of the path's segments off the tangent spaces
support_distance    (B,)          largest distance of a waypoint to the data, in units of ℓ
extrapolation       (B,) bool     support_distance > geodesic.support_radius
at_limit            (B,) bool     some waypoint lies on a joint limit
duration            (B,)          seconds (only with ``duration`` set)
times               (B, S)        sample times of the time parameterisation
traj_states,        (B, S, D)     reference states and velocities at those times
traj_velocities
==================  ============  =========================================================
"""
from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import os
import statistics
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

from .._files import atomic_file, json_safe
from ..manifold.model import CheckpointError, TangentSpaceModel
from ..planning import GeodesicSettings, Obstacles, geodesic, time_parameterise
from . import logging as tblog
from .config import PipelineConfigError, resolve_skill
from .viz.geodesics import geodesic_figure
from .viz.obstacles import obstacle_figure

log = logging.getLogger(__name__)

MODES = ("random", "targets", "states")
PATHS_NAME = "paths.npz"
SUMMARY_NAME = "summary.json"
FIGURE_NAME = "paths.png"
TRAIN_DIR = "train"
# keys of plan.yaml that the training run (checkpoint=null) does not need
PLAN_KEYS = ("checkpoint", "queries", "num_points", "geodesic", "duration", "time_samples",
             "figure", "obstacles", "obstacle_mode", "obstacle")


# ---------------------------------------------------------------------------- config
def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def geodesic_settings(cfg: DictConfig) -> GeodesicSettings:
    """``num_points`` and the non-null ``geodesic.*`` entries as :class:`GeodesicSettings`.

    Raises:
        PipelineConfigError: an unknown key or a value the settings reject.
    """
    node = cfg.get("geodesic") or {}
    if not isinstance(node, (DictConfig, dict)):
        raise PipelineConfigError(f"geodesic: expected a mapping of GeodesicSettings fields, "
                                  f"got {node!r}")
    fields = {f.name for f in dataclasses.fields(GeodesicSettings)} - {"num_points"}
    overrides = {}
    for key, value in (OmegaConf.to_container(node, resolve=True)
                       if isinstance(node, DictConfig) else dict(node)).items():
        if key not in fields:
            raise PipelineConfigError(f"geodesic.{key}: not a setting of tm.geodesic; expected "
                                      f"one of {sorted(fields)} (the number of waypoints is "
                                      f"num_points)")
        if value is not None:
            overrides[key] = value
    num_points = cfg.get("num_points", 20)
    if not _is_int(num_points) or num_points < 2:
        raise PipelineConfigError(f"num_points: expected an integer >= 2, got {num_points!r}")
    try:
        return GeodesicSettings(num_points=num_points, **overrides)
    except (TypeError, ValueError) as exc:
        raise PipelineConfigError(f"geodesic.{exc}") from None


def obstacle_spec(cfg: DictConfig, skill):
    """``cfg.obstacles`` (a list of ``{type: sphere, center, radius}`` / ``{type: box, center,
    half_extents}`` in the skill's task space), ``obstacle_mode`` and ``obstacle.*``
    (:class:`ObstacleSettings` fields) as (shapes or None, mode, settings).

    Raises:
        PipelineConfigError: a malformed obstacle, a wrong task dimension, a bad mode or setting.
    """
    from ..planning.obstacles import MODES, Box, ObstacleSettings, Sphere

    node = cfg.get("obstacles")
    if isinstance(node, ListConfig):
        node = OmegaConf.to_container(node, resolve=True)
    if not node:
        return None, None, None
    if not isinstance(node, list):
        raise PipelineConfigError(f"obstacles: expected a list of {{type: sphere|box, ...}}, "
                                  f"got {node!r}")
    m = skill.task_dim
    shapes = []
    for i, o in enumerate(node):
        key = f"obstacles[{i}]"
        if not isinstance(o, dict) or o.get("type") not in ("sphere", "box"):
            raise PipelineConfigError(f"{key}: expected {{type: sphere, center, radius}} or "
                                      f"{{type: box, center, half_extents}}, got {o!r}")
        center = _matrix(f"{key}.center", o.get("center"), m, f"a point of skill "
                         f"{skill.name}'s m={m} task space")[0]
        try:
            if o["type"] == "sphere":
                extra = set(o) - {"type", "center", "radius"}
                shapes.append(Sphere(center, o.get("radius")))
            else:
                extra = set(o) - {"type", "center", "half_extents"}
                half = _matrix(f"{key}.half_extents", o.get("half_extents"), m, "half extents")[0]
                shapes.append(Box(center, half))
        except ValueError as exc:
            raise PipelineConfigError(f"{key}.{exc}") from None
        if extra:
            raise PipelineConfigError(f"{key}: unknown keys {sorted(extra)}")
    mode = cfg.get("obstacle_mode", "points")
    if mode not in MODES:
        raise PipelineConfigError(f"obstacle_mode: expected one of {MODES}, got {mode!r}")
    opts = cfg.get("obstacle") or {}
    opts = OmegaConf.to_container(opts, resolve=True) if isinstance(opts, DictConfig) else dict(opts)
    fields = {f.name for f in dataclasses.fields(ObstacleSettings)}
    for key in opts:
        if key not in fields:
            raise PipelineConfigError(f"obstacle.{key}: not a setting of ObstacleSettings; "
                                      f"expected one of {sorted(fields)}")
    try:
        settings = ObstacleSettings(**{k: v for k, v in opts.items() if v is not None})
    except (TypeError, ValueError) as exc:
        raise PipelineConfigError(f"obstacle.{exc}") from None
    return shapes, mode, settings


def _duration(cfg: DictConfig) -> tuple[float | None, int]:
    duration = cfg.get("duration")
    samples = cfg.get("time_samples", 50)
    if duration is not None and not (_is_number(duration) and duration > 0
                                     and math.isfinite(duration)):
        raise PipelineConfigError(f"duration: expected a positive number of seconds (or null "
                                  f"for no time parameterisation), got {duration!r}")
    if not _is_int(samples) or samples < 2:
        raise PipelineConfigError(f"time_samples: expected an integer >= 2, got {samples!r}")
    return (None if duration is None else float(duration)), samples


def _matrix(key: str, value, cols: int, what: str) -> torch.Tensor:
    """A config list of ``cols`` numbers, or a list of such lists, as a (B, cols) float64 tensor."""
    expected = (f"a list of {cols} numbers ({what}) or a list of such lists")
    if isinstance(value, ListConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if value is None:
        raise PipelineConfigError(f"{key}: required by this queries.mode; expected {expected}")
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise PipelineConfigError(f"{key}: expected {expected}, got {value!r}")
    rows = value if isinstance(value[0], (list, tuple)) else [value]
    for i, row in enumerate(rows):
        if (not isinstance(row, (list, tuple)) or len(row) != cols
                or not all(_is_number(v) for v in row)):
            where = f"{key}[{i}]" if rows is value else key
            raise PipelineConfigError(f"{where}: expected {cols} numbers ({what}), got {row!r}")
        if not all(math.isfinite(v) for v in row):
            where = f"{key}[{i}]" if rows is value else key
            raise PipelineConfigError(f"{where}: expected finite numbers, got {row!r}")
    return torch.tensor(rows, dtype=torch.float64)


@dataclasses.dataclass(frozen=True)
class QuerySpec:
    """The checked ``cfg.queries``.

    Attributes:
        mode: ``random``, ``targets`` or ``states``.
        n: queries (random).
        seed: seed of the targets and the oracle's starts.
        start, goal: (B, m) targets or (B, D) states (targets / states), else None.
    """

    mode: str
    n: int
    seed: int
    start: torch.Tensor | None
    goal: torch.Tensor | None


def query_spec(cfg: DictConfig, skill) -> QuerySpec:
    """Check ``cfg.queries`` against the skill (task dimension m, state dimension D, limits).

    Raises:
        PipelineConfigError: an unknown mode, a missing or malformed start/goal, start/goal of
            different lengths, start/goal given with mode=random, states outside the joint limits.
    """
    q = cfg.get("queries")
    if q is None:
        raise PipelineConfigError("queries: missing; expected queries.mode and its settings")
    mode = q.get("mode")
    if mode not in MODES:
        raise PipelineConfigError(f"queries.mode: expected one of {MODES}, got {mode!r}")
    n, seed = q.get("n", 10), q.get("seed", 0)
    if not _is_int(seed):
        raise PipelineConfigError(f"queries.seed: expected an integer, got {seed!r}")
    start, goal = q.get("start"), q.get("goal")
    if mode == "random":
        if not _is_int(n) or n < 1:
            raise PipelineConfigError(f"queries.n: expected a positive integer, got {n!r}")
        if start is not None or goal is not None:
            raise PipelineConfigError(
                "queries.start/queries.goal are set but queries.mode=random samples its own; "
                "use queries.mode=targets for task-space targets or queries.mode=states for "
                "joint states")
        return QuerySpec(mode, n, seed, None, None)
    if mode == "targets":
        what = f"a task-space target of skill {skill.name}, m={skill.task_dim}"
        start = _matrix("queries.start", start, skill.task_dim, what)
        goal = _matrix("queries.goal", goal, skill.task_dim, what)
    else:
        what = f"a joint state of robot {skill.robot.name}, D={skill.dim}"
        start = _matrix("queries.start", start, skill.dim, what)
        goal = _matrix("queries.goal", goal, skill.dim, what)
        lower, upper = skill.robot.lower.double(), skill.robot.upper.double()
        for key, states in (("queries.start", start), ("queries.goal", goal)):
            bad = (states < lower) | (states > upper)
            if bool(bad.any()):
                i, j = (int(v) for v in bad.nonzero()[0])
                names = list(getattr(skill.robot, "joint_names", []) or [])
                joint = names[j] if len(names) == skill.dim else f"q{j + 1}"
                raise PipelineConfigError(
                    f"{key}[{i}]: {joint} = {float(states[i, j]):.4g} is outside the joint "
                    f"limits [{float(lower[j]):.4g}, {float(upper[j]):.4g}] of robot "
                    f"{skill.robot.name} (states are in radians)")
    if start.shape[0] != goal.shape[0]:
        raise PipelineConfigError(f"queries.goal: expected as many entries as queries.start "
                                  f"({start.shape[0]}), got {goal.shape[0]}")
    return QuerySpec(mode, start.shape[0], seed, start, goal)


# ---------------------------------------------------------------------------- model
def _checkpoint_file(path: Path) -> Path:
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
        raise PipelineConfigError(
            f"checkpoint={path}: {exc}. Give a model.pt written by train.py (e.g. "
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
    from .config import _robot, explicit_choices
    from ..skills.config import skill_from_config

    path = _checkpoint_file(Path(path))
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
    try:
        robot = _robot(rcfg, None)
        skill = skill_from_config(scfg, robot)
    except ValueError as exc:
        raise PipelineConfigError(f"checkpoint={path}: its {exc}") from None
    log.info("checkpoint %s: robot %s (URDF %s, sha256 %s...) and skill %s from its configs",
             path, robot.name, rcfg.get("urdf_path"), robot.urdf_sha256[:12], skill.name)
    return skill, load_checked_model(path, skill, model=model)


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
    path = _checkpoint_file(Path(path))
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


def _train_first(cfg: DictConfig, out_dir: Path) -> tuple[Path, dict]:
    """Train a model with the plan config's training settings into ``out_dir/train``."""
    from .train import run as train_run

    tcfg = copy.deepcopy(cfg)
    with open_dict(tcfg):
        for key in PLAN_KEYS:
            tcfg.pop(key, None)
        tcfg.paths.output_dir = str(out_dir / TRAIN_DIR)
        tcfg.paths.checkpoint = str(out_dir / TRAIN_DIR / "checkpoints" / "model.pt")
    log.info("checkpoint=null: training a model first (into %s)", out_dir / TRAIN_DIR)
    summary = train_run(tcfg)
    return Path(summary["checkpoint"]), summary


# ---------------------------------------------------------------------------- queries
def _solve_targets(skill, key: str, targets: torch.Tensor, generator) -> torch.Tensor:
    """Oracle states of the (B, m) targets; any unreachable one is an error naming it."""
    sol = skill.solve(targets, generator=generator, warn_ties=False)
    if not bool(sol.ok.all()):
        i = int((~sol.ok).nonzero()[0])
        bad = int((~sol.ok).sum())
        raise PipelineConfigError(
            f"{key}[{i}] = {[round(float(v), 6) for v in targets[i]]}: the oracle of skill "
            f"{skill.name} cannot reach this target (residual {float(sol.residual[i]):.2e}; "
            f"{bad} of {len(targets)} unreachable). Choose targets in the skill's workspace")
    if bool(sol.tie.any()):
        log.warning("%s: %d targets have two optima of nearly equal cost; the oracle picked one",
                    key, int(sol.tie.sum()))
    return sol.q


def random_queries(skill, n: int, seed: int) -> dict:
    """n start/goal pairs of oracle solutions for targets drawn by the skill's sampler.

    Targets the oracle cannot solve, or whose optimum ties with another, are dropped and
    replaced; the first n solutions are the starts, the next n the goals.

    Returns:
        dict with ``start``, ``goal`` (n, D) states and ``start_target``, ``goal_target`` (n, m),
        the same for the same seed.
    """
    gen = torch.Generator().manual_seed(seed)
    xs, qs, have, tried = [], [], 0, 0
    while have < 2 * n:
        if tried > 20 * 2 * n:
            raise PipelineConfigError(
                f"queries.mode=random: the oracle solved only {have} of {tried} targets drawn "
                f"by skill {skill.name}'s sampler; {2 * n} are needed")
        want = max(8, math.ceil(1.3 * (2 * n - have)))
        x = skill.sample(want, gen)
        sol = skill.solve(x, generator=gen, warn_ties=False)
        keep = sol.ok & ~sol.tie
        xs.append(x[keep])
        qs.append(sol.q[keep])
        have += int(keep.sum())
        tried += len(x)
    x, q = torch.cat(xs), torch.cat(qs)
    return {"start": q[:n], "goal": q[n:2 * n], "start_target": x[:n],
            "goal_target": x[n:2 * n]}


def build_queries(skill, spec: QuerySpec) -> dict:
    """Start/goal states (and targets) of the queries.

    Returns:
        dict with ``start``, ``goal`` (B, D) float64 states and, for modes random and targets,
        ``start_target``, ``goal_target`` (B, m).
    """
    if spec.mode == "random":
        return random_queries(skill, spec.n, spec.seed)
    if spec.mode == "targets":
        gen = torch.Generator().manual_seed(spec.seed)
        return {"start": _solve_targets(skill, "queries.start", spec.start, gen),
                "goal": _solve_targets(skill, "queries.goal", spec.goal, gen),
                "start_target": spec.start, "goal_target": spec.goal}
    return {"start": spec.start, "goal": spec.goal}


# ---------------------------------------------------------------------------- files
def _write_atomic(path: Path, write) -> None:
    """Call ``write(fileobj)`` on a temporary file beside ``path`` and rename it into place."""
    with atomic_file(path) as fh:
        write(fh)


def _numpy(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy()


# ---------------------------------------------------------------------------- run
def run(cfg: DictConfig) -> dict:
    """Plan geodesics with a trained model from a composed ``configs/plan.yaml``.

    Args:
        cfg: the composed config; ``paths.output_dir`` must resolve (Hydra's run dir under
            ``python plan.py``; tests set it).

    Returns:
        A summary dict (also written to ``summary.json``): robot, skill, mode, queries (B),
        num_points (T), D, d, K, converged (count), converged_fraction, extrapolated (count),
        length_mean, length_median, length_min, length_max, manifold_error_mean,
        manifold_error_max, iterations_mean, iterations_max, planning_seconds (the geodesic
        call), query_seconds (the oracle), seconds, settings (the GeodesicSettings), duration,
        checkpoint, trained (whether a model was trained first) and train (its summary's main
        numbers, or None), files (paths, summary, figure), log_dir. In a DDP worker (rank > 0)
        of a training run started here, only ``{"rank", "train"}``: rank 0 plans.

    Raises:
        PipelineConfigError: a bad query, planner or time setting; a missing, unreadable or
            mismatched checkpoint; a target the oracle cannot reach.
    """
    started = time.perf_counter()
    # every setting is checked before a model is loaded or trained
    settings = geodesic_settings(cfg)
    duration, time_samples = _duration(cfg)
    out_dir = Path(cfg.paths.output_dir)
    ckpt = cfg.get("checkpoint")
    if ckpt is not None and not isinstance(ckpt, (str, os.PathLike)):
        raise PipelineConfigError(f"checkpoint: expected a path or null, got {ckpt!r}")
    if ckpt is not None and not _checkpoint_file(Path(ckpt)).is_file():
        raise PipelineConfigError(
            f"checkpoint={ckpt}: no checkpoint file there. Give a model.pt written by train.py "
            f"(e.g. outputs/train/<date>/<time>/checkpoints/model.pt), or checkpoint=null to "
            f"train one first")

    # ---------------------------------------------------------------- model and queries
    # a given checkpoint is checked first (its robot and skill come from it) and the queries
    # built before any training, so that a mismatched model or an unreachable target fails fast
    model = train_summary = None
    if ckpt is not None:
        ckpt_path = _checkpoint_file(Path(ckpt))
        skill, model = skill_of_checkpoint(cfg, ckpt_path)
    else:
        skill = resolve_skill(cfg)
    spec = query_spec(cfg, skill)
    shapes, obstacle_mode, obstacle_settings = obstacle_spec(cfg, skill)
    t0 = time.perf_counter()
    queries = build_queries(skill, spec)
    query_seconds = time.perf_counter() - t0
    if model is None:
        ckpt_path, train_summary = _train_first(cfg, out_dir)
        if rank_zero_only.rank != 0:     # a DDP worker of the training run: rank 0 plans
            return {"rank": rank_zero_only.rank, "train": train_summary}
        model = load_checked_model(ckpt_path, skill)
    dtype = model.anchors.dtype
    log.info("model %s: skill %s on robot %s (D=%d, d=%d, K=%d, N=%d)", ckpt_path, skill.name,
             skill.robot.name, model.dim, model.d, model.num_kernels, model.anchors.shape[0])

    # ---------------------------------------------------------------- planning
    start, goal = queries["start"].to(dtype), queries["goal"].to(dtype)
    b = start.shape[0]
    log.info("%d queries (mode=%s, %.2f s); planning with T=%d, init=%s", b, spec.mode,
             query_seconds, settings.num_points, settings.init)
    t0 = time.perf_counter()
    if shapes:
        result = geodesic(model, start, goal, settings=settings, obstacles=Obstacles(
            shapes=shapes, mode=obstacle_mode, task=skill, settings=obstacle_settings))
    else:
        result = geodesic(model, start, goal, settings=settings)
    planning_seconds = time.perf_counter() - t0
    with torch.no_grad():
        t = settings.num_points
        task_path = skill.task(result.path.reshape(b * t, -1).double()).reshape(b, t, -1)

    arrays = {"path": result.path, "initial": result.initial, "start": start, "goal": goal,
              "task_path": task_path, "length": result.length, "converged": result.converged,
              "iterations": result.iterations, "manifold_error": result.manifold_error,
              "support_distance": result.support_distance,
              "extrapolation": result.extrapolation, "at_limit": result.at_limit}
    for key in ("start_target", "goal_target"):
        if key in queries:
            arrays[key] = queries[key]
    if shapes:
        with torch.no_grad():
            task_free = skill.task(result.unconstrained.reshape(b * t, -1).double()).reshape(b, t, -1)
        arrays.update(unconstrained=result.unconstrained, task_unconstrained=task_free,
                      clear=result.clear, min_clearance=result.min_clearance,
                      endpoint_inside=result.endpoint_inside,
                      obstacle_iterations=result.obstacle_iterations)
        if result.obstacle_points is not None:
            arrays.update(obstacle_points=result.obstacle_points,
                          obstacle_mask=result.obstacle_mask)
    if duration is not None:
        traj = time_parameterise(result.path, duration)
        times, states, velocities = traj.sample(time_samples)
        arrays.update(duration=traj.duration, times=times, traj_states=states,
                      traj_velocities=velocities)

    lengths = [float(v) for v in result.length]
    summary = {
        "robot": skill.robot.name, "skill": skill.name, "mode": spec.mode, "queries": b,
        "num_points": settings.num_points, "D": model.dim, "d": model.d,
        "K": model.num_kernels, "converged": int(result.converged.sum()),
        "converged_fraction": float(result.converged.double().mean()),
        "extrapolated": int(result.extrapolation.sum()),
        "at_limit": int(result.at_limit.sum()),
        "length_mean": statistics.fmean(lengths), "length_median": statistics.median(lengths),
        "length_min": min(lengths), "length_max": max(lengths),
        "manifold_error_mean": float(result.manifold_error.mean()),
        "manifold_error_max": float(result.manifold_error.max()),
        "iterations_mean": float(result.iterations.double().mean()),
        "iterations_max": int(result.iterations.max()),
        "planning_seconds": planning_seconds, "query_seconds": query_seconds,
        "seeds": {"queries": spec.seed} if spec.mode != "states" else None,
        "settings": dataclasses.asdict(settings), "duration": duration,
        "time_samples": time_samples if duration is not None else None,
        "checkpoint": str(ckpt_path), "trained": train_summary is not None,
        "train": None if train_summary is None else {
            k: train_summary[k] for k in ("heldout_error", "final_error", "iterations",
                                          "fit_seconds", "seconds", "log_dir")},
        "files": {"paths": str(out_dir / PATHS_NAME), "summary": str(out_dir / SUMMARY_NAME),
                  "figure": None},
        "log_dir": None,
    }

    if shapes:
        summary.update(obstacles=len(shapes), obstacle_mode=obstacle_mode,
                       clear=int(result.clear.sum()),
                       min_clearance=float(result.min_clearance.min()),
                       endpoint_inside=int(result.endpoint_inside.sum()),
                       obstacle_settings=dataclasses.asdict(obstacle_settings))

    # ---------------------------------------------------------------- outputs
    loggers = _instantiate_loggers(cfg.get("logger"))
    summary["log_dir"] = next((lg.log_dir for lg in tblog.tensorboard_loggers(loggers)), None)
    _write_atomic(out_dir / PATHS_NAME,
                  lambda fh: np.savez(fh, **{k: _numpy(v) for k, v in arrays.items()}))
    fig = None
    if cfg.get("figure", True):
        names = list(getattr(skill.robot, "joint_names", []) or [])
        fig = obstacle_figure(
            model, result, task_path, arrays["task_unconstrained"], shapes=shapes,
            max_paths=b, title=(f"{skill.name}: {b} constrained geodesic{'s' if b != 1 else ''} "
                                f"(obstacle_mode={obstacle_mode}); {summary['clear']} clear")
        ) if shapes else geodesic_figure(
            model, result, task_path, task_anchors=skill.task(model.anchors.double()),
            labels=names if len(names) == model.dim else None,
            title=(f"{skill.name}: {b} geodesic{'s' if b != 1 else ''} (mode={spec.mode}, "
                   f"T={settings.num_points}; D={model.dim}, d={model.d}, "
                   f"K={model.num_kernels}); {summary['converged']} converged, "
                   f"{summary['extrapolated']} extrapolated"))
        _write_atomic(out_dir / FIGURE_NAME, lambda fh: fig.savefig(fh, format="png"))
        summary["files"]["figure"] = str(out_dir / FIGURE_NAME)
    summary["seconds"] = time.perf_counter() - started
    metrics = {k: summary[k] for k in ("length_mean", "length_median", "converged_fraction",
                                       "extrapolated", "manifold_error_mean", "planning_seconds")}
    if loggers:
        tblog.log_eval(loggers, metrics)
        if fig is not None:
            tblog.log_figure(loggers, "geodesics", fig)
        tblog.log_text(loggers, "summary", format_summary(summary, markdown=True))
        tblog.log_hyperparams(loggers, tblog.config_params(cfg), metrics)
        tblog.finalize(loggers)
    _write_atomic(out_dir / SUMMARY_NAME,
                  lambda fh: fh.write(json.dumps(json_safe(summary), indent=2).encode()))
    log.info("\n%s", format_summary(summary))
    return summary


def _instantiate_loggers(node) -> list:
    if not node:
        return []
    if not isinstance(node, DictConfig):
        raise PipelineConfigError("logger: expected a mapping of name -> {_target_: ...}")
    return [hydra.utils.instantiate(v) for v in node.values()
            if isinstance(v, DictConfig) and "_target_" in v]


def format_summary(summary: dict, markdown: bool = False) -> str:
    """A short, human-readable summary of :func:`run`'s result."""
    rows = [
        ("skill", f"{summary['skill']} (robot {summary['robot']}, D={summary['D']}, "
                  f"d={summary['d']}, K={summary['K']})"),
        ("queries", f"{summary['queries']} (mode={summary['mode']}), T={summary['num_points']}"),
        ("converged", f"{summary['converged']} of {summary['queries']}  "
                      f"({summary['extrapolated']} flagged as extrapolation, "
                      f"{summary['at_limit']} touch a joint limit)"),
        ("length", f"mean {summary['length_mean']:.4g}, median {summary['length_median']:.4g} "
                   f"(min {summary['length_min']:.4g}, max {summary['length_max']:.4g})"),
        ("manifold error", f"mean {summary['manifold_error_mean']:.2e}, max "
                           f"{summary['manifold_error_max']:.2e}"),
        ("iterations", f"mean {summary['iterations_mean']:.1f}, max {summary['iterations_max']}"),
        ("time", f"planning {summary['planning_seconds']:.3f} s, queries "
                 f"{summary['query_seconds']:.2f} s, total "
                 f"{summary.get('seconds', math.nan):.1f} s"),
        ("checkpoint", summary["checkpoint"] + ("  (trained first)" if summary["trained"] else "")),
        ("paths", summary["files"]["paths"]),
    ]
    if summary["files"].get("figure"):
        rows.append(("figure", summary["files"]["figure"]))
    if summary.get("log_dir"):
        rows.append(("tensorboard", summary["log_dir"]))
    return tblog.summary_text(rows, markdown)


__all__ = ["run", "format_summary", "geodesic_settings", "query_spec", "build_queries",
           "random_queries", "load_checked_model", "skill_of_checkpoint", "QuerySpec", "PATHS_NAME", "SUMMARY_NAME",
           "FIGURE_NAME"]
