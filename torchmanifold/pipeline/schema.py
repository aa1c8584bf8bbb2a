"""Structured configs of ``train.py`` (and the part ``plan.py`` shares): one dataclass per config
group and block, registered in Hydra's ConfigStore (:mod:`.store`) and validated by OmegaConf.
The planner's blocks and :class:`~.plan_schema.PlanConfig` are in :mod:`.plan_schema`.

``configs/train.yaml`` starts its defaults list with ``schema: train`` (:class:`TrainConfig`) and
``configs/plan.yaml`` overrides it with ``schema: plan`` (:class:`PlanConfig`), so every config Hydra composes
into them — the package's and a user's ``--config-dir`` robot and skill YAMLs alike — is merged
onto these dataclasses: an unknown key or a value of the wrong type fails at composition, naming
the key, before any work (``train.py`` / ``plan.py`` exit with status 2, :mod:`.cli`). Ranges and
choices are checked by :func:`check` (each dataclass's ``__post_init__``), again before any work.

Groups and their schemas: ``robot`` :class:`RobotConfig`, ``skill``
:class:`~torchmanifold.skills.schema.SkillConfig`, ``model`` :class:`ModelConfig`, ``trainer``
:class:`TrainerConfig`, ``logger`` :class:`LoggerConfig`, ``callbacks`` :class:`CallbacksConfig`;
``experiment`` configs are ``# @package _global_`` overrides of the whole config, so their
schema is :class:`TrainConfig` itself. Each is also stored as ``schema/<group>`` in the
ConfigStore (:func:`.store.register`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Dict, List, Optional

from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ..skills.schema import ModelDefaults, SkillConfig, schema_error
from .viewer_schema import ViewerConfig

__all__ = ["PipelineConfigError", "RobotConfig", "ModelConfig", "FitModuleConfig",
           "TrainerConfig", "TensorBoardLoggerConfig", "LoggerConfig", "ObjectiveProgressConfig",
           "CallbacksConfig", "DataConfig", "EvalConfig", "PathsConfig", "TrainConfig", "check"]


class PipelineConfigError(ValueError):
    """A training or planning config that names an impossible combination (a skill of another
    robot, a robot without skills, a bad robot/skill/model setting, a value out of range) or a
    location that cannot be used (a cache, run or checkpoint path that cannot be written)."""


def _positive_int(key: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{key}: expected a positive integer, got {value!r}")


def _positive(key: str, value) -> None:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
            and math.isfinite(value)):
        raise ValueError(f"{key}: expected a positive number, got {value!r}")


def _choice(key: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{key}: expected one of {tuple(choices)}, got {value!r}")


# ---------------------------------------------------------------------------- robot
@dataclass
class RobotConfig:
    """A robot config (``robot/<name>.yaml``): a URDF and the kinematic chain of the state.

    Attributes:
        name: a label (required; checkpoints and skill configs use it).
        urdf: the URDF file (required): an absolute path, a path relative to this config
            file's directory (then to the working directory), or ``package://<python
            package>/<path>`` (a file inside an installed package).
        root: the link every pose is expressed in (required).
        tip: the end-effector link (required).
        joints: the active joints, in state order; null: the movable joints on root -> tip.
        fixed: values (radians or metres) of joints that are neither active nor tied.
        ties: joint -> source joint, or [source, multiplier, offset].
        skill: the robot's default skill (a ``skill/<name>.yaml`` on the search path), used when
            no ``skill=`` is given.
        model_defaults: the model's defaults for this robot (:class:`ModelDefaults`).
        urdf_path: written by the pipeline: the resolved absolute URDF path (checkpoints).
        urdf_sha256: written by the pipeline: the URDF's content hash; a file that no longer
            matches it is an error.
    """

    name: str = MISSING
    urdf: str = MISSING
    root: str = MISSING
    tip: str = MISSING
    joints: Optional[List[str]] = None
    fixed: Optional[Dict[str, float]] = None
    ties: Optional[Dict[str, Any]] = None
    skill: Optional[str] = None
    model_defaults: Optional[ModelDefaults] = None
    urdf_path: Optional[str] = None
    urdf_sha256: Optional[str] = None


# ---------------------------------------------------------------------------- model
@dataclass
class FitModuleConfig:
    """``model.module``: the LightningModule factory that runs the solver's iterations under
    ``trainer.fit`` (``fit_module``: ManifoldFitModule for als, AutogradFitModule for autograd).

    Attributes:
        optimizer: autograd's Θ-step, ``lbfgs`` (full batch, strong Wolfe) or ``adam``.
        gauge_step: closed-form gauge step after each epoch.
        precondition: the Θ-step in preconditioned coordinates.
    """

    _target_: str = "torchmanifold.manifold.lightning.fit_module"
    _partial_: bool = True
    optimizer: str = "lbfgs"
    gauge_step: bool = True
    precondition: bool = True

    def __post_init__(self):
        _choice("model.module.optimizer", self.optimizer, ("lbfgs", "adam"))


@dataclass
class ModelConfig:
    """``model``: the tangent-space model and its fitting (§III); names follow
    :func:`tm.fit_manifold`.

    Attributes:
        d: manifold dimension, a positive integer or ``"auto"`` (cross-validated, §III-D).
        num_kernels: K RBF kernels.
        lam: λ of Eq. 2.
        restarts: restarts, the best is kept.
        init: ``pca`` (first restart from aligned local PCA frames) or ``random``.
        neighbours: initial k of the neighbourhood graph (grown until connected).
        space: neighbours in ``task`` space, ``state`` space, or ``auto``.
        solver: a registered solver (``als``, ``autograd``).
        max_iter: epochs at most.
        tol: convergence tolerance (relative), >= 0.
        batch_size: autograd with adam: edges per minibatch.
        lr: autograd with adam: learning rate.
        module: :class:`FitModuleConfig`.
    """

    KEY: ClassVar[str] = "model"
    d: Any = 2
    num_kernels: int = 10
    lam: float = 1e-3
    restarts: int = 3
    init: str = "pca"
    neighbours: int = 6
    space: str = "auto"
    solver: str = "als"
    max_iter: int = 300
    tol: float = 1e-3
    batch_size: int = 512
    lr: float = 0.02
    module: FitModuleConfig = field(default_factory=FitModuleConfig)

    def __post_init__(self):
        from ..manifold.fit import INITS, SOLVERS

        d = self.d
        if not (d == "auto" or (isinstance(d, int) and not isinstance(d, bool) and d >= 1)):
            raise ValueError(f"model.d: expected a positive integer or 'auto', got {d!r}")
        for key in ("num_kernels", "restarts", "neighbours", "max_iter", "batch_size"):
            _positive_int(f"model.{key}", getattr(self, key))
        _positive("model.lam", self.lam)
        _positive("model.lr", self.lr)
        if not self.tol >= 0:
            raise ValueError(f"model.tol: expected a number >= 0, got {self.tol!r}")
        _choice("model.solver", self.solver, SOLVERS)
        _choice("model.space", self.space, ("auto", "task", "state"))
        _choice("model.init", self.init, INITS)


# ---------------------------------------------------------------------------- trainer
@dataclass
class TrainerConfig:
    """``trainer``: keyword arguments of ``lightning.pytorch.Trainer`` (the ones a config may
    set; each is a parameter of Trainer, a test checks it). See Lightning's documentation for
    their meaning; the pipeline's defaults are in ``configs/trainer/default.yaml``."""

    _target_: str = "lightning.pytorch.Trainer"
    accelerator: str = "cpu"
    devices: Any = 1
    strategy: str = "auto"
    num_nodes: int = 1
    precision: Any = None
    max_epochs: Optional[int] = None
    min_epochs: Optional[int] = None
    max_time: Optional[str] = None
    default_root_dir: Optional[str] = None
    log_every_n_steps: Optional[int] = None
    enable_checkpointing: Optional[bool] = None
    enable_model_summary: Optional[bool] = None
    enable_progress_bar: Optional[bool] = None
    deterministic: Any = None
    benchmark: Optional[bool] = None
    detect_anomaly: bool = False
    gradient_clip_val: Optional[float] = None
    accumulate_grad_batches: int = 1
    num_sanity_val_steps: Optional[int] = None
    inference_mode: bool = True
    barebones: bool = False
    sync_batchnorm: bool = False
    profiler: Optional[str] = None


