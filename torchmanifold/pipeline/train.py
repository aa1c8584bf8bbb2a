"""``run(cfg)``: everything ``python train.py`` does, callable from tests and notebooks.

1. build the robot and the skill from their configs (:func:`.config.resolve`: the robot's
   default skill, or ``skill=``; every key checked and the targets probed for reach before the
   oracle runs) and generate or load its data (the oracle, with a progress bar; cached under
   ``data.cache_dir``), or, for a demonstration skill, its demonstrations resampled by arc
   length and linked by a temporal radius graph as in the LfD experiments;
2. build the connected neighbourhood graph and split off the held-out set (:mod:`.heldout`);
3. instantiate the Trainer (loggers, callbacks) and the LightningModule from the config and call
   :func:`tm.fit_manifold` with them on the training graph: the one fitting path (features, d by
   cross-validation when ``model.d=auto``, Θ0, the registered solver's iterations under
   ``trainer.fit``), so the pipeline fits exactly the Θ that ``tm.fit_manifold`` fits;
4. measure the model's held-out tangent error and save it atomically to ``paths.checkpoint``
   (if that fails, to a fallback in the run directory or the temporary directory, named by the
   error) with a figure of its tangent field beside it.
   The checkpoint's meta holds the robot and skill configs (``robot_config`` with the resolved
   ``urdf_path`` and ``urdf_sha256``, ``skill_config``), so ``plan.py checkpoint=...`` rebuilds
   both.
"""
from __future__ import annotations

import logging
import time
import warnings
from pathlib import Path

import hydra
import torch
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from .._files import atomic_file
from ..manifold.dimension import DimensionChoice
from ..manifold.fit import fit_manifold
from ..manifold.problem import FitHistory, prepare_graph
from . import logging as tblog
from .config import (PipelineConfigError, check_model_sizes, check_reachable, data_cached,
                     resolve)
from .heldout import make_heldout
from .preflight import check_train_locations, save_model
from .schema import check
from .viewer import baseline_of, check_viewer, open_viewer, publish, serve
from .viz.common import png, render
from .viz.tangents import tangent_figure

log = logging.getLogger(__name__)

FIGURE_NAME = "tangent_field.png"


def _instantiate_dict(node, what: str) -> list:
    """Instantiate each ``_target_`` entry of a config dict (loggers, callbacks)."""
    if not node:
        return []
    if not isinstance(node, DictConfig):
        raise PipelineConfigError(f"{what}: expected a mapping of name -> {{_target_: ...}}")
    return [hydra.utils.instantiate(v) for v in node.values()
            if isinstance(v, DictConfig) and "_target_" in v]


def _info(msg: str, *args) -> None:
    if rank_zero_only.rank == 0:
        log.info(msg, *args)


