"""The one pool: how many cores bakekit may use, and row blocks run on them.

``os.cpu_count()`` counts every CPU of the machine; a container or a ``taskset`` may allow fewer, and
threads beyond them only contend. Every thread pool and worker count in bakekit asks :func:`available_cpus`.

:func:`map_blocks` (results as a list) and :func:`imap_blocks` (results streamed, in order) run a function
over blocks, by default row blocks ``(start, stop)`` of an image, on a thread pool of at most
``available_cpus()`` threads: numpy, zlib and Embree release the GIL, so blocks use every core. The rules:

- **Blocks are fixed by the caller, never by the thread count**, and each block's result is computed
  alone, so outputs do not depend on how many threads ran them (or on their timing).
- **Results come back in block order**, whatever order the blocks finished in.
- **A failure stops the work promptly**: when a block raises, or the caller is interrupted (Ctrl-C lands
  in the waiting thread as KeyboardInterrupt) or abandons the iterator, the blocks not yet started are
  dropped, the running ones (at most one per thread) finish, and the exception propagates. No thread is
  left working on arrays the caller has given up.
"""
from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence

from .progress import ProgressFn, report


def available_cpus() -> int:
    """The number of CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def row_blocks(rows: int, block_rows: int) -> list[tuple[int, int]]:
    """``(start, stop)`` blocks of ``block_rows`` rows (the last shorter) covering ``range(rows)``."""
    if block_rows < 1:
        raise ValueError(f"block_rows must be at least 1, not {block_rows}")
    return [(r0, min(rows, r0 + block_rows)) for r0 in range(0, rows, block_rows)]


def _as_blocks(blocks: int | Sequence[tuple], block_rows: int | None) -> list[tuple]:
    if isinstance(blocks, int):
        if block_rows is None:
            raise ValueError("blocks given as a row count need block_rows")
        return row_blocks(blocks, block_rows)
    return [tuple(b) for b in blocks]


def pool_size(n_blocks: int, threads: int | None = None) -> int:
    """Threads a pool over ``n_blocks`` blocks uses: ``threads`` (default :func:`available_cpus`), at most
    one per block, at least 1."""
    return max(1, min(n_blocks, threads if threads else available_cpus()))


_INTERRUPTS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)


def _leave_signals_to_main() -> None:
    """Block SIGINT, SIGTERM and SIGHUP in a pool thread, so the kernel hands them to the main thread.

    A signal sent to the process goes to any one thread that does not block it. Python acts on it only in
    the main thread, and only when that thread next runs bytecode: delivered to a pool thread, it would
    not wake a main thread asleep in a long call, and Ctrl-C would wait for the call to end. Threads the
    libraries start from a pool thread (OpenImageIO's, Embree's) inherit the mask.
    """
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_BLOCK, _INTERRUPTS)


class _Cancelled(Exception):
    """Raised in place of a block dropped after another failed (never reaches the caller)."""


def _first_failure(futures) -> BaseException:
    from concurrent.futures import wait

    wait(futures)  # the dropped blocks return at once
    for future in futures:
        if not future.cancelled():
            error = future.exception()
            if error is not None and not isinstance(error, _Cancelled):
                return error
    return RuntimeError("a block was dropped without a failure")  # not reached: only a failure drops blocks


def imap_blocks(fn: Callable[..., object], blocks: int | Sequence[tuple], block_rows: int | None = None, *,
                threads: int | None = None) -> Iterator:
    """Yield ``fn(*block)`` for each block, in block order, computed on a thread pool.

    ``blocks``: a sequence of argument tuples (``(start, stop)`` row blocks, or any tuples), or a row count
    with ``block_rows`` (:func:`row_blocks`). ``threads``: the pool size (default :func:`available_cpus`,
    never more than the blocks); 1 runs the blocks in this thread, one after the other. Blocks may be
    submitted well before their results are consumed (the pool works ahead); see the module docstring for
    what happens on an error or an interrupt.
    """
    blocks = _as_blocks(blocks, block_rows)
    workers = pool_size(len(blocks), threads)
    if workers == 1:
        for block in blocks:
            yield fn(*block)
        return
    stop = threading.Event()

    def run(block):
        if stop.is_set():
            raise _Cancelled
        try:
            return fn(*block)
        except BaseException:
            stop.set()  # the blocks still queued are dropped as soon as a thread reaches them
            raise

    # imported here, not at the top: concurrent.futures brings logging (16 ms), and the start-up path
    # (bakekit.io.readahead) wants only this module's CPU count and signal mask
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(workers, thread_name_prefix="bakekit-block", initializer=_leave_signals_to_main)
    futures = [pool.submit(run, block) for block in blocks]
    try:
        # the queue is first in, first out: when block k fails, every block before it has started, so
        # walking the results in order reaches k's exception after at most one running block per thread
        for future in futures:
            try:
                result = future.result()
            except _Cancelled:
                raise _first_failure(futures) from None
            yield result
    finally:
        stop.set()
        for future in futures:
            future.cancel()
        pool.shutdown(wait=True)  # only the running blocks remain: at most one per thread


def map_blocks(fn: Callable[..., object], blocks: int | Sequence[tuple], block_rows: int | None = None, *,
               threads: int | None = None, progress: ProgressFn | None = None) -> list:
    """``[fn(*block) for block in blocks]``, computed on a thread pool (:func:`imap_blocks`).

    ``progress(fraction)`` is told the fraction of blocks done, in block order. Returns the results in block
    order (``None`` for functions that write into shared arrays and return nothing).
    """
    blocks = _as_blocks(blocks, block_rows)
    results = []
    for result in imap_blocks(fn, blocks, threads=threads):
        results.append(result)
        report(progress, len(results) / len(blocks))
    return results
