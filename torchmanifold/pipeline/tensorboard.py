"""TensorBoard files of a pipeline step that runs no Trainer (``plan.py``), without Lightning.

``plan.py`` writes scalars, a figure, text and the run's hyperparameters, as ``train.py`` does
through Lightning's ``TensorBoardLogger``; importing Lightning only for that would cost plan.py
more than its planning. :class:`TensorBoardWriter` writes the same event files in the same
directory (``save_dir/name/version``) with ``torch.utils.tensorboard`` directly, and offers the
part of the logger interface that :mod:`.logging` calls (``log_dir``, ``experiment``,
``log_metrics``, ``log_hyperparams``, ``finalize``). :func:`instantiate_loggers` builds the
``logger`` config group of such a step: a ``TensorBoardLogger`` entry becomes a writer with the
same arguments, any other entry is instantiated as Hydra would (and may import Lightning).
"""
from __future__ import annotations

import os
from typing import Any, Mapping

from omegaconf import DictConfig, OmegaConf

__all__ = ["TensorBoardWriter", "instantiate_loggers", "TENSORBOARD_TARGETS"]

#: the ``_target_`` spellings of Lightning's TensorBoard logger a writer stands in for
TENSORBOARD_TARGETS = ("lightning.pytorch.loggers.TensorBoardLogger",
                       "lightning.pytorch.loggers.tensorboard.TensorBoardLogger",
                       "lightning.fabric.loggers.TensorBoardLogger",
                       "pytorch_lightning.loggers.TensorBoardLogger")

HPARAMS_FILE = "hparams.yaml"


def _flatten(params: Mapping, prefix: str = "") -> dict:
    """Nested mappings as one dict with ``a/b/c`` keys (Lightning's ``_flatten_dict``)."""
    out = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(_flatten(value, name + "/"))
        else:
            out[name] = value
    return out


def _sanitize(value: Any):
    """A TensorBoard hparam value: bool, int, float and str kept, numpy scalars as Python
    numbers, anything else as its ``str``."""
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:
        value = value.item()
    return value if type(value) in (bool, int, float, str) else str(value)


class TensorBoardWriter:
    """The TensorBoard logger of a step without a Trainer (see the module docstring).

    Args:
        save_dir: the folder the logs go under.
        name: the experiment's sub-folder (``""``: none).
        version: the run's sub-folder: a string is used as given (``""``: none), an int
            ``n`` is ``version_n``; None: the next free ``version_<n>``.
        default_hp_metric: with no metrics given to :meth:`log_hyperparams`, log
            ``hp_metric = -1`` (as Lightning's logger does).
        **ignored: the logger's other arguments (``log_graph``, ...), which a step without
            a model graph has no use for.
    """

    def __init__(self, save_dir: str | os.PathLike, name: str | None = "lightning_logs",
                 version: int | str | None = None, default_hp_metric: bool = True,
                 **ignored) -> None:
        self.save_dir = os.fspath(save_dir)
        self.name = name or ""
        self._version = version
        self.default_hp_metric = default_hp_metric
        self.hparams: dict = {}
        self._writer = None

    @property
    def version(self) -> int | str:
        if self._version is None:
            root = os.path.join(self.save_dir, self.name)
            taken = [int(d[8:]) for d in (os.listdir(root) if os.path.isdir(root) else [])
                     if d.startswith("version_") and d[8:].isdigit()]
            self._version = max(taken, default=-1) + 1
        return self._version

    @property
    def log_dir(self) -> str:
        """``save_dir/name/version`` (``version_<n>`` for an int version)."""
        version = self.version if isinstance(self.version, str) else f"version_{self.version}"
        return os.path.expanduser(os.path.expandvars(
            os.path.join(self.save_dir, self.name, version)))

    @property
    def experiment(self):
        """The ``torch.utils.tensorboard.SummaryWriter`` of :attr:`log_dir` (made on first use)."""
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            os.makedirs(self.log_dir, exist_ok=True)
            self._writer = SummaryWriter(log_dir=self.log_dir)
        return self._writer

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        """Each metric as a scalar at ``step``."""
        for key, value in metrics.items():
            self.experiment.add_scalar(key, float(value), step)

    def log_hyperparams(self, params: Mapping, metrics: Mapping[str, float] | None = None
                        ) -> None:
        """The (nested) params in the HPARAMS tab, related to ``metrics`` (also logged as
        scalars at step 0); kept for ``hparams.yaml``, written by :meth:`finalize`."""
        if isinstance(params, DictConfig):
            params = OmegaConf.to_container(params, resolve=True)
        self.hparams.update(params)
        if metrics is None and self.default_hp_metric:
            metrics = {"hp_metric": -1}
        if not metrics:
            return
        from torch.utils.tensorboard.summary import hparams

        self.log_metrics(metrics, 0)
        flat = {k: _sanitize(v) for k, v in _flatten(params).items()}
        writer = self.experiment._get_file_writer()
        for summary in hparams(flat, dict(metrics)):
            writer.add_summary(summary, None)

    def finalize(self, status: str = "success") -> None:
        """Flush and close the event file; on success write ``hparams.yaml`` beside it."""
        if self._writer is None:
            return
        self._writer.flush()
        self._writer.close()
        path = os.path.join(self.log_dir, HPARAMS_FILE)
        if status == "success" and not os.path.isfile(path):
            OmegaConf.save(OmegaConf.create(self.hparams), path)


def instantiate_loggers(node) -> list:
    """The loggers of a ``logger`` config group for a step without a Trainer: each
    :data:`TENSORBOARD_TARGETS` entry as a :class:`TensorBoardWriter` with its arguments, every
    other ``_target_`` entry instantiated by Hydra."""
    if not node:
        return []
    loggers = []
    for value in node.values():
        if not (isinstance(value, DictConfig) and "_target_" in value):
            continue
        if value._target_ in TENSORBOARD_TARGETS:
            kwargs = OmegaConf.to_container(value, resolve=True)
            kwargs.pop("_target_")
            loggers.append(TensorBoardWriter(**kwargs))
        else:
            import hydra

            loggers.append(hydra.utils.instantiate(value))
    return loggers