def run(cfg: DictConfig) -> dict:
    """Train a tangent-space model from a composed ``configs/train.yaml``.

    Args:
        cfg: the composed config (see ``configs/``); ``paths.output_dir`` must resolve (it is
            Hydra's run dir under ``python train.py``; tests set it).

    Returns:
        A summary dict: robot, skill, points (N), D, d, K, graph (mode, size, edges),
        train_edges, final_error, heldout_error, heldout (its kind and size), iterations,
        converged, stationarity (the solver's last stationarity measure, or None), tol,
        convergence (the line the console shows), best_restart, objective, fit_seconds (the
        whole fit, the d choice included), dimension_seconds (the d choice, or None), seconds,
        checkpoint, figure, log_dir, dimension (the d-selection table, or None).

    Raises:
        PipelineConfigError: a value out of range, an impossible robot/skill pair or model
            setting, a cache, run or checkpoint location that cannot be written (before any
            data is made); a checkpoint that could not be saved (the model saved to a fallback).
        ValueError: bad sizes (d >= D, more kernels than points, ...), from the library.
    """
    started = time.perf_counter()
    res, mcfg = prepare(cfg)
    skill = res.skill
    _info("skill %s on robot %s (D=%d); output in %s", skill.name,
          _robot_name(res) or "(none: demonstrations)", skill.dim, cfg.paths.output_dir)
    data, states, graph, train_graph, heldout, data_seconds = _data(cfg, res, mcfg)
    loggers = _instantiate_dict(cfg.get("logger"), "logger")
    callbacks = _instantiate_dict(cfg.get("callbacks"), "callbacks")
    trainer = hydra.utils.instantiate(cfg.trainer, logger=loggers or False, callbacks=callbacks)
    params = tblog.config_params(cfg)
    tblog.log_hyperparams(loggers, params)
    model, history = _fit(cfg, res, mcfg, data, states.shape[0], train_graph, trainer, loggers)
    model.meta["graph"].update(edges=int(graph.edges.shape[0]),
                               train_edges=int(train_graph.edges.shape[0]))
    heldout_err = heldout.error(model)
    model.meta["heldout"] = {"kind": heldout.kind, "pairs": heldout.num_pairs,
                             "points": heldout.num_points,
                             "error": heldout_err, "description": heldout.description}
    model.meta["config"] = params
    summary = _summary(res, mcfg, data, states, train_graph, heldout, model, history, cfg)
    summary["data_seconds"] = data_seconds
    viewer = None
    if trainer.is_global_zero:
        _write_outputs(cfg, res, summary, model, history, states, heldout, loggers, params,
                       started)
        viewer = _viewer(cfg, res, data, model, summary)  # after the checkpoint is saved
    summary["seconds"] = time.perf_counter() - started
    serve(viewer, "the training data")
    return summary


#: geodesics between training states the viewer of train.py animates beside the data
VIEWER_QUERIES = 4


def _viewer(cfg: DictConfig, res, data, model, summary: dict):
    """``viewer.record`` / ``viewer.serve``: the fitted skill's training states as a cloud of
    tip positions (coloured by cost) in the 3-D viewer, and the robot moving along a few
    geodesics of the fitted model between training states (seeded); the viewer to serve (else
    None)."""
    v = cfg.get("viewer")
    robot = None if res.kind == "demonstrations" else res.skill.robot
    viewer = open_viewer(v, robot)
    if viewer is None:
        return None
    from ..planning import geodesic

    g = torch.Generator().manual_seed(int(cfg.seed))
    pick = torch.randint(0, data.q.shape[0], (2, VIEWER_QUERIES), generator=g)
    q = data.q.to(model.centres)
    viewer.show_data(data)
    viewer.show_path(geodesic(model, q[pick[0]], q[pick[1]]), baseline=baseline_of(v, False),
                     skill=res.skill)
    return publish(viewer, v, summary, "the training data")


def _robot_name(res) -> str | None:
    return None if res.kind == "demonstrations" else res.skill.robot.name


def prepare(cfg: DictConfig):
    """Check the config (ranges and choices: :func:`.schema.check`), build the robot and the skill,
    check the model's sizes against the data, the locations the run writes to
    (:func:`.preflight.check_train_locations`) and probe the targets' reach (when the oracle
    will run: not for data the cache holds, :func:`.config.data_cached`): everything that can
    fail on a config mistake, before the oracle runs.

    Returns:
        (:class:`.config.Resolved`, the :class:`.schema.ModelConfig`).
    """
    check(cfg)
    mcfg = OmegaConf.to_object(cfg.model)
    res = resolve(cfg, check_reach=False)     # every key checked; the reach probe below
    skill = res.skill
    demos = res.kind == "demonstrations"
    check_viewer(cfg.get("viewer"), not demos, f"skill {skill.name} (demonstrations)")
    num_points = (res.per_demo * skill.num_demonstrations if demos else int(cfg.data.n))
    # sizes first: a bad d or K should not wait for the oracle
    check_model_sizes(num_points, skill.dim, 1 if mcfg.d == "auto" else mcfg.d,
                      mcfg.num_kernels, f"skill {skill.name}",
                      points_key="skill.per_demo" if demos else "data.n")
    # the oracle runs unless the cache holds the data (a read-only cache of them is fine)
    oracle_runs = not demos and (bool(cfg.data.refresh) or not data_cached(
        skill, num_points, int(cfg.data.seed), cfg.data.cache_dir))
    # where the run writes, before the oracle runs or a model is fitted
    check_train_locations(cfg, skill, num_points, writes_cache=oracle_runs)
    if oracle_runs and res.skill_config.get("type", "config") == "config":
        count = int(cfg.data.reach_check)
        if count > 0:                    # the probe guards the oracle's run
            check_reachable(skill, count, int(cfg.data.seed))
    return res, mcfg