# ---------------------------------------------------------------------------- logger, callbacks
@dataclass
class TensorBoardLoggerConfig:
    """``logger.tensorboard``: ``lightning.pytorch.loggers.TensorBoardLogger`` (event files in
    ``<save_dir>/<name>/<version>``)."""

    _target_: str = "lightning.pytorch.loggers.TensorBoardLogger"
    save_dir: str = MISSING
    name: Optional[str] = "tensorboard"
    version: Any = ""
    log_graph: bool = False
    default_hp_metric: bool = False
    prefix: str = ""
    sub_dir: Optional[str] = None


@dataclass
class LoggerConfig:
    """``logger``: the experiment loggers by name (``logger=none``: none; the checkpoint and the
    figure are written either way).

    Attributes:
        tensorboard: :class:`TensorBoardLoggerConfig`, or null.
    """

    tensorboard: Optional[TensorBoardLoggerConfig] = None


@dataclass
class ObjectiveProgressConfig:
    """``callbacks.progress``: :class:`torchmanifold.pipeline.callbacks.ObjectiveProgress`.

    Attributes:
        every: print the objective every this many epochs.
    """

    _target_: str = "torchmanifold.pipeline.callbacks.ObjectiveProgress"
    every: int = 20

    def __post_init__(self):
        _positive_int("callbacks.progress.every", self.every)


