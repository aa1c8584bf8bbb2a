"""Checks before working, and a fitted model that is never lost.

Before any data are generated or fitted, :func:`check_train_locations` (and, for ``plan.py``,
:func:`check_run_dir`) checks that the cache directory, the run directory and the checkpoint's
folder can be written — each an existing directory, or creatable inside one, where a probe file
can be created — and that their file systems have room for a rough estimate of what the run
writes. Nothing is created by the checks (the probe file is removed at once). A failure is a
:class:`~.schema.PipelineConfigError` naming the setting in the CLI's spelling.

:func:`save_model` writes the fitted model to ``paths.checkpoint``; when that fails it writes
it to a fallback (the run directory, else the temporary directory) and raises the error saying
where the model is.
"""
from __future__ import annotations

import errno
import os
import shutil
import tempfile
import time
from pathlib import Path

from .faults import NEXT_STEP, os_error_message
from .schema import PipelineConfigError

__all__ = ["check_dir", "check_file", "check_train_locations", "check_run_dir", "save_model",
           "MIN_FREE", "data_bytes", "model_bytes"]

#: bytes a run directory needs at least (logs, figures, the summary)
MIN_FREE = 16 * 2 ** 20


def _existing(path: Path) -> Path:
    """``path`` or its closest existing ancestor."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _fail(setting: str, value, what: str, step: str | None = None) -> None:
    raise PipelineConfigError(f"{setting}={value}: {what}; {step or NEXT_STEP[setting]}")


def check_dir(setting: str, path, need: int = 0) -> None:
    """Check that ``path`` is (or can be created as) a writable directory with ``need`` bytes
    free.

    Args:
        setting: the setting that names it (``data.cache_dir``, ``hydra.run.dir``), for the
            message.
        path: the directory.
        need: a rough estimate of the bytes the run writes there.

    Raises:
        PipelineConfigError: it is a file (or lies under one), it cannot be written, or its file
            system has less than ``need`` bytes free.
    """
    path = Path(path).expanduser()
    base = _existing(path)
    if not base.is_dir():
        full = Path(os.path.abspath(path))
        _fail(setting, path, f"{path} is a file, not a directory" if base == full
              else f"{path} cannot be created: {base} is a file, not a directory")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".torchmanifold-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        what = {errno.EROFS: "is on a read-only file system",
                errno.ENOSPC: "has no space left", errno.EDQUOT: "is over its disk quota",
                }.get(err.errno, f"is not writable ({err.strerror or err})")
        full = Path(os.path.abspath(path))
        _fail(setting, path, f"{base} {what}" if base == full
              else f"{path} cannot be created: {base} {what}")
    free = shutil.disk_usage(base).free
    if free < need:
        _fail(setting, path, f"{free / 2 ** 20:.1f} MiB free on its file system, the run needs "
                             f"about {need / 2 ** 20:.1f} MiB",
              f"free some space, or {NEXT_STEP[setting]}")


def _os_what(err: OSError, setting: str, path: Path) -> str:
    """The 'what is wrong' part of :func:`.faults.os_error_message` for ``path``."""
    message = os_error_message(err, {setting: path})
    if message is None:
        return f"{err.strerror or err}"
    return message.split(": ", 1)[1].rsplit("; ", 1)[0]


def check_file(setting: str, path, need: int = 0) -> None:
    """Check that the file ``path`` can be written: not a directory, its folder as
    :func:`check_dir`.

    Raises:
        PipelineConfigError: naming ``setting``.
    """
    path = Path(path).expanduser()
    if path.is_dir():
        _fail(setting, path, f"{path} is a directory, not a file")
    parent = Path(os.path.abspath(path.parent))
    base = _existing(parent)
    if not base.is_dir():
        _fail(setting, path, f"its folder {parent} is a file, not a directory" if base == parent
              else f"its folder {parent} cannot be created: {base} is a file, not a directory")
    try:
        check_dir(setting, parent, need)
    except PipelineConfigError as exc:     # the message names the file's setting and the file
        text = str(exc).split(": ", 1)[1]
        raise PipelineConfigError(f"{setting}={path}: {text}") from None


def data_bytes(n: int, dim: int, task_dim: int) -> int:
    """A rough upper estimate of the bytes a dataset of n points needs in the cache: the rows
    tried (twice the points, for rejected targets) as float64 columns, the finished chunks and
    the complete file side by side."""
    return 2 * 2 * n * (dim + task_dim + 3) * 8 + 2 ** 20


def model_bytes(n: int, dim: int) -> int:
    """A rough upper estimate of a checkpoint's bytes: the anchors and their per-point
    entries."""
    return 8 * n * dim * 8 + 2 ** 20


def check_train_locations(cfg, skill, num_points: int, writes_cache: bool) -> None:
    """Check the cache dir (where the oracle will write), the run dir and the checkpoint's
    folder before any data are generated or fitted.

    Args:
        cfg: the composed train config.
        skill: the resolved skill (its D and m size the estimates).
        num_points: N, the points to be fitted.
        writes_cache: the oracle will run and write to the cache (not for a demonstration
            skill, nor for data the cache already holds: a read-only cache of them is fine).

    Raises:
        PipelineConfigError: naming ``data.cache_dir``, ``hydra.run.dir`` or
            ``paths.checkpoint``.
    """
    dim = int(skill.dim)
    if writes_cache:
        task_dim = int(getattr(skill, "task_dim", dim) or dim)
        check_dir("data.cache_dir", cfg.data.cache_dir, data_bytes(num_points, dim, task_dim))
    check_run_dir(cfg)
    check_file("paths.checkpoint", cfg.paths.checkpoint, model_bytes(num_points, dim))


def check_run_dir(cfg) -> None:
    """Check the run directory (``paths.output_dir``, set by ``hydra.run.dir``)."""
    check_dir("hydra.run.dir", cfg.paths.output_dir, MIN_FREE)


def _fallbacks(path: Path, output_dir: Path) -> list[Path]:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    own = output_dir / path.name
    temp = Path(tempfile.gettempdir()) / f"torchmanifold-{stamp}-{os.getpid()}-{path.name}"
    return [p for p in (own, temp) if p != path]


def save_model(model, path, output_dir) -> Path:
    """Save the fitted model to ``path``; if that fails, to a fallback (``output_dir``, else
    the temporary directory), then raise saying where it is.

    Args:
        model: a :class:`~torchmanifold.manifold.model.TangentSpaceModel`.
        path: the configured checkpoint (``paths.checkpoint``).
        output_dir: the run directory.

    Returns:
        ``path``, once written.

    Raises:
        PipelineConfigError: ``path`` could not be written (an OSError); the message names the
            fallback the model was saved to (or says that no fallback could be written either).
    """
    path, output_dir = Path(path), Path(output_dir)
    try:
        return model.save(path)
    except OSError as err:
        what = _os_what(err, "paths.checkpoint", path)
    for fallback in _fallbacks(path, output_dir):
        try:
            model.save(fallback)
        except OSError:
            continue
        raise PipelineConfigError(
            f"paths.checkpoint={path}: {what}; the fitted model was saved to {fallback} "
            f"instead: move it where you want it, or {NEXT_STEP['paths.checkpoint']}")
    raise PipelineConfigError(
        f"paths.checkpoint={path}: {what}, and no fallback ({output_dir}, "
        f"{tempfile.gettempdir()}) could be written either: the fitted model is lost; "
        f"{NEXT_STEP['paths.checkpoint']} and run again") from None

