"""``run(cfg)``: everything ``python plan.py`` does, callable from tests and notebooks.

1. check the config (:func:`.schema.check`: ranges and choices; the keys and types were checked
   when it was composed); with a ``checkpoint``, load it and rebuild its robot and skill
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
   atomically), and log the figure and the numbers to TensorBoard;
6. ``viewer.record``: write a recording of the plan in the 3-D viewer; ``viewer.serve``: serve
   it at a printed URL until Ctrl-C (both need the ``viz`` extra; off by default).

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

import dataclasses
import json
import logging
import math
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from .._files import atomic_file, json_safe
from ..planning import GeodesicSettings, Obstacles, geodesic, time_parameterise
from ..skills.schema import prune
from . import logging as tblog
from .checkpoint import checkpoint_file, load_checked_model, skill_of_checkpoint
from .config import resolve_skill
from .queries import QuerySpec, build_queries, matrix, query_spec, random_queries
from .plan_schema import PlanConfig
from .preflight import check_run_dir
from .viewer import baseline_of, check_viewer, open_viewer, publish, serve
from .schema import PipelineConfigError, TrainConfig, check
from .tensorboard import instantiate_loggers
from .viz.common import png, render

log = logging.getLogger(__name__)

PATHS_NAME = "paths.npz"
SUMMARY_NAME = "summary.json"
FIGURE_NAME = "paths.png"
TRAIN_DIR = "train"
#: keys of plan.yaml that the training run (checkpoint=null) does not take
PLAN_KEYS = tuple(sorted({f.name for f in dataclasses.fields(PlanConfig)}
                         - {f.name for f in dataclasses.fields(TrainConfig)}))


# ---------------------------------------------------------------------------- settings
def _overrides(node) -> dict:
    return prune(OmegaConf.to_container(node, resolve=True)) if node is not None else {}


def geodesic_settings(cfg: DictConfig) -> GeodesicSettings:
    """``num_points`` and the non-null ``geodesic.*`` entries as :class:`GeodesicSettings`.

    Raises:
        PipelineConfigError: a value the settings reject.
    """
    try:
        return GeodesicSettings(num_points=int(cfg.num_points), **_overrides(cfg.get("geodesic")))
    except (TypeError, ValueError) as exc:
        raise PipelineConfigError(f"geodesic.{exc}") from None


def obstacle_spec(cfg: DictConfig, skill):
    """``cfg.obstacles`` (spheres and boxes in the skill's task space), ``obstacle_mode`` and
    ``obstacle.*`` (ObstacleSettings fields) as (shapes or None, mode, settings).

    Raises:
        PipelineConfigError: a centre or half extents of the wrong task dimension, a setting the
            solver rejects.
    """
    from ..planning.obstacles import Box, ObstacleSettings, Sphere

    if not cfg.get("obstacles"):
        return None, None, None
    m = skill.task_dim
    what = f"a point of skill {skill.name}'s m={m} task space"
    shapes = []
    for i, o in enumerate(cfg.obstacles):
        key = f"obstacles[{i}]"
        center = matrix(f"{key}.center", o.center, m, what)[0]
        try:
            if o.type == "sphere":
                shapes.append(Sphere(center, float(o.radius)))
            else:
                shapes.append(Box(center, matrix(f"{key}.half_extents", o.half_extents, m,
                                                 "half extents")[0]))
        except ValueError as exc:
            raise PipelineConfigError(f"{key}.{exc}") from None
    try:
        settings = ObstacleSettings(**_overrides(cfg.get("obstacle")))
    except (TypeError, ValueError) as exc:
        raise PipelineConfigError(f"obstacle.{exc}") from None
    return shapes, cfg.obstacle_mode, settings


# ---------------------------------------------------------------------------- model
def _train_config(cfg: DictConfig, out_dir: Path) -> DictConfig:
    """The training config inside a plan config (its :data:`PLAN_KEYS` left out), writing into
    ``out_dir/train``."""
    node = OmegaConf.to_container(cfg, resolve=False)
    for key in PLAN_KEYS:
        node.pop(key, None)
    node["paths"] = {"output_dir": str(out_dir / TRAIN_DIR),
                     "checkpoint": str(out_dir / TRAIN_DIR / "checkpoints" / "model.pt")}
    return OmegaConf.merge(OmegaConf.structured(TrainConfig), node)


def _train_first(cfg: DictConfig, out_dir: Path) -> tuple[Path, dict]:
    """Train a model with the plan config's training settings into ``out_dir/train``."""
    from .train import run as train_run

    log.info("checkpoint=null: training a model first (into %s)", out_dir / TRAIN_DIR)
    summary = train_run(_train_config(cfg, out_dir))
    return Path(summary["checkpoint"]), summary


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
        PipelineConfigError: a bad query, planner or time setting; a run directory that cannot
            be written; a missing, unreadable or mismatched checkpoint; a target the oracle
            cannot reach.
    """
    started = time.perf_counter()
    check(cfg)                               # every setting before a model is loaded or trained
    settings = geodesic_settings(cfg)
    out_dir = Path(cfg.paths.output_dir)
    check_run_dir(cfg)                       # where the paths are written, before any work
    check_viewer(cfg.get("viewer"), True, "the plan")    # the viz extra, before any work
    prepared = _prepare(cfg, out_dir)
    if "rank" in prepared:                   # a DDP worker of the training run: rank 0 plans
        return prepared
    skill, model, spec, queries = (prepared[k] for k in ("skill", "model", "spec", "queries"))
    log.info("model %s: skill %s on robot %s (D=%d, d=%d, K=%d, N=%d)", prepared["checkpoint"],
             skill.name, skill.robot.name, model.dim, model.d, model.num_kernels,
             model.anchors.shape[0])
    result, arrays, planning_seconds = _plan(cfg, skill, model, settings, queries,
                                             prepared["obstacles"])
    summary = _summary(cfg, prepared, result, settings, planning_seconds, out_dir)
    viewer = _viewer(cfg, prepared, result, summary)
    _write_outputs(cfg, prepared, result, arrays, summary, settings, out_dir, started)
    serve(viewer, "the plan")
    return summary


def _prepare(cfg: DictConfig, out_dir: Path) -> dict:
    """The skill, the model (loaded, or trained first) and the queries; a given checkpoint is
    checked first (its robot and skill come from it) and the queries built before any training,
    so that a mismatched model or an unreachable target fails fast."""
    ckpt = cfg.checkpoint
    if ckpt is not None and not checkpoint_file(Path(ckpt)).is_file():
        raise PipelineConfigError(
            f"checkpoint={ckpt}: no checkpoint file there. Give a model.pt written by train.py "
            f"(e.g. outputs/train/<date>/<time>/checkpoints/model.pt), or checkpoint=null to "
            f"train one first")
    model = train_summary = ckpt_path = None
    if ckpt is not None:
        ckpt_path = checkpoint_file(Path(ckpt))
        skill, model = skill_of_checkpoint(cfg, ckpt_path)
    else:
        skill = resolve_skill(cfg)
    spec = query_spec(cfg, skill)
    obstacles = obstacle_spec(cfg, skill)
    t0 = time.perf_counter()
    queries = build_queries(skill, spec)
    query_seconds = time.perf_counter() - t0
    if model is None:
        from lightning.pytorch.utilities import rank_zero_only   # training runs under Lightning

        ckpt_path, train_summary = _train_first(cfg, out_dir)
        if rank_zero_only.rank != 0:
            return {"rank": rank_zero_only.rank, "train": train_summary}
        model = load_checked_model(ckpt_path, skill)
    return {"skill": skill, "model": model, "spec": spec, "queries": queries,
            "obstacles": obstacles, "checkpoint": ckpt_path, "train": train_summary,
            "query_seconds": query_seconds}


def _plan(cfg: DictConfig, skill, model, settings, queries: dict, obstacles):
    """One batched :func:`tm.geodesic` call and the arrays of ``paths.npz``."""
    shapes, obstacle_mode, obstacle_settings = obstacles
    dtype = model.anchors.dtype
    start, goal = queries["start"].to(dtype), queries["goal"].to(dtype)
    b, t = start.shape[0], settings.num_points
    log.info("%d queries; planning with T=%d, init=%s", b, t, settings.init)
    t0 = time.perf_counter()
    if shapes:
        result = geodesic(model, start, goal, settings=settings, obstacles=Obstacles(
            shapes=shapes, mode=obstacle_mode, task=skill, settings=obstacle_settings))
    else:
        result = geodesic(model, start, goal, settings=settings)
    planning_seconds = time.perf_counter() - t0

    def task_of(path):
        with torch.no_grad():
            return skill.task(path.reshape(b * t, -1).double()).reshape(b, t, -1)

    arrays = {"path": result.path, "initial": result.initial, "start": start, "goal": goal,
              "task_path": task_of(result.path), "length": result.length,
              "converged": result.converged, "iterations": result.iterations,
              "manifold_error": result.manifold_error,
              "support_distance": result.support_distance,
              "extrapolation": result.extrapolation, "at_limit": result.at_limit}
    arrays.update({k: queries[k] for k in ("start_target", "goal_target") if k in queries})
    if shapes:
        arrays.update(unconstrained=result.unconstrained,
                      task_unconstrained=task_of(result.unconstrained), clear=result.clear,
                      min_clearance=result.min_clearance,
                      endpoint_inside=result.endpoint_inside,
                      obstacle_iterations=result.obstacle_iterations)
        if result.obstacle_points is not None:
            arrays.update(obstacle_points=result.obstacle_points,
                          obstacle_mask=result.obstacle_mask)
    if cfg.duration is not None:
        traj = time_parameterise(result.path, float(cfg.duration))
        times, states, velocities = traj.sample(int(cfg.time_samples))
        arrays.update(duration=traj.duration, times=times, traj_states=states,
                      traj_velocities=velocities)
    return result, arrays, planning_seconds


def _summary(cfg: DictConfig, prepared: dict, result, settings, planning_seconds: float,
             out_dir: Path) -> dict:
    """The summary dict of :func:`run` (before the outputs are written)."""
    skill, model, spec, train = (prepared[k] for k in ("skill", "model", "spec", "train"))
    lengths = [float(v) for v in result.length]
    duration = None if cfg.duration is None else float(cfg.duration)
    summary = {
        "robot": skill.robot.name, "skill": skill.name, "mode": spec.mode,
        "queries": len(lengths), "num_points": settings.num_points, "D": model.dim,
        "d": model.d, "K": model.num_kernels, "converged": int(result.converged.sum()),
        "converged_fraction": float(result.converged.double().mean()),
        "extrapolated": int(result.extrapolation.sum()),
        "at_limit": int(result.at_limit.sum()),
        "length_mean": statistics.fmean(lengths), "length_median": statistics.median(lengths),
        "length_min": min(lengths), "length_max": max(lengths),
        "manifold_error_mean": float(result.manifold_error.mean()),
        "manifold_error_max": float(result.manifold_error.max()),
        "iterations_mean": float(result.iterations.double().mean()),
        "iterations_max": int(result.iterations.max()),
        "planning_seconds": planning_seconds, "query_seconds": prepared["query_seconds"],
        "seeds": {"queries": spec.seed} if spec.mode != "states" else None,
        "settings": dataclasses.asdict(settings), "duration": duration,
        "time_samples": int(cfg.time_samples) if duration is not None else None,
        "checkpoint": str(prepared["checkpoint"]), "trained": train is not None,
        "train": None if train is None else {
            k: train[k] for k in ("heldout_error", "final_error", "iterations",
                                  "fit_seconds", "seconds", "log_dir")},
        "files": {"paths": str(out_dir / PATHS_NAME), "summary": str(out_dir / SUMMARY_NAME),
                  "figure": None},
        "log_dir": None,
    }
    shapes, obstacle_mode, obstacle_settings = prepared["obstacles"]
    if shapes:
        summary.update(obstacles=len(shapes), obstacle_mode=obstacle_mode,
                       clear=int(result.clear.sum()),
                       min_clearance=float(result.min_clearance.min()),
                       endpoint_inside=int(result.endpoint_inside.sum()),
                       obstacle_settings=dataclasses.asdict(obstacle_settings))
    return summary


def _viewer(cfg: DictConfig, prepared: dict, result, summary: dict):
    """``viewer.record``: write the recording (its path into ``summary["files"]``);
    ``viewer.serve``: the viewer to serve once the outputs are written (else None)."""
    v = cfg.get("viewer")
    skill, model = prepared["skill"], prepared["model"]
    viewer = open_viewer(v, skill.robot)
    if viewer is None:
        return None
    shapes, obstacle_mode, obstacle_settings = prepared["obstacles"]
    viewer.show_data(model.anchors)
    viewer.show_path(result, baseline=baseline_of(v, bool(shapes)), skill=skill)
    if shapes:
        viewer.show_obstacles(Obstacles(shapes=shapes, mode=obstacle_mode, task=skill,
                                        settings=obstacle_settings))
    return publish(viewer, v, summary, "the plan")


def _figure(prepared: dict, result, arrays: dict, summary: dict, settings):
    from .viz.geodesics import geodesic_figure     # matplotlib only when a figure is drawn
    from .viz.obstacles import obstacle_figure

    skill, model, spec = prepared["skill"], prepared["model"], prepared["spec"]
    shapes, obstacle_mode, _ = prepared["obstacles"]
    b = summary["queries"]
    plural = "s" if b != 1 else ""
    if shapes:
        return obstacle_figure(
            model, result, arrays["task_path"], arrays["task_unconstrained"], shapes=shapes,
            max_paths=b, title=(f"{skill.name}: {b} constrained geodesic{plural} "
                                f"(obstacle_mode={obstacle_mode}); {summary['clear']} clear"))
    names = list(getattr(skill.robot, "joint_names", []) or [])
    return geodesic_figure(
        model, result, arrays["task_path"], task_anchors=skill.task(model.anchors.double()),
        labels=names if len(names) == model.dim else None,
        title=(f"{skill.name}: {b} geodesic{plural} (mode={spec.mode}, T={settings.num_points}; "
               f"D={model.dim}, d={model.d}, K={model.num_kernels}); {summary['converged']} "
               f"converged, {summary['extrapolated']} extrapolated"))


def _write_outputs(cfg, prepared, result, arrays, summary, settings, out_dir, started) -> None:
    """paths.npz, paths.png, summary.json (each atomically) and the TensorBoard logs."""
    loggers = instantiate_loggers(cfg.get("logger"))   # no Trainer here: no Lightning
    summary["log_dir"] = next((lg.log_dir for lg in tblog.tensorboard_loggers(loggers)), None)
    _write_atomic(out_dir / PATHS_NAME,
                  lambda fh: np.savez(fh, **{k: _numpy(v) for k, v in arrays.items()}))
    pixels = None
    if cfg.figure:       # drawn once: the PNG file and the TensorBoard image
        pixels = render(_figure(prepared, result, arrays, summary, settings))
        _write_atomic(out_dir / FIGURE_NAME, lambda fh: png(pixels, fh))
        summary["files"]["figure"] = str(out_dir / FIGURE_NAME)
    summary["seconds"] = time.perf_counter() - started
    metrics = {k: summary[k] for k in ("length_mean", "length_median", "converged_fraction",
                                       "extrapolated", "manifold_error_mean", "planning_seconds")}
    if loggers:
        tblog.log_eval(loggers, metrics)
        if pixels is not None:
            tblog.log_image(loggers, "geodesics", pixels)
        tblog.log_text(loggers, "summary", format_summary(summary, markdown=True))
        tblog.log_hyperparams(loggers, tblog.config_params(cfg), metrics)
        tblog.finalize(loggers)
    _write_atomic(out_dir / SUMMARY_NAME,
                  lambda fh: fh.write(json.dumps(json_safe(summary), indent=2).encode()))
    log.info("\n%s", format_summary(summary))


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
    if summary["files"].get("recording"):
        rows.append(("recording", summary["files"]["recording"]))
    if summary.get("log_dir"):
        rows.append(("tensorboard", summary["log_dir"]))
    return tblog.summary_text(rows, markdown)


__all__ = ["run", "format_summary", "geodesic_settings", "obstacle_spec", "query_spec",
           "build_queries", "random_queries", "load_checked_model", "skill_of_checkpoint",
           "QuerySpec", "PATHS_NAME", "SUMMARY_NAME", "FIGURE_NAME", "PLAN_KEYS"]
