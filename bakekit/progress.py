"""Progress reporting without a user interface: the library calls ``progress(fraction)``; the CLI draws.

A bake function takes ``progress: Callable[[float], None] | None``; :func:`report` calls it safely.
"""
from __future__ import annotations

from collections.abc import Callable

ProgressFn = Callable[[float], None]


def report(progress: ProgressFn | None, fraction: float) -> None:
    """Tell ``progress`` (if any) that ``fraction`` in [0, 1] of the work is done."""
    if progress is not None:
        progress(min(1.0, max(0.0, float(fraction))))


def chunks(total: int, progress: ProgressFn | None, chunk: int = 256):
    """Yield ``(start, stop)`` row blocks of ``total`` rows, reporting progress after each."""
    for start in range(0, total, chunk):
        stop = min(total, start + chunk)
        yield start, stop
        report(progress, stop / total)
