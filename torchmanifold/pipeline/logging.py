"""TensorBoard extras of the training pipeline, on top of what the fitting module logs itself
(``train/objective_restart{r}``, ``train/objective_best``, ``train/error`` per epoch):

- ``dimension/heldout_error``, ``dimension/train_error`` per d (step = d) and the table as text,
  when d was chosen by cross-validation;
- ``eval/heldout_error``, ``eval/final_error``;
- ``fit/converged`` (1 or 0), ``fit/stationarity`` (the solver's last stationarity measure, when
  it has one) and the convergence line as text (``fit/convergence``);
- the run's config as hyperparameters (HPARAMS tab, with the final errors as its metrics);
- the tangent-field figure and a summary as text.

Every function takes Lightning loggers (or :class:`.tensorboard.TensorBoardWriter`, the
TensorBoard logger of a step without a Trainer) and writes to the TensorBoard ones only, so a run
with ``logger=none`` or another logger needs no special case.

:func:`quiet_lightning` keeps Lightning's set-up chatter (accelerator banners, "💡 Tip" lines,
DDP banners, "`Trainer.fit` stopped") off the console, so a run shows the library's own lines.
It imports nothing heavy and may be called before Lightning is imported.
"""
from __future__ import annotations

import logging
import re
import sys
from typing import TYPE_CHECKING

from omegaconf import DictConfig, OmegaConf

if TYPE_CHECKING:
    from lightning.pytorch.loggers import Logger, TensorBoardLogger

#: the loggers Lightning's banners and tips are recorded on (rank_zero_info and module loggers)
LIGHTNING_CHATTER_LOGGERS = ("lightning.pytorch.utilities.rank_zero",
                             "lightning.fabric.utilities.rank_zero",
                             "lightning.pytorch.accelerators.cuda",
                             "lightning.fabric.utilities.distributed")

_CHATTER = re.compile(
    r"\s*(?:💡 Tip:"                                     # litlogger / litmodels advertisements
    r"|(?:GPU|TPU|HPU|IPU|MPS) available:"               # accelerator banners
    r"|`Trainer\.fit` stopped:"                          # max_epochs reached
    r"|LOCAL_RANK: \d+ - CUDA_VISIBLE_DEVICES"           # device banner per rank
    r"|Initializing distributed: GLOBAL_RANK"            # DDP set-up banners
    r"|-+\s*distributed_backend=)")


class LightningChatterFilter(logging.Filter):
    """Drops Lightning's banner and tip records; every other record (its warnings, a user's
    ``rank_zero_info``) passes."""

    def filter(self, record: logging.LogRecord) -> bool:
        return _CHATTER.match(record.getMessage()) is None


def quiet_lightning() -> None:
    """Keep Lightning's banners and tips off the console (idempotent).

    Importing :mod:`torchmanifold.pipeline` calls it, so the pipeline's runs (``train.py``,
    ``plan.py``, ``pipeline.train.run``) are quiet; elsewhere call it before building a
    ``Trainer``. It adds a :class:`LightningChatterFilter` to each of
    :data:`LIGHTNING_CHATTER_LOGGERS` and does not import Lightning.
    """
    for name in LIGHTNING_CHATTER_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, LightningChatterFilter) for f in logger.filters):
            logger.addFilter(LightningChatterFilter())


def tensorboard_loggers(loggers: list[Logger]) -> list[TensorBoardLogger]:
    """The TensorBoard loggers among ``loggers``: Lightning's and :mod:`.tensorboard`'s writers
    (Lightning is not imported for this: a Lightning logger exists only once it is)."""
    from .tensorboard import TensorBoardWriter

    kinds = [TensorBoardWriter]
    if "lightning.pytorch.loggers" in sys.modules:
        kinds.append(sys.modules["lightning.pytorch.loggers"].TensorBoardLogger)
    return [lg for lg in loggers if isinstance(lg, tuple(kinds))]


def _writers(loggers):
    # ``experiment`` is a no-op stand-in on non-zero ranks
    return [lg.experiment for lg in tensorboard_loggers(loggers)]


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A Markdown table (TensorBoard renders text summaries as Markdown)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def summary_text(rows: list[tuple[str, str]], markdown: bool = False) -> str:
    """(name, value) rows as aligned plain text, or as a Markdown table (TensorBoard text)."""
    if markdown:
        return markdown_table(["", ""], [[k, v] for k, v in rows])
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def log_dimension_choice(loggers, choice) -> None:
    """The d-selection table (:class:`DimensionChoice`) as scalars per d and as text."""
    rows = [[d, f"{e:.3e}", f"{t:.3e}", "chosen" if d == choice.d else ""]
            for d, e, t in zip(choice.dims, choice.errors, choice.train_errors)]
    text = markdown_table(["d", "held-out error", "train error", ""], rows)
    for w in _writers(loggers):
        for d, e, t in zip(choice.dims, choice.errors, choice.train_errors):
            w.add_scalar("dimension/heldout_error", e, global_step=d)
            w.add_scalar("dimension/train_error", t, global_step=d)
        w.add_scalar("dimension/chosen_d", choice.d, global_step=0)
        w.add_text("dimension/table", text, global_step=0)


def log_eval(loggers, metrics: dict[str, float], step: int = 0) -> None:
    """Scalars under ``eval/`` (held-out error, final error...)."""
    for lg in tensorboard_loggers(loggers):
        lg.log_metrics({f"eval/{k}": v for k, v in metrics.items()}, step=step)


def log_convergence(loggers, converged: bool, stationarity: float | None, text: str,
                    step: int = 0) -> None:
    """Whether the fit converged (``fit/converged``), the stationarity measure's last value
    (``fit/stationarity``, when the solver has one) and the console's line as text."""
    for lg in tensorboard_loggers(loggers):
        values = {"fit/converged": float(bool(converged))}
        if stationarity is not None:
            values["fit/stationarity"] = float(stationarity)
        lg.log_metrics(values, step=step)
    for w in _writers(loggers):
        w.add_text("fit/convergence", text, global_step=step)


def config_params(cfg: DictConfig) -> dict:
    """The run's config as a plain nested dict (resolved; the Hydra node left out)."""
    params = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
    params.pop("hydra", None)
    return params


def log_hyperparams(loggers, params: dict, metrics: dict[str, float] | None = None) -> None:
    """Record the config; with ``metrics`` also the HPARAMS-tab entry relating them."""
    tensorboard = tensorboard_loggers(loggers)
    for lg in loggers:
        if metrics is not None and any(lg is tb for tb in tensorboard):
            lg.log_hyperparams(params, metrics={f"hp/{k}": v for k, v in metrics.items()})
        else:
            lg.log_hyperparams(params)


def log_image(loggers, tag: str, pixels, step: int = 0) -> None:
    """A drawn figure (:func:`.viz.common.render`'s (H, W, 4) uint8 RGBA pixels) as an RGB
    image, the pixels ``add_figure`` would draw."""
    for w in _writers(loggers):
        w.add_image(tag, pixels[..., :3], global_step=step, dataformats="HWC")


def log_text(loggers, tag: str, text: str, step: int = 0) -> None:
    for w in _writers(loggers):
        w.add_text(tag, text, global_step=step)


def finalize(loggers, status: str = "success") -> None:
    """Flush and close the loggers (again: what the pipeline writes after ``trainer.fit``)."""
    for lg in loggers:
        lg.finalize(status)
