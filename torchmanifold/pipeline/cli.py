"""The command-line entry of ``train.py`` and ``plan.py``: ``hydra.main`` with config mistakes
reported as one line and exit status 2.

A config mistake is either Hydra's (the composition fails: a YAML syntax error in a config file,
an unknown group option, an override of an unknown key or with a value of the wrong type for the
structured configs of :mod:`.schema`) or the pipeline's (a :class:`PipelineConfigError` raised
by the task before any work). Both print ``<prog>: <what>, naming the key or file`` to stderr and
exit with status 2, like the CLI's other user errors; any other exception keeps Hydra's report
(and exit status 1). ``HYDRA_FULL_ERROR=1`` shows Hydra's full traces as usual.
"""
from __future__ import annotations

import functools
import gc
import os
import sys
from typing import Callable

from .schema import PipelineConfigError
from .store import register

__all__ = ["hydra_cli", "config_error_message"]


def _text(exc: BaseException) -> str:
    lines = []
    for line in str(exc).splitlines():
        line = line.strip()
        if line.startswith("Config search path"):   # Hydra's listing of the search path
            break
        if line and line != "None" and not line.startswith(("reference_type=", "object_type=")):
            lines.append(line)
    return " ".join(lines)


def config_error_message(exc: BaseException) -> str:
    """One message for a composition error: Hydra's text and its causes' (OmegaConf's key and
    what it expected, or the YAML parser's file and line), without the trace."""
    parts = []
    while exc is not None and len(parts) < 4:
        text = _text(exc)
        if text and "$VALUE" not in text and not any(text in p for p in parts):
            parts.append(text)
        exc = exc.__cause__
    return ": ".join(parts) if parts else "invalid configuration"


def _fail(prog: str, message: str) -> None:
    print(f"{prog}: {message}", file=sys.stderr)
    sys.exit(2)


def hydra_cli(config_path: str, config_name: str, prog: str) -> Callable:
    """Decorate a task function ``(cfg) -> value`` as ``hydra.main`` does, with config mistakes
    exiting with status 2 (see the module docstring).

    Args:
        config_path: the primary config directory (absolute).
        config_name: the primary config (``train`` or ``plan``).
        prog: the script's name, the messages' prefix.
    """
    import hydra
    from hydra._internal import utils as hydra_utils

    register()

    def decorate(task: Callable) -> Callable:
        state = {"started": False}

        @functools.wraps(task)       # Hydra names the job (and its .log) after task's file
        def job(cfg):
            state["started"] = True
            try:
                return task(cfg)
            except PipelineConfigError as exc:   # a config mistake: say what, no traceback
                _fail(prog, str(exc))

        main = hydra.main(config_path=config_path, config_name=config_name,
                          version_base="1.3")(job)
        report = hydra_utils.run_and_report

        def run_and_report(func):
            def guarded():
                try:
                    return func()
                except Exception as exc:
                    if state["started"] or os.environ.get("HYDRA_FULL_ERROR") == "1":
                        raise
                    _fail(prog, config_error_message(exc))
            return report(guarded)

        @functools.wraps(task)
        def entry():
            hydra_utils.run_and_report = run_and_report
            try:
                value = main()
                # the process ends after this: its last garbage collection need not walk the
                # objects of torch and the other imports (atexit handlers still run)
                gc.freeze()
                return value
            except Exception as exc:     # composed outside run_and_report (Hydra's run mode)
                if state["started"] or os.environ.get("HYDRA_FULL_ERROR") == "1":
                    raise
                _fail(prog, config_error_message(exc))
            finally:
                hydra_utils.run_and_report = report
        return entry
    return decorate