def _data(cfg: DictConfig, res, mcfg):
    """The dataset, its neighbourhood graph, the training graph and the held-out set."""
    skill = res.skill
    t0 = time.perf_counter()
    if res.kind == "demonstrations":   # the LfD experiments' set-up: temporal radius graph
        data = skill.dataset(per_demo=res.per_demo)
        states, graph = prepare_graph(data, radius=res.radius * skill.extent)
    else:
        d = cfg.data
        data = skill.dataset(n=int(d.n), seed=int(d.seed), cache_dir=d.cache_dir,
                             progress=bool(d.progress), refresh=bool(d.refresh),
                             workers=int(d.workers), engine=d.engine, ray_address=d.ray_address)
        states, graph = prepare_graph(data, neighbours=mcfg.neighbours, space=mcfg.space)
    data_seconds = time.perf_counter() - t0
    train_graph, heldout = make_heldout(cfg.eval.heldout, skill, data, states, graph,
                                        fraction=float(cfg.eval.heldout_fraction),
                                        seed=int(cfg.seed), neighbours=mcfg.neighbours,
                                        space=mcfg.space, cache_dir=cfg.data.cache_dir,
                                        progress=bool(cfg.data.progress))
    _info("data: %d points (%.1f s); graph: %s size %s, %d edges (%d for training); held out: %s",
          states.shape[0], data_seconds, graph.mode, graph.size, graph.edges.shape[0],
          train_graph.edges.shape[0], heldout.description)
    return data, states, graph, train_graph, heldout, data_seconds


def _fit(cfg: DictConfig, res, mcfg, data, n: int, train_graph, trainer, loggers):
    """:func:`tm.fit_manifold` with the config's Trainer and LightningModule: (model, history)."""
    if cfg.trainer.max_epochs is not None and int(cfg.trainer.max_epochs) != mcfg.max_iter:
        warnings.warn("trainer.max_epochs differs from model.max_iter; the trainer's limit wins",
                      stacklevel=3)
    _info("fitting: %s solver, d=%s, K=%d, %d restarts, at most %d epochs", mcfg.solver, mcfg.d,
          mcfg.num_kernels, mcfg.restarts, mcfg.max_iter)
    skill = res.skill
    meta = {"robot": _robot_name(res), "skill": skill.name,
            "robot_config": res.robot_config, "skill_config": res.skill_config,
            "data": {"n": n, "seed": int(cfg.data.seed),
                     **{k: v for k, v in data.meta.items() if isinstance(v, (int, float, str))}}}
    model = fit_manifold(data, d=mcfg.d, num_kernels=mcfg.num_kernels, seed=int(cfg.seed),
                         lam=mcfg.lam, restarts=mcfg.restarts, solver=mcfg.solver,
                         neighbours=mcfg.neighbours, space=mcfg.space, max_iter=mcfg.max_iter,
                         tol=mcfg.tol, init=mcfg.init, batch_size=mcfg.batch_size, lr=mcfg.lr,
                         graph=train_graph, trainer=trainer,
                         module=hydra.utils.instantiate(cfg.model.module), meta=meta)
    history = FitHistory(**model.meta["fit"])
    convergence = convergence_text(history, mcfg.tol, mcfg.solver)
    if history.converged:
        _info("fit: %s", convergence)
    elif rank_zero_only.rank == 0:
        log.warning("fit: %s", convergence)
    if model.meta.get("dimension") is not None:
        choice = DimensionChoice.from_dict(model.meta["dimension"])
        _info("dimension by cross-validation:\n%s", choice.table())
        tblog.log_dimension_choice(loggers, choice)
    return model, history


