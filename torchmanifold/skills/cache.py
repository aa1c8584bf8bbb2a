"""The dataset cache: content-keyed files that refuse to return another skill's data.

A dataset is a *stream* of fixed-size chunks of oracle work (:mod:`.generate`): chunk c's
targets and starts depend only on (seed, c), so ``dataset(n)`` is the first n solved targets of
one stream, a larger n extends the same file, and an interrupted run resumes from its finished
chunks. One file per stream, named readably::

    <cache dir>/<skill name>_<kind>_seed<seed>.pt          e.g. arm3_weighted_random_seed0.pt

and, while a generation runs, its finished chunks in ``<same stem>.parts/chunk_00003.pt``.

Every file records its **key**: everything that changes the data (:func:`key_diff` lists the
parts) — the skill's name, version and class settings, the robot's fingerprint (URDF hash, root,
tip, joints, ties, fixed values, limits), the task map, the cost and the target sampler (or
pool) *fingerprinted by evaluation*, the oracle's settings, its initial starts, the seed, the
chunk size and :data:`DATA_FORMAT`. Python callables cannot be compared, so they are compared by
what they compute: the cost and the task at :data:`PROBES` fixed states spread over the joint
limits, the sampler's targets for a fixed generator, each hashed after rounding to 1e-10 of the
largest magnitude (so a change of summation order does not matter, any real change does).

Why readable names rather than digest names: a user who edits their cost and runs again should be
*told* that their old data no longer fits, not get a second file beside the first and a cache
that grows silently. A file whose key differs raises :class:`CacheMismatchError`, naming the parts
that differ and the ways out (``refresh=True`` to regenerate in place, delete the file, give the
skill another ``name``, or pass another ``cache_dir``).

Lookup order: the user cache dir (``cache_dir``, else ``$TORCHMANIFOLD_DATA``, else ``./data``),
then the shipped files (``data/shipped/`` of the repository or ``$TORCHMANIFOLD_SHIPPED``, read
only; a shipped file whose key differs is simply not used), else the oracle generates into the
user cache dir.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import torch

from .._files import atomic_file

#: bump when the stream layout or the chunk seeding changes
DATA_FORMAT = 2
#: number of probe states and targets the callables are fingerprinted at
PROBES = 16
PROBE_SEED = 20261217
#: the key's parts, in the order a mismatch lists them, with what each covers
KEY_PARTS = {
    "format": "the data-format version of torchmanifold",
    "skill": "the skill's name, version and settings",
    "kind": "the kind of dataset",
    "robot": "the robot (URDF content, root, tip, joints, ties, fixed values, limits)",
    "task": "the task map f(q)",
    "cost": "the cost J(q)",
    "targets": "the target sampler (or pool)",
    "oracle": "the oracle's settings",
    "initial": "the oracle's initial starts",
    "seed": "the seed",
    "chunk": "the chunk size",
}


class CacheError(ValueError):
    """A cache file that cannot be used (unreadable, or not a dataset of this format)."""


class CacheMismatchError(CacheError):
    """A cache file holds data made with a different key (another cost, robot, sampler, ...).

    Attributes:
        path: the file.
        parts: names of the key parts that differ (see :data:`KEY_PARTS`).
    """

    def __init__(self, path: Path, parts: list[str], detail: str = ""):
        self.path, self.parts = Path(path), list(parts)
        what = "; ".join(f"{p} ({KEY_PARTS.get(p, p)})" for p in self.parts)
        super().__init__(
            f"cache file {path} holds data made with a different {', '.join(self.parts)}: "
            f"{what}{detail}. It is not returned and not overwritten. To regenerate it in place "
            f"pass refresh=True (or delete the file), or keep both by giving the skill another "
            f"name= or passing another cache_dir=")


def default_data_dir() -> Path:
    """Where datasets are cached: ``$TORCHMANIFOLD_DATA`` or ``./data``."""
    return Path(os.environ.get("TORCHMANIFOLD_DATA", "data"))


def shipped_data_dir() -> Path | None:
    """The read-only datasets shipped with the repository: ``$TORCHMANIFOLD_SHIPPED`` if set
    (empty: none), else ``<repository>/data/shipped``."""
    env = os.environ.get("TORCHMANIFOLD_SHIPPED")
    if env is not None:
        return Path(env) if env else None
    return Path(__file__).resolve().parents[2] / "data" / "shipped"


# ---------------------------------------------------------------------------- fingerprints
def digest(*values) -> str:
    """A short hash of tensors (or nested lists/tuples of numbers), each rounded to 1e-10 of its
    largest magnitude first, so that results equal up to rounding noise hash equally.

    Args:
        values: tensors of any shape (cast to float64 on the CPU), or None.

    Returns:
        16 hex digits.
    """
    h = hashlib.sha256()
    for v in values:
        if v is None:
            h.update(b"None;")
            continue
        t = torch.as_tensor(v).detach().to("cpu", torch.float64)
        h.update(repr(tuple(t.shape)).encode())
        finite = torch.isfinite(t)
        scale = float(t[finite].abs().max()) if bool(finite.any()) else 1.0
        scale = scale if scale > 0 else 1.0
        level = torch.round(torch.where(finite, t, torch.zeros_like(t)) / scale * 1e10)
        codes = torch.where(finite, level, torch.where(torch.isnan(t), 3e10, 2e10 * torch.sign(t)))
        h.update(f"{scale:.9e};".encode())
        h.update(codes.to(torch.int64).numpy().tobytes())
    return h.hexdigest()[:16]


def probe_states(lower: torch.Tensor, upper: torch.Tensor, k: int = PROBES) -> torch.Tensor:
    """(k, D) fixed float64 states spread over the joint box (a seeded uniform draw), where the
    cost and the task map are evaluated to fingerprint them."""
    lo, hi = lower.detach().double().cpu(), upper.detach().double().cpu()
    g = torch.Generator().manual_seed(PROBE_SEED)
    return lo + torch.rand(k, lo.shape[0], generator=g, dtype=torch.float64) * (hi - lo)


def fingerprint_map(fn, states: torch.Tensor) -> str:
    """The digest of ``fn(states)`` (a cost (k,) or a task map (k, m)), evaluated without
    gradients."""
    with torch.no_grad():
        return digest(fn(states))


def probe_generator() -> torch.Generator:
    """The fixed generator a sampler is fingerprinted with."""
    return torch.Generator().manual_seed(PROBE_SEED)


# ---------------------------------------------------------------------------- keys
def _plain(value):
    return json.loads(json.dumps(value, sort_keys=True, default=str))


def key_diff(stored: dict, wanted: dict) -> list[str]:
    """Names of the key parts whose values differ (a missing part differs)."""
    stored, wanted = _plain(stored), _plain(wanted)
    names = list(KEY_PARTS) + sorted((set(stored) | set(wanted)) - set(KEY_PARTS))
    return [p for p in names if (p in stored or p in wanted) and stored.get(p) != wanted.get(p)]


def _detail(stored: dict, wanted: dict, parts: list[str]) -> str:
    """The differing sub-fields of dict-valued parts (robot limits, oracle starts, ...)."""
    out = []
    for p in parts:
        a, b = _plain(stored.get(p)), _plain(wanted.get(p))
        if isinstance(a, dict) and isinstance(b, dict):
            sub = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            if sub:
                out.append(f"{p}: {', '.join(sub)}")
        elif not isinstance(a, (dict, list)) and not isinstance(b, (dict, list)):
            out.append(f"{p}: file {a!r}, now {b!r}")
    return f" [{'; '.join(out)}]" if out else ""


# ---------------------------------------------------------------------------- files
def read(path: Path) -> dict:
    """A cache file's content ``{"key", "chunks", "rows"}``.

    Raises:
        CacheError: unreadable, or not a dataset file of this format.
    """
    try:
        blob = torch.load(path, weights_only=True)
    except Exception as err:                    # noqa: BLE001 - any failure means unreadable
        why = (str(err).strip().splitlines() or [""])[0][:100]
        raise CacheError(f"cache file {path} cannot be read ({type(err).__name__}: {why}); "
                         f"delete it or pass refresh=True to regenerate it") from err
    if not isinstance(blob, dict) or not {"key", "chunks", "rows"} <= set(blob):
        raise CacheError(f"cache file {path} is not a torchmanifold dataset of format "
                         f"{DATA_FORMAT}; delete it or pass refresh=True to regenerate it")
    return blob


def write(path: Path, blob: dict) -> None:
    """Write ``blob`` to ``path`` whole or not at all."""
    with atomic_file(path) as fh:
        torch.save(blob, fh)


class StreamFiles:
    """The files of one stream: the complete file, its parts folder, and the shipped copy.

    Args:
        stem: ``<name>_<kind>_seed<seed>``.
        key: the stream's key.
        cache_dir: the user cache dir (None: :func:`default_data_dir`).
        shipped: the shipped-data folder (None: :func:`shipped_data_dir`; False: none).
    """

    def __init__(self, stem: str, key: dict, cache_dir=None, shipped=None):
        self.key = _plain(key)
        self.dir = Path(cache_dir) if cache_dir else default_data_dir()
        self.path = self.dir / f"{stem}.pt"
        self.parts = self.dir / f"{stem}.parts"
        where = None if shipped is False else (Path(shipped) if shipped else shipped_data_dir())
        self.shipped = None if where is None else where / f"{stem}.pt"

    def _check(self, path: Path, blob: dict) -> dict:
        parts = key_diff(blob["key"], self.key)
        if parts:
            raise CacheMismatchError(path, parts, _detail(blob["key"], self.key, parts))
        return blob

    def load(self, refresh: bool = False) -> dict | None:
        """The stream stored so far (the user's file, else a shipped one with this key), or None.

        With ``refresh`` the user's file and parts are removed and None returned.

        Raises:
            CacheMismatchError: the user's file (or a part) was made with another key.
            CacheError: it cannot be read.
        """
        if refresh:
            self.clear()
            return None
        if self.path.is_file():
            return self._check(self.path, read(self.path))
        if self.shipped is not None and self.shipped.is_file():
            try:
                blob = read(self.shipped)
            except CacheError:
                return None
            if not key_diff(blob["key"], self.key):
                return blob
        return None

    def part_path(self, c: int) -> Path:
        return self.parts / f"chunk_{c:05d}.pt"

    def load_part(self, c: int) -> dict | None:
        """Finished chunk c of an interrupted run, or None."""
        path = self.part_path(c)
        if not path.is_file():
            return None
        blob = self._check(path, read(path))
        return blob["rows"]

    def save_part(self, c: int, rows: dict) -> None:
        write(self.part_path(c), {"key": self.key, "chunks": 1, "rows": rows})

    def save(self, chunks: int, rows: dict) -> None:
        """Write the stream's first ``chunks`` chunks as the complete file, then drop the parts."""
        write(self.path, {"key": self.key, "chunks": chunks, "rows": rows})
        if self.parts.is_dir():
            shutil.rmtree(self.parts)

    def lock(self):
        """An inter-process lock of this stream (a ``filelock`` beside its file, in the cache
        dir, created if missing): one run at a time extends a stream; the operating system
        releases it when its holder dies, so a killed run's lock is never stale."""
        from filelock import FileLock

        self.dir.mkdir(parents=True, exist_ok=True)
        return FileLock(str(self.path.with_suffix(".lock")))

    def clear(self) -> None:
        if self.path.is_file():
            self.path.unlink()
        if self.parts.is_dir():
            shutil.rmtree(self.parts)
