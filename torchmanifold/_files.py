"""Files written whole or not at all: a temporary file beside the target, renamed into place."""
from __future__ import annotations

import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


def _umask() -> int:
    """The process's file-creation mask.

    Linux reports it in /proc; elsewhere reading it means setting it (set straight back), which
    another thread creating a file in that instant could see.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_file(path, mode: str = "wb"):
    """Open a temporary file in ``path``'s folder (created) for writing; when the block ends
    without error it replaces ``path``, otherwise it is removed — no half-written file is left.

    The file gets the mode an ordinary ``open(path, "w")`` would give it, ``0o666 & ~umask``
    (mkstemp creates it 0600, private even where the user's umask shares their files).

    Yields:
        the open file object.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def json_safe(value):
    """Plain JSON values, recursively: NaN/Inf -> None (strict JSON), tensors and numpy arrays ->
    lists, numpy scalars -> numbers."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (int, float, str, bool)):
        return json_safe(value.tolist())       # torch.Tensor, np.ndarray, np.generic
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
