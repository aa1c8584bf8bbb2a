"""User errors of ``train.py`` and ``plan.py`` as short messages in the CLI's spelling.

The error boundary of :mod:`.cli` asks :func:`user_message` whether an exception is the user's
(a config value, a path, a damaged file, a missing extra) or a bug. A user error becomes one
message ``<setting>=<value>: <what is wrong>; <the next step>``, naming the setting as it is
written on the command line (``data.cache_dir=...``, ``data.refresh=true``, ``hydra.run.dir=...``);
any other exception is a bug and keeps its traceback.

Exceptions are recognised by class, looked up in the modules that define them only when those
modules are loaded (an exception of a class can only exist once its module has been imported),
so this module imports nothing heavy.
"""
from __future__ import annotations

import errno
import os
import re
import shlex
import sys
from pathlib import Path

__all__ = ["user_message", "path_settings", "os_error_message", "cache_message", "run_guarded",
           "unreadable_reason", "unwritable_directory",
           "yaml_message", "resume_command", "interrupt_message", "debug_requested",
           "NEXT_STEP"]

#: what to do about a path setting that cannot be used
NEXT_STEP = {
    "data.cache_dir": "give a writable directory with data.cache_dir=DIR",
    "hydra.run.dir": "give a writable directory with hydra.run.dir=DIR",
    "paths.checkpoint": "give a writable file with paths.checkpoint=FILE",
    "checkpoint": "give a model.pt written by train.py with checkpoint=FILE",
}
#: errors of the machine or the file system rather than of a path's value: user errors even
#: when the file is not one of the configured paths
ENVIRONMENT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS}
#: errors of a path's value: user errors when the file is one of the configured paths
PATH_ERRNOS = ENVIRONMENT_ERRNOS | {errno.EACCES, errno.EPERM, errno.ENOTDIR, errno.EEXIST,
                                    errno.EISDIR, errno.ENOENT}


def _loaded(module: str, name: str):
    """The class ``module.name`` if the module is loaded, else None."""
    mod = sys.modules.get(module)
    return getattr(mod, name, None) if mod is not None else None


def _isinstance(exc: BaseException, module: str, name: str) -> bool:
    cls = _loaded(module, name)
    return cls is not None and isinstance(exc, cls)


