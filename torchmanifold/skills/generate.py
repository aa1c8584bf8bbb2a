"""Chunked, resumable dataset generation: the oracle's work as a stream of independent chunks.

Chunk c of a stream draws its targets and the oracle's random starts from its own generator,
seeded by (seed, c) alone (:func:`chunk_generator`), never from a generator shared across chunks.
So every chunk can be computed, written and reused on its own: a finished chunk is written
atomically as it completes (:class:`~.cache.StreamFiles`), an interrupted run (Ctrl-C, a crash)
resumes from the finished chunks, and the result is bit-identical to an uninterrupted run.
A dataset of n points is the first n solved targets of the stream; failed (unreachable) targets
are replaced by further chunks.

A chunk is a dict of tensors with one leading row dimension (one row per target, or per walking
step) and a boolean ``ok`` (rows,) column.
"""
from __future__ import annotations

import hashlib
import logging
import math
from typing import Callable

import torch

from .cache import StreamFiles
from .engines import ENGINES, engine_for  # noqa: F401  (ENGINES: the choices of engine=)

#: below this solved fraction (after at least one chunk) the sampler is declared unreachable
MIN_SUCCESS = 0.01
#: at most this many rows tried per row wanted
MAX_TRIES_PER_ROW = 20


def chunk_generator(seed: int, chunk: int) -> torch.Generator:
    """The generator of chunk ``chunk`` of the stream ``seed``: a function of the two alone."""
    h = hashlib.sha256(f"torchmanifold-chunk/{int(seed)}/{int(chunk)}".encode()).digest()
    return torch.Generator().manual_seed(int.from_bytes(h[:8], "little") & (2 ** 63 - 1))


def concat_rows(parts: list[dict]) -> dict:
    """Chunks (dicts of (rows, ...) tensors) joined row-wise, in order. A column that some
    chunks lack (one added after they were made, e.g. the oracle's audit flags) is zero (False)
    in their rows."""
    if not parts:
        raise ValueError("parts: expected at least one chunk")
    names = list(dict.fromkeys(k for p in parts for k in p))
    like = {k: next(p[k] for p in parts if k in p) for k in names}

    def column(p: dict, k: str) -> torch.Tensor:
        if k in p:
            return p[k]
        return torch.zeros((len(p["ok"]), *like[k].shape[1:]), dtype=like[k].dtype)
    return {k: torch.cat([column(p, k) for p in parts]) for k in names}


def _show(bar, extra: list[dict], rows: int, solved: int, open_stream: bool) -> None:
    """Move the bar to the solved rows (open stream) or all rows (closed), extra chunks
    included; the postfix counts the rejected rows."""
    if bar is None:
        return
    rows += sum(len(p["ok"]) for p in extra)
    solved += sum(int(p["ok"].sum()) for p in extra)
    bar.n = min(solved if open_stream else rows, bar.total)
    bar.set_postfix_str(f"rejected {rows - solved}", refresh=False)
    bar.refresh()


def _bar(progress: bool, total: int, initial: int, desc: str, unit: str):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=min(initial, total), desc=desc, unit=unit, dynamic_ncols=True)


