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
from typing import Callable

import torch

from .cache import StreamFiles

#: below this solved fraction (after at least one chunk) the sampler is declared unreachable
MIN_SUCCESS = 0.01
#: at most this many rows tried per row wanted
MAX_TRIES_PER_ROW = 20


def chunk_generator(seed: int, chunk: int) -> torch.Generator:
    """The generator of chunk ``chunk`` of the stream ``seed``: a function of the two alone."""
    h = hashlib.sha256(f"torchmanifold-chunk/{int(seed)}/{int(chunk)}".encode()).digest()
    return torch.Generator().manual_seed(int.from_bytes(h[:8], "little") & (2 ** 63 - 1))


def concat_rows(parts: list[dict]) -> dict:
    """Chunks (dicts of (rows, ...) tensors) joined row-wise, in order."""
    if not parts:
        raise ValueError("parts: expected at least one chunk")
    return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


_WORK: Callable[[int], dict] | None = None


def _init_worker(fn) -> None:
    """A worker process: one thread (the cores are the workers), the chunk function inherited."""
    global _WORK
    _WORK = fn
    torch.set_num_threads(1)


def _call_worker(c: int) -> tuple[int, dict]:
    return c, _WORK(c)


def _workers(solve_chunk, workers: int):
    """A pool of forked worker processes for ``workers`` > 1, else None."""
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    if workers == 1:
        return None
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    if "fork" not in mp.get_all_start_methods():
        raise ValueError("workers: parallel generation needs the 'fork' start method (Linux, "
                         "macOS); use workers=1 here")
    # fork: the chunk function (a closure over the skill and its cost) is inherited, not pickled
    return ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"),
                               initializer=_init_worker, initargs=(solve_chunk,))


def _compute(solve_chunk, todo: list[int], pool):
    """Yield (c, rows) for the chunks in ``todo``, in the order they finish."""
    if pool is None or len(todo) < 2:
        for c in todo:
            yield c, solve_chunk(c)
        return
    from concurrent.futures import as_completed

    for fut in as_completed([pool.submit(_call_worker, c) for c in todo]):
        yield fut.result()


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
               workers: int = 1) -> tuple[dict, int]:
    """Run (or resume, or just read) a stream until it holds enough solved rows.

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
        workers: chunks computed at once in worker processes (forked, one thread each); the
            data are bit-identical to one worker's, since chunks are independent.

    Returns:
        (the stream's rows, the number of chunks computed by this call).

    Raises:
        ValueError: the solved fraction is below :data:`MIN_SUCCESS`, or more than
            :data:`MAX_TRIES_PER_ROW` rows per wanted row were tried (the reachable fraction is
            reported).
        CacheMismatchError: a stored file was made with another key.
    """
    if (need is None) == (num_chunks is None):
        raise ValueError("run_stream: give need (open stream) or num_chunks (closed stream)")
    blob = files.load(refresh) if files is not None else None
    parts = [blob["rows"]] if blob is not None else []
    done = base = blob["chunks"] if blob is not None else 0
    rows = sum(len(p["ok"]) for p in parts)
    solved = sum(int(p["ok"].sum()) for p in parts)

    def enough() -> bool:
        return solved >= need if need is not None else done >= num_chunks

    if enough():
        return concat_rows(parts), 0
    total = need if need is not None else total
    bar = _bar(progress, total, solved if need is not None else rows, desc, unit) \
        if total is not None else None
    made = 0
    pool = _workers(solve_chunk, workers)
    try:
        while not enough():
            # the next batch of chunk indices (one per worker): finished parts are read, the
            # others computed — each written the moment it is done
            batch = list(range(done, done + max(1, workers) if need is not None
                               else min(done + max(1, workers), num_chunks)))
            ready = {c: files.load_part(c) if files is not None else None for c in batch}
            todo = [c for c in batch if ready[c] is None]
            for c, rows_c in _compute(solve_chunk, todo, pool):
                made += 1
                if files is not None:
                    files.save_part(c, rows_c)
                ready[c] = rows_c
                _show(bar, [ready[k] for k in batch if ready[k] is not None], rows, solved,
                      need is not None)
            for c in batch:
                rows_c = ready[c]
                parts.append(rows_c)
                done += 1
                rows += len(rows_c["ok"])
                solved += int(rows_c["ok"].sum())
            _show(bar, [], rows, solved, need is not None)
            if need is not None and not enough():
                fraction = solved / rows
                if fraction < MIN_SUCCESS or rows > MAX_TRIES_PER_ROW * need:
                    raise ValueError(
                        f"{desc}: the oracle solved only {solved} of {rows} {what} (reachable "
                        f"fraction {fraction:.1%}); the sampler draws unreachable targets, or the "
                        f"oracle's settings are too strict for them")
    finally:
        if bar is not None:
            bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    out = concat_rows(parts)
    if files is not None and done > base:
        files.save(done, out)
    return out, made