def _chain(exc: BaseException):
    """``exc`` and the exceptions it was raised from or during, outermost first."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        yield exc
        exc = exc.__cause__ or exc.__context__


def debug_requested(cfg=None) -> bool:
    """Whether the user asked for tracebacks: ``debug=true`` (in ``cfg`` or on the command line,
    for errors before the config is composed) or ``HYDRA_FULL_ERROR=1``."""
    if os.environ.get("HYDRA_FULL_ERROR") == "1":
        return True
    if cfg is not None:
        try:
            return bool(cfg.get("debug", False))
        except Exception:                # noqa: BLE001 - an unresolvable config: not debug
            return False
    return any(a.lstrip("+").lower() in ("debug=true", "debug=1", "debug=yes")
               for a in sys.argv[1:])


# ---------------------------------------------------------------------------- paths
def _argv_value(key: str) -> str | None:
    for arg in sys.argv[1:]:
        k, sep, v = arg.lstrip("+").partition("=")
        if sep and k == key:
            return v
    return None


def path_settings(cfg=None) -> dict[str, Path]:
    """The configured paths by the setting that names them: ``data.cache_dir``,
    ``hydra.run.dir`` (the run directory, ``paths.output_dir``), ``paths.checkpoint`` and
    ``checkpoint`` (plan.py's model); from ``cfg``, or from the command line when there is none
    (or a value does not resolve)."""
    keys = {"data.cache_dir": "data.cache_dir", "hydra.run.dir": "paths.output_dir",
            "paths.checkpoint": "paths.checkpoint", "checkpoint": "checkpoint"}
    out = {}
    for setting, key in keys.items():
        value = None
        if cfg is not None:
            try:
                from omegaconf import OmegaConf

                value = OmegaConf.select(cfg, key, default=None)
            except Exception:            # noqa: BLE001 - unresolvable (no Hydra run): argv
                value = None
        if value is None:
            value = _argv_value(setting)
        if value is not None:
            out[setting] = Path(str(value)).expanduser()
    return out


def _common(a: Path, b: Path) -> int:
    pa, pb = Path(os.path.abspath(a)).parts, Path(os.path.abspath(b)).parts
    n = 0
    for x, y in zip(pa, pb):
        if x != y:
            break
        n += 1
    return n if (n == len(pa) or n == len(pb)) else 0


def _setting_of(filename: Path, settings: dict[str, Path]) -> str | None:
    """The setting whose path is, holds or lies under ``filename`` (the closest one)."""
    best, score = None, 0
    for setting, path in settings.items():
        s = _common(filename, path)
        if s > score:
            best, score = setting, s
    return best


def _file_blocking(path: Path) -> Path:
    """The first part of ``path`` that exists and is not a directory (or ``path``)."""
    p = Path(os.path.abspath(path))
    for part in [*reversed(p.parents), p]:
        if part.exists() and not part.is_dir():
            return part
    return p


def _what(err: OSError, filename: Path | None, writing: bool = True) -> str:
    """What is wrong, in words, for an OSError on ``filename`` (``writing``: a location the run
    writes to, so a missing part of it could not be created)."""
    f = str(filename) if filename is not None else "a file"
    code = err.errno
    if code == errno.ENOENT and writing:
        return f"{f} cannot be created ({err.strerror})"
    if code == errno.ENOTDIR or (code == errno.EEXIST and filename is not None
                                 and filename.exists() and not filename.is_dir()):
        return f"{_file_blocking(filename) if filename else f} is a file, not a directory"
    return {errno.EISDIR: f"{f} is a directory, not a file",
            errno.EACCES: f"permission denied on {f}", errno.EPERM: f"permission denied on {f}",
            errno.EROFS: f"{f} is on a read-only file system",
            errno.ENOSPC: f"no space left on the device writing {f}",
            errno.EDQUOT: f"disk quota exceeded writing {f}",
            errno.EFBIG: f"{f} exceeds the file-size limit (ulimit -f)",
            errno.ENOENT: f"{f} does not exist"}.get(code, f"{f}: {err.strerror or err}")


def _written_file(exc: BaseException) -> Path | None:
    """The file :func:`torchmanifold._files.atomic_file` was writing when ``exc`` was raised
    (an OSError of a flush names no file)."""
    tb = exc.__traceback__
    found = None
    while tb is not None:
        code = tb.tb_frame.f_code
        if code.co_name == "atomic_file" and code.co_filename.endswith("_files.py"):
            found = tb.tb_frame.f_locals.get("path", found)
        tb = tb.tb_next
    return Path(found) if found is not None else None


def os_error_message(err: OSError, settings: dict[str, Path], prejob: bool = False
                     ) -> str | None:
    """The message of an OSError on one of the configured paths (or of the machine: a full disk,
    a file-size limit, a read-only file system), or None (not the user's: a bug).

    Args:
        err: the error.
        settings: :func:`path_settings`.
        prejob: raised by Hydra before the task ran (it creates the run directory then).
    """
    if err.errno not in PATH_ERRNOS:
        return None
    name = err.filename or _written_file(err)
    filename = Path(str(name)) if name is not None else None
    setting = _setting_of(filename, settings) if filename is not None else None
    if setting is None and prejob and filename is not None and filename.suffix != ".yaml":
        setting, settings = "hydra.run.dir", {**settings, "hydra.run.dir": filename}
    what = _what(err, filename, writing=setting != "checkpoint")
    if setting is None:
        if err.errno not in ENVIRONMENT_ERRNOS:
            return None
        return f"{what}; free some space or lift the limit, then run the same command again"
    step = NEXT_STEP.get(setting, f"give a writable directory with {setting} DIR")
    if err.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        step = f"free some space (or lift the limit), or {step}"
    return f"{setting}={settings[setting]}: {what}; {step}"


# ---------------------------------------------------------------------------- damaged files
def unreadable_reason(err: BaseException | None) -> str:
    """Why torch could not read a file, in a few words (never torch's ``weights_only``
    advice)."""
    if err is None:
        return "it cannot be read"
    text = str(err)
    if "Unsupported global" in text:
        return "it holds objects other than tensors and plain containers"
    if "zip archive" in text or "central directory" in text or "EOF" in text:
        return "it is truncated or damaged"
    if (isinstance(err, KeyError) or "invalid load key" in text or "eights only" in text
            or "weights_only" in text):
        return "it is not a torch file (damaged, or another format)"
    first = (text.strip().splitlines() or [""])[0]
    return f"it cannot be read ({type(err).__name__}: {first[:80]})"


_CACHE_FILE = re.compile(r"^cache file (.+?) (?:cannot be read|is not a torchmanifold dataset|"
                         r"holds data made with)")


def cache_message(exc: BaseException, settings: dict[str, Path]) -> str:
    """A damaged or mismatched cache file (:class:`~torchmanifold.skills.cache.CacheError`),
    in the CLI's spelling: which file, what is wrong, ``data.refresh=true``."""
    path = getattr(exc, "path", None)
    if path is None:
        m = _CACHE_FILE.match(str(exc))
        path = Path(m.group(1)) if m else None
    where = settings.get("data.cache_dir", path.parent if path is not None else Path("data"))
    parts = getattr(exc, "parts", None)
    if parts is not None:
        key_parts = _loaded("torchmanifold.skills.cache", "KEY_PARTS") or {}
        what = "; ".join(f"{p} ({key_parts.get(p, p)})" for p in parts)
        return (f"data.cache_dir={where}: the cache file {path} holds data made with a "
                f"different {what}; rerun with data.refresh=true to regenerate it in place, or "
                f"keep both with another data.cache_dir= (or skill.name=)")
    why = unreadable_reason(exc.__cause__)
    if path is not None and path.parent.suffix == ".parts":     # one finished chunk
        return (f"data.cache_dir={where}: the chunk file {path} is unusable: {why}; delete it "
                f"(that chunk is solved again), or rerun with data.refresh=true to regenerate "
                f"the whole dataset")
    return (f"data.cache_dir={where}: the cache file {path} is unusable: {why}; rerun with "
            f"data.refresh=true to regenerate it (or delete {path})")


def yaml_message(exc: BaseException) -> str:
    """A YAML syntax error in a config file: the file, the line and the parser's problem."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    where = (f"{mark.name}, line {mark.line + 1}, column {mark.column + 1}" if mark is not None
             else "a config file")
    return f"YAML syntax error in {where}: {problem}; fix the file and run again"


# ---------------------------------------------------------------------------- the mapping
def user_message(exc: BaseException, cfg=None, prejob: bool = False) -> str | None:
    """The message for a user error, or None for a bug (it keeps its traceback).

    User errors: a :class:`~.schema.PipelineConfigError`; a damaged or mismatched cache file; a
    damaged checkpoint; a missing extra; a YAML syntax error; an OSError on a configured path
    (read-only, a file where a directory belongs, missing) or of the machine (a full disk, a
    file-size limit) — found anywhere in the exception's chain.

    Args:
        exc: the exception.
        cfg: the composed config (None before composition: the command line's paths are used).
        prejob: raised before the task ran (Hydra's composition or its run directory).
    """
    settings = path_settings(cfg)
    for err in _chain(exc):
        if _isinstance(err, "torchmanifold.pipeline.schema", "PipelineConfigError"):
            return str(err)
        if _isinstance(err, "torchmanifold.skills.cache", "CacheError"):
            return cache_message(err, settings)
        if _isinstance(err, "torchmanifold.manifold.model", "CheckpointError"):
            where = settings.get("checkpoint") or settings.get("paths.checkpoint")
            why = (f"the file cannot be read: {unreadable_reason(err.__context__)}"
                   if "cannot read" in str(err) else str(err))
            return (f"checkpoint={where}: {why}; retrain it with train.py, or give another "
                    f"checkpoint=FILE")
        if _isinstance(err, "torchmanifold._extras", "MissingExtraError"):
            return str(err)
        if _isinstance(err, "yaml", "YAMLError"):
            return yaml_message(err)
        if isinstance(err, OSError):
            message = os_error_message(err, settings, prejob)
            if message is not None:
                return message
    return None


# ---------------------------------------------------------------------------- Ctrl-C
def resume_command() -> str:
    """The command line that runs this command again (and so resumes its data)."""
    return "python " + shlex.join(sys.argv)


def _skill_name(cfg) -> str | None:
    try:
        node = cfg.get("skill")
        if node is not None and node.get("name"):
            return str(node.name)
        robot = cfg.get("robot")
        return str(robot.skill) if robot is not None and robot.get("skill") else None
    except Exception:                    # noqa: BLE001 - a partial config: no name
        return None


def kept_data(cfg) -> str:
    """What an interrupted run kept in the cache: its finished chunks (their count and points),
    or the complete dataset file, for the configured skill and seed."""
    settings = path_settings(cfg)
    cache, name = settings.get("data.cache_dir"), _skill_name(cfg) if cfg is not None else None
    if cache is None or name is None or not cache.is_dir():
        return "no data were cached"
    parts = sorted(cache.glob(f"{name}_*_seed*.parts/chunk_*.pt"))
    if parts:
        solved = _solved(parts)
        try:
            n = int(cfg.data.n)
        except Exception:                # noqa: BLE001
            n = None
        if solved is not None and n:
            total = -(-n * len(parts) // solved) if solved else None
            of = f" of about {max(total, len(parts))}" if total else ""
            return (f"{len(parts)}{of} chunks of oracle work cached in {parts[0].parent} "
                    f"({min(solved, n)} of the {n} points)")
        return f"{len(parts)} chunks of oracle work cached in {parts[0].parent}"
    files = sorted(cache.glob(f"{name}_*_seed*.pt"))
    if files:
        return f"the dataset is cached in {files[0]}"
    return "no data were cached"


def _solved(parts: list[Path]) -> int | None:
    """The solved rows of the chunk files (None: one cannot be read)."""
    try:
        import torch

        return sum(int(torch.load(p, weights_only=True)["rows"]["ok"].sum()) for p in parts)
    except Exception:                    # noqa: BLE001 - a damaged part: count files only
        return None


def interrupt_message(prog: str, cfg=None) -> str:
    """One line for Ctrl-C: what was kept and the command that resumes."""
    kept = kept_data(cfg) if cfg is not None else "nothing was written"
    return f"{prog}: interrupted; {kept}; resume with: {resume_command()}"


# ---------------------------------------------------------------------------- other entry points
def unwritable_directory(path: Path) -> OSError | None:
    """The error that writing into the directory ``path`` would raise, found without writing
    or creating anything: a part of it that is a file (ENOTDIR), or its nearest existing
    directory on a read-only file system (EROFS) or not writable (EACCES); None when it can be
    created and written."""
    p = Path(os.path.abspath(path))
    existing = Path(p.anchor)
    for part in [*reversed(p.parents), p]:
        if not part.exists():
            break
        if not part.is_dir():
            return NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(path))
        existing = part
    if os.access(existing, os.W_OK | os.X_OK):
        return None
    code = errno.EROFS if os.statvfs(existing).f_flag & os.ST_RDONLY else errno.EACCES
    return OSError(code, os.strerror(code), str(path))


def run_guarded(prog: str, run, paths: dict | None = None) -> None:
    """Run an entry point's work (an experiment's ``main``) behind the CLI's error boundary.

    A user error exits with status 2 and one line ``prog: message`` (an OSError on one of
    ``paths`` names that option, e.g. ``--out=/x: ... ; give a writable directory with --out
    DIR``; a damaged cache file, a missing extra, a full disk as for ``train.py``), Ctrl-C exits
    130 with one line, and a bug keeps its traceback (everything does with
    ``HYDRA_FULL_ERROR=1``).

    Args:
        prog: the command's name in the messages.
        run: the work, called without arguments.
        paths: {option: value} of the command's directory options (None values skipped);
            each is checked before the work (:func:`unwritable_directory`), so a directory
            that cannot be written is reported at once, not after the work.
    """
    settings = {k: Path(v) for k, v in (paths or {}).items() if v is not None}
    for path in settings.values():                 # before the work, not after it
        err = unwritable_directory(path)
        if err is not None:
            print(f"{prog}: {os_error_message(err, settings)}", file=sys.stderr)
            sys.exit(2)
    try:
        run()
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:                         # noqa: BLE001 - re-raised unless a user's
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        message = None
        for err in _chain(exc):
            if isinstance(err, OSError):
                message = os_error_message(err, settings)
                break
        message = message or user_message(exc)
        if message is None:
            raise
        print(f"{prog}: {message}", file=sys.stderr)
        sys.exit(2)
