"""How many cores bakekit may use: the CPUs this process is allowed to run on, not the machine's count.

``os.cpu_count()`` counts every CPU of the machine; a container or a ``taskset`` may allow fewer, and
threads beyond them only contend. Every thread pool and worker count in bakekit asks here.
"""
from __future__ import annotations

import os


def available_cpus() -> int:
    """The number of CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)