@dataclass
class CallbacksConfig:
    """``callbacks``: the Lightning callbacks by name (``callbacks=none``: none).

    Attributes:
        progress: :class:`ObjectiveProgressConfig`, or null.
    """

    progress: Optional[ObjectiveProgressConfig] = None


# ---------------------------------------------------------------------------- train blocks
#: where the oracle's chunks run (torchmanifold.skills.generate.ENGINES)
ENGINES = ("local", "ray")
HELDOUT = ("auto", "pool", "edges", "between", "none")


@dataclass
class DataConfig:
    """``data``: the training set.

    Attributes:
        n: training points (oracle solutions); demonstration skills use ``skill.per_demo``.
        seed: seed of the targets (or of the pool subsample) and of the oracle's starts.
        cache_dir: where datasets are cached (``$TORCHMANIFOLD_DATA``, else ``data``).
        progress: show the oracle's progress bar.
        workers: oracle chunks solved at once in worker processes (same data as 1); with
            engine ray, the chunks in flight (1: one per Ray CPU).
        engine: ``local`` (this machine) or ``ray`` (``pip install 'torchmanifold[ray]'``).
        ray_address: engine ray: an existing cluster's address (null: a local Ray).
        refresh: regenerate the dataset, replacing a cached file made with another key.
        reach_check: probe this many targets with the oracle first; < 50 % reachable is an error
            (skills given by config; 0: no probe).
    """

    n: int = 100
    seed: int = 0
    cache_dir: str = "data"
    progress: bool = True
    workers: int = 1
    engine: str = "local"
    ray_address: Optional[str] = None
    refresh: bool = False
    reach_check: int = 16

    def __post_init__(self):
        _positive_int("data.n", self.n)
        _positive_int("data.workers", self.workers)
        _choice("data.engine", self.engine, ENGINES)
        if self.ray_address is not None and (self.engine != "ray" or not self.ray_address):
            raise ValueError(f"data.ray_address: expected null, or a cluster address with "
                             f"data.engine=ray, got {self.ray_address!r} with "
                             f"engine={self.engine!r}")
        if self.reach_check < 0:
            raise ValueError(f"data.reach_check: expected an integer >= 0, got "
                             f"{self.reach_check!r}")

    def engine_kwargs(self) -> dict:
        """The keyword arguments of :meth:`Skill.dataset` saying where the chunks run."""
        return {"workers": self.workers, "engine": self.engine, "ray_address": self.ray_address}