def run_stream(solve_chunk: Callable[[int], dict], *, files: StreamFiles | None,
               need: int | None = None, num_chunks: int | None = None, refresh: bool = False,
               progress: bool = False, total: int | None = None, desc: str = "oracle",
               unit: str = "target", what: str = "sampled targets",
               workers: int = 1, engine: str = "local",
               ray_address: str | None = None) -> tuple[dict, int]:
    """Run (or resume, or just read) a stream until it holds enough solved rows.

    Chunks run as soon as a worker is free (no step waits for the slowest chunk of a batch)
    and are taken in chunk order; an open stream keeps only as many chunks in flight as its
    solved fraction so far says it still needs, so parallel workers rarely compute a chunk that
    one worker would not have. Whatever runs them, the rows are the same to the bit.

    Runs on one cache at once: one at a time extends a stream (an inter-process lock beside its
    file); another waits, then reads what the first solved and solves only what is still
    missing. A killed run's lock is released by the operating system. Worker processes end with
    the process that started them, however it ends.

    Args:
        solve_chunk: c -> the rows of chunk c (a dict of tensors with an ``ok`` column); it must
            depend on c (and fixed settings) only.
        files: where the stream lives (None: nothing is read or written).
        need: solved rows wanted (an open stream: random targets), or
        num_chunks: the stream's length (a closed stream: a fixed target pool).
        refresh: regenerate from scratch, replacing the stored stream.
        progress: one progress bar for the whole stream: the rows wanted, the rejected count,
            an ETA.
        total: the bar's total for a closed stream (its number of rows; default: ``need``).
        desc, unit, what: the bar's label, its unit, and what a row is (for errors).
        workers: chunks computed at once: with ``engine="local"`` in forked worker processes
            (one torch thread each; 1: in this process); with ``"ray"`` the chunks in flight
            (1: as many as the Ray cluster has CPUs).
        engine: ``"local"`` (this machine) or ``"ray"`` (Ray tasks: a Ray already initialised
            in this process, else one started here; needs the ``ray`` extra).
        ray_address: with ``engine="ray"``, the address of an existing Ray cluster to connect
            to when Ray is not yet initialised here (None: a local Ray).

    Returns:
        (the stream's rows, the number of chunks computed by this call).

    Raises:
        ValueError: the solved fraction is below :data:`MIN_SUCCESS`, or more than
            :data:`MAX_TRIES_PER_ROW` rows per wanted row were tried (the reachable fraction is
            reported); bad ``workers``, ``engine`` or ``ray_address``.
        CacheMismatchError: a stored file was made with another key.
    """
    if (need is None) == (num_chunks is None):
        raise ValueError("run_stream: give need (open stream) or num_chunks (closed stream)")
    if files is not None and not refresh:          # read without the lock: writes are atomic
        stream = _Stream(files, need, num_chunks, False)
        if stream.enough():
            return concat_rows(stream.parts), 0
    with _locked(files, progress, desc):
        # another run may have extended the stream while this one waited for the lock
        stream = _Stream(files, need, num_chunks, refresh)
        if stream.enough():
            return concat_rows(stream.parts), 0
        return _extend(stream, solve_chunk, need, total, progress, desc, unit, what, workers,
                       engine, ray_address)


def _locked(files: StreamFiles | None, progress: bool, desc: str):
    """The stream's lock (:meth:`~.cache.StreamFiles.lock`), held: at once if it is free, else
    after saying that another run holds it (that run's chunks are then read, not solved
    again); nothing to lock without files."""
    import contextlib
    import sys

    from filelock import Timeout

    if files is None:
        return contextlib.nullcontext()
    lock = files.lock()

    @contextlib.contextmanager
    def held():
        try:
            lock.acquire(timeout=0)
        except Timeout:
            message = (f"{desc}: another run is generating this stream; waiting for it "
                       f"({lock.lock_file})")
            logging.getLogger(__name__).info(message)
            if progress:
                print(message, file=sys.stderr, flush=True)
            lock.acquire()
        try:
            yield
        finally:
            lock.release()
    return held()


def _extend(stream: "_Stream", solve_chunk, need, total, progress, desc, unit, what, workers,
            engine, ray_address) -> tuple[dict, int]:
    """Run the stream's missing chunks (see :func:`run_stream`)."""
    files = stream.files
    total = need if need is not None else total
    bar = _bar(progress, total, stream.solved if need is not None else stream.rows, desc, unit) \
        if total is not None else None
    runner = engine_for(solve_chunk, workers, engine, ray_address)
    try:
        while not stream.enough():
            stream.start(runner)
            if stream.done not in stream.ready:
                stream.collect()
                stream.show(bar)
            stream.take()
            stream.show(bar)
            stream.check_reachable(desc, what)
        stream.take_finished()
    finally:
        if bar is not None:
            bar.close()
        runner.close()
    out = concat_rows(stream.parts)
    if files is not None and stream.done > stream.base:
        files.save(stream.done, out)
    return out, stream.made