def _summary(res, mcfg, data, states, train_graph, heldout, model, history, cfg) -> dict:
    """The summary dict of :func:`run` (before the outputs are written)."""
    skill = res.skill
    n, dim = states.shape
    names = getattr(getattr(skill, "robot", None), "joint_names", None)
    return {
        "robot": _robot_name(res), "skill": skill.name, "points": n, "D": dim, "d": model.d,
        "K": mcfg.num_kernels, "graph": dict(model.meta["graph"]),
        "train_edges": int(train_graph.edges.shape[0]),
        "final_error": history.error, "heldout_error": model.meta["heldout"]["error"],
        "heldout": {"kind": heldout.kind, "pairs": heldout.num_pairs,
                    "points": heldout.num_points, "description": heldout.description},
        "iterations": history.iterations, "converged": history.converged,
        "stationarity": history.stationarity, "tol": mcfg.tol,
        "convergence": convergence_text(history, mcfg.tol, mcfg.solver),
        "best_restart": history.best,
        "objective": history.objective[history.best][-1] if history.objective else float("nan"),
        "fit_seconds": history.seconds, "data_seconds": None,
        "checkpoint": str(cfg.paths.checkpoint), "figure": None, "log_dir": None,
        "dimension": model.meta.get("dimension"),
        "dimension_seconds": (model.meta.get("dimension") or {}).get("seconds"),
        # states at a joint limit: where the set of optima has a boundary (None: no robot)
        "at_limit": data.meta.get("at_limit"),
        "at_limit_joints": dict(data.meta.get("at_limit_joints") or {}),
        # a piecewise field (manifold.pieces): the states of each face fitted apart
        "pieces": [_named_piece(p, names) for p in model.meta.get("pieces", [])],
    }


def _write_outputs(cfg, res, summary, model, history, states, heldout, loggers, params,
                   started):
    """Rank 0: the checkpoint, the figure, the TensorBoard scalars/text and the console summary."""
    ckpt_path = Path(cfg.paths.checkpoint)
    summary["log_dir"] = next((lg.log_dir for lg in tblog.tensorboard_loggers(loggers)), None)
    save_model(model, ckpt_path, cfg.paths.output_dir)    # a fallback if the path fails
    metrics = {"final_error": history.error, "heldout_error": summary["heldout_error"]}
    scalars = dict(metrics)
    tblog.log_convergence(loggers, history.converged, history.stationarity,
                          summary["convergence"], step=history.iterations)
    if summary["at_limit"] is not None:
        scalars["states_at_limit"] = float(summary["at_limit"])
    tblog.log_eval(loggers, scalars, step=history.iterations)
    if cfg.eval.figure:
        skill_name, n, dim = summary["skill"], summary["points"], summary["D"]
        context = heldout.states if heldout.kind == "pool" else None
        names = list(getattr(getattr(res.skill, "robot", None), "joint_names", []) or [])
        fig = tangent_figure(model, states, context=context,
                             max_points=int(cfg.eval.figure_points),
                             labels=names if len(names) == dim else None,
                             title=f"{skill_name}: learnt tangent field (N={n}, D={dim}, "
                                   f"d={model.d}, K={summary['K']})")
        fig_path = ckpt_path.with_name(FIGURE_NAME)
        pixels = render(fig)          # drawn once: the PNG file and the TensorBoard image
        with atomic_file(fig_path) as fh:
            png(pixels, fh)
        summary["figure"] = str(fig_path)
        tblog.log_image(loggers, "tangent_field", pixels)
    summary["seconds"] = time.perf_counter() - started
    tblog.log_text(loggers, "summary", format_summary(summary, markdown=True))
    tblog.log_hyperparams(loggers, params, metrics)
    tblog.finalize(loggers)
    log.info("\n%s", format_summary(summary))


