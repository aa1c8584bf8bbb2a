"""The command-line entry of ``train.py`` and ``plan.py``: ``hydra.main`` inside one error
boundary.

- A user error exits with status 2 and a message of a few lines on stderr,
  ``<prog>: <setting>=<value>: <what is wrong>; <the next step>``, naming the setting in the
  CLI's spelling: Hydra's composition errors (a YAML syntax error in a config file, with its file
  and line; an unknown group option; an override of an unknown key or with a value of the wrong
  type for the structured configs of :mod:`.schema`), the pipeline's own
  (:class:`PipelineConfigError`: a value out of range, an unusable path found by the checks
  before any work) and those :func:`.faults.user_message` recognises during the work (a damaged
  or mismatched cache file or checkpoint, a missing extra, an unwritable or full location).
- Ctrl-C exits with status 130 and one line saying what was kept (the cached chunks of oracle
  work) and the command that resumes.
- Any other exception is a bug: it keeps Hydra's report with its traceback (exit status 1).

``debug=true`` (or ``HYDRA_FULL_ERROR=1``) prints a user error's traceback before its message;
``HYDRA_FULL_ERROR=1`` also shows Hydra's full traces of composition errors as usual.
"""
from __future__ import annotations

import functools
import gc
import os
import signal
import sys
import traceback
from typing import Callable

from .faults import debug_requested, interrupt_message, user_message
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


#: exit status of a user error, and of Ctrl-C (128 + SIGINT)
USER_ERROR, INTERRUPTED = 2, 130


def _fail(prog: str, message: str, exc: BaseException | None = None) -> None:
    """Print ``<prog>: <message>`` (after ``exc``'s traceback, if given) and exit with status 2."""
    if exc is not None:
        traceback.print_exception(exc, file=sys.stderr)
    print(f"{prog}: {message}", file=sys.stderr)
    sys.exit(USER_ERROR)


def _interrupted(prog: str, cfg=None) -> None:
    """Ctrl-C: one line saying what was kept and how to resume; exit status 130."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # a second Ctrl-C does not cut the line
    print(interrupt_message(prog, cfg), file=sys.stderr)
    sys.exit(INTERRUPTED)


def _composition_error(prog: str, exc: Exception) -> None:
    """Exit 2 for an error before the task ran (Hydra's composition, its run directory)."""
    message = user_message(exc, None, prejob=True) or config_error_message(exc)
    _fail(prog, message, exc if debug_requested() else None)


class _SigintFlag:
    """Records Ctrl-C while the task runs (Lightning turns it into ``SystemExit(1)`` during a
    fit); the default handler's KeyboardInterrupt is raised as before."""

    def __init__(self):
        self.hit = False

    def __enter__(self):
        self.previous = signal.getsignal(signal.SIGINT)
        if self.previous is signal.default_int_handler:
            signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        self.hit = True
        raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self.previous is signal.default_int_handler:
            signal.signal(signal.SIGINT, self.previous)
        return False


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
            flag = _SigintFlag()
            try:
                with flag:
                    return task(cfg)
            except KeyboardInterrupt:
                _interrupted(prog, cfg)
            except SystemExit as exc:
                if flag.hit and exc.code not in (0, None, USER_ERROR, INTERRUPTED):
                    _interrupted(prog, cfg)
                raise
            except PipelineConfigError as exc:   # a config mistake: say what, no traceback
                _fail(prog, str(exc), exc if debug_requested(cfg) else None)
            except Exception as exc:
                message = user_message(exc, cfg)
                if message is None:              # a bug: Hydra reports it with its traceback
                    raise
                _fail(prog, message, exc if debug_requested(cfg) else None)

        main = hydra.main(config_path=config_path, config_name=config_name,
                          version_base="1.3")(job)
        report = hydra_utils.run_and_report

        def run_and_report(func):
            def guarded():
                try:
                    return func()
                except KeyboardInterrupt:
                    if state["started"]:
                        raise
                    _interrupted(prog)
                except Exception as exc:
                    if state["started"] or os.environ.get("HYDRA_FULL_ERROR") == "1":
                        raise
                    _composition_error(prog, exc)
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
            except KeyboardInterrupt:    # before the task (composition) or after it
                _interrupted(prog)
            except Exception as exc:     # composed outside run_and_report (Hydra's run mode)
                if state["started"] or os.environ.get("HYDRA_FULL_ERROR") == "1":
                    raise
                _composition_error(prog, exc)
            finally:
                hydra_utils.run_and_report = report
        return entry
    return decorate