@dataclass
class EvalConfig:
    """``eval``: what is measured after the fit.

    Attributes:
        heldout: the held-out tangent error's set: ``pool`` (the skill's pool points not used
            for training), ``edges`` (a share of the neighbour pairs kept out of training),
            ``between`` (demonstrations resampled halfway between the training points),
            ``auto`` (pool when the skill has one, between for demonstrations, else edges) or
            ``none``.
        heldout_fraction: share of the edges held out (``edges``), in (0, 1).
        figure: write the tangent-field figure (beside the checkpoint and in TensorBoard).
        figure_points: at most this many states get arrows.
    """

    heldout: str = "auto"
    heldout_fraction: float = 0.1
    figure: bool = True
    figure_points: int = 400

    def __post_init__(self):
        _choice("eval.heldout", self.heldout, HELDOUT)
        if not 0 < self.heldout_fraction < 1:
            raise ValueError(f"eval.heldout_fraction: expected a number in (0, 1), got "
                             f"{self.heldout_fraction!r}")
        _positive_int("eval.figure_points", self.figure_points)


@dataclass
class PathsConfig:
    """``paths``: where the run writes.

    Attributes:
        output_dir: the run directory (Hydra's run dir).
        checkpoint: the model file (``<output_dir>/checkpoints/model.pt``).
    """

    output_dir: str = MISSING
    checkpoint: str = MISSING


@dataclass
class TrainConfig:
    """The primary config of ``train.py`` (``configs/train.yaml``).

    Attributes:
        task_name: the run directory's first part (``outputs/<task_name>/...``).
        seed: seed of k-means, of the random restarts and of the held-out edge split.
        robot, skill, model, trainer, logger, callbacks: the config groups (``skill`` null:
            the robot's default skill).
        data, eval, paths: :class:`DataConfig`, :class:`EvalConfig`, :class:`PathsConfig`.
        debug: print a user error's traceback before its message (the CLI exits with status 2
            either way).
        viewer: :class:`ViewerConfig` (the fitted skill's data in the 3-D viewer).
    """

    task_name: str = "train"
    seed: int = 0
    debug: bool = False
    robot: RobotConfig = field(default_factory=RobotConfig)
    skill: Optional[SkillConfig] = None
    model: ModelConfig = field(default_factory=ModelConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    logger: Optional[LoggerConfig] = None
    callbacks: Optional[CallbacksConfig] = None
    data: DataConfig = field(default_factory=DataConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    paths: PathsConfig = field(default_factory=PathsConfig)
    viewer: ViewerConfig = field(default_factory=ViewerConfig)


# ---------------------------------------------------------------------------- checks
def _unknown_keys(node, path: str = "") -> None:
    """Keys of a structured node that its dataclass does not have (Hydra's ``+key=value``
    appends them past the schema)."""
    if isinstance(node, DictConfig):
        cls = OmegaConf.get_type(node)
        known = ({f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls)
                 else None)
        for key in node.keys():
            where = f"{path}.{key}" if path else str(key)
            if where == "hydra":         # Hydra's own node (a compose with the hydra config)
                continue
            if known is not None and key not in known:
                raise PipelineConfigError(
                    f"{where}: unknown key; expected keys of {path or 'the config'}: "
                    f"{', '.join(f.name for f in dataclasses.fields(cls))}")
            child = node._get_node(key)
            if isinstance(child, (DictConfig, ListConfig)) and not child._is_none() and \
                    not child._is_interpolation():
                _unknown_keys(child, where)
    elif isinstance(node, ListConfig):
        for i in range(len(node)):
            child = node._get_node(i)
            if isinstance(child, (DictConfig, ListConfig)) and not child._is_none():
                _unknown_keys(child, f"{path}[{i}]")


def check(cfg: DictConfig) -> None:
    """Check a composed config before any work: keys appended past the schema (``+key=...``)
    and the ranges and choices (each dataclass's ``__post_init__``). Composition has already
    checked the keys of the YAML files and the overrides, and the types.

    Raises:
        PipelineConfigError: naming the key.
    """
    _unknown_keys(cfg)
    try:
        OmegaConf.to_object(cfg)
    except ValueError as exc:
        raise PipelineConfigError(str(exc)) from None
    except OmegaConfBaseException as exc:
        cause = exc.__cause__ if isinstance(exc.__cause__, ValueError) else None
        if cause is not None and not isinstance(cause, OmegaConfBaseException):
            raise PipelineConfigError(str(cause)) from None
        raise PipelineConfigError(schema_error(exc, "")) from None