class _Stream:
    """A stream's progress in one :func:`run_stream` call: the chunks taken so far (in order),
    their row and solved counts, the chunks finished but not yet taken (they wait for every
    chunk before them) and those running."""

    def __init__(self, files: StreamFiles | None, need: int | None, num_chunks: int | None,
                 refresh: bool):
        self.files, self.need, self.num_chunks = files, need, num_chunks
        blob = files.load(refresh) if files is not None else None
        self.parts = [blob["rows"]] if blob is not None else []
        self.done = self.base = blob["chunks"] if blob is not None else 0
        self.rows = sum(len(p["ok"]) for p in self.parts)
        self.solved = sum(int(p["ok"].sum()) for p in self.parts)
        self.ready: dict[int, dict] = {}     # finished chunks not yet taken (they wait for c < them)
        self.running: dict = {}              # future -> chunk index
        self.next = self.done                # the next chunk index to start
        self.made = 0                        # chunks computed by this call

    def enough(self) -> bool:
        return self.solved >= self.need if self.need is not None else self.done >= self.num_chunks

    def wanted(self, window: int) -> int:
        """Chunks to keep in flight: the window for a closed stream; for an open one at most
        the chunks that the solved rows per chunk so far say are still needed."""
        if self.need is None or not self.solved:
            return window
        pending = sum(int(p["ok"].sum()) for p in self.ready.values())
        still = self.need - self.solved - pending
        return min(window, math.ceil(still * self.done / self.solved)) if still > 0 else 0

    def start(self, runner) -> None:
        """Start chunks up to :meth:`wanted` (a chunk an interrupted run finished is read)."""
        while len(self.running) < self.wanted(runner.window) and (
                self.need is not None or self.next < self.num_chunks):
            part = self.files.load_part(self.next) if self.files is not None else None
            if part is not None:      # finished by an interrupted run
                self.ready[self.next] = part
            else:
                self.running[runner.submit(self.next)] = self.next
            self.next += 1

    def collect(self) -> None:
        """Wait for at least one running chunk; write and keep every finished one."""
        from concurrent.futures import FIRST_COMPLETED, wait

        finished, _ = wait(list(self.running), return_when=FIRST_COMPLETED)
        for fut in finished:
            c, rows_c = fut.result()
            del self.running[fut]
            self.made += 1
            if self.files is not None:
                self.files.save_part(c, rows_c)
            self.ready[c] = rows_c

    def take(self) -> None:
        """Take the finished chunks in order, until the stream has enough."""
        while self.done in self.ready and not self.enough():
            rows_c = self.ready.pop(self.done)
            self.parts.append(rows_c)
            self.done += 1
            self.rows += len(rows_c["ok"])
            self.solved += int(rows_c["ok"].sum())

    def take_finished(self) -> None:
        """Keep the chunks that finished beyond the last one needed too (the stream's next
        chunks, in order), as one worker would have kept a batch."""
        while self.done in self.ready:
            self.parts.append(self.ready.pop(self.done))
            self.done += 1

    def check_reachable(self, desc: str, what: str) -> None:
        """ValueError when an open stream's solved fraction is below :data:`MIN_SUCCESS` or it
        has tried more than :data:`MAX_TRIES_PER_ROW` rows per wanted row."""
        if self.need is None or not self.rows or self.enough():
            return
        fraction = self.solved / self.rows
        if fraction < MIN_SUCCESS or self.rows > MAX_TRIES_PER_ROW * self.need:
            raise ValueError(
                f"{desc}: the oracle solved only {self.solved} of {self.rows} {what} (reachable "
                f"fraction {fraction:.1%}); the sampler draws unreachable targets, or the "
                f"oracle's settings are too strict for them")

    def show(self, bar) -> None:
        _show(bar, list(self.ready.values()), self.rows, self.solved, self.need is not None)