def convergence_text(history: FitHistory, tol: float, solver: str) -> str:
    """One line saying whether the fit converged, by which test, and the measure's last value.

    Args:
        history: the fit's history (``stationarity`` None for solvers without that measure).
        tol: the tolerance it ran with; solver: its name.
    """
    if history.stationarity is None:
        test = f"{solver}'s rule: relative objective decrease of an iteration <= tol {tol:.1e}"
        if history.converged:
            return f"converged after {history.iterations} epochs ({test})"
        return (f"NOT converged: stopped at max_iter = {history.iterations} epochs before "
                f"{test}")
    value = f"stationarity {history.stationarity:.3e}"
    if history.converged:
        return (f"converged after {history.iterations} epochs: {value} <= tol {tol:.1e} "
                f"(the relative decrease a Gauss–Newton step still predicts)")
    return (f"NOT converged: stopped at max_iter = {history.iterations} epochs with {value} "
            f"> tol {tol:.1e} (the relative decrease a Gauss–Newton step still predicts; "
            f"raise model.max_iter)")


def _named_piece(piece: dict, names) -> dict:
    """A piece of ``model.meta["pieces"]`` for the summary, its joints ``q<i>`` named."""
    joints = {(names[int(j[1:])] if names and j[1:].isdigit() else j): v
              for j, v in piece.get("joints", {}).items()}
    return {"piece": piece["piece"], "states": piece["states"], "joints": joints}


def format_summary(summary: dict, markdown: bool = False) -> str:
    """A short, human-readable summary of :func:`run`'s result."""
    g = summary["graph"]
    held = summary["heldout"]
    rows = [
        ("skill", f"{summary['skill']} (robot {summary['robot']})" if summary["robot"] else
                  f"{summary['skill']} (demonstrations)"),
        ("points", f"{summary['points']}  (D={summary['D']}, d={summary['d']}, K={summary['K']})"),
        ("graph", f"{g['mode']} {g['size']}, {g['edges']} edges ({summary['train_edges']} "
                  f"for training)"),
        ("fit", f"{summary['iterations']} epochs, converged={summary['converged']}, best restart "
                f"{summary['best_restart']}, objective {summary['objective']:.4e}"),
        ("convergence", summary.get("convergence") or ""),
        ("final error", f"{summary['final_error']:.3e}  (training pairs off the tangent spaces)"),
        ("held-out error", f"{summary['heldout_error']:.3e}  ({held['description']})"),
    ]
    if summary.get("at_limit") is not None:
        joints = ", ".join(f"{j}: {c}" for j, c in summary.get("at_limit_joints", {}).items())
        faces = [p for p in summary.get("pieces", []) if p["piece"] != "interior"]
        note = (f"; a piece of the field for each of {len(faces)} face(s): " + ", ".join(
            "/".join(f"{j} at {'upper' if v > 0 else 'lower'}" for j, v in p["joints"].items())
            + f" ({p['states']} states)" for p in faces)) if faces else \
            "; the learnt field is one-sided there"
        rows.append(("joint limits", f"{summary['at_limit']} of {summary['points']} states at a "
                                     f"limit" + (f" ({joints}{note})" if joints else "")))
    rows += [
        ("time", f"{summary.get('seconds', float('nan')):.1f} s  (data "
                 f"{summary['data_seconds']:.1f} s, fit {summary['fit_seconds']:.1f} s"
                 + (f", of which the d choice {summary['dimension_seconds']:.2f} s"
                    if summary.get("dimension_seconds") is not None else "") + ")"),
        ("checkpoint", summary["checkpoint"]),
    ]
    if summary.get("figure"):
        rows.append(("figure", summary["figure"]))
    if summary.get("log_dir"):
        rows.append(("tensorboard", summary["log_dir"]))
    return tblog.summary_text(rows, markdown)


__all__ = ["run", "prepare", "format_summary", "convergence_text", "FIGURE_NAME"]
