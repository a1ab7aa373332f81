"""The benchmark harness: every suite's rows in one table (CSV and JSON) and one speed-versus-accuracy chart.

A suite is a module ``bakekit.bench.<name>`` with ``run(quick: bool = False) -> list[dict]``; each row has
``suite``, ``method``, ``size``, ``compute_s`` (seconds, or None), ``encode_s``, ``mpix`` (megapixels or
mega-items processed), ``error`` and ``error_unit``, plus any extra keys. Speed targets are checked here,
never by timed tests.
"""
from __future__ import annotations

import importlib
import os
import platform
import sys
import time

SUITES = ("normal", "bump", "tangents", "mesh", "lightvec", "cubemap", "compare")


def available_suites() -> list[str]:
    import importlib.util

    return [s for s in SUITES if importlib.util.find_spec(f"{__name__}.{s}") is not None]


def whole_process(args: list[str]) -> tuple[float, int]:
    """Run ``bakekit ARGS`` in a fresh process; return (wall seconds, peak RSS bytes of that process).

    The child is started with ``posix_spawn`` (no fork), so its peak RSS is its own and not a copy of
    this (possibly large) benchmark process.
    """
    import tempfile

    cmd = [sys.executable, "-c", "from bakekit_cli.main import main; main()", *map(str, args)]
    with tempfile.TemporaryFile() as err:
        actions = [(os.POSIX_SPAWN_OPEN, 1, os.devnull, os.O_WRONLY, 0), (os.POSIX_SPAWN_DUP2, err.fileno(), 2)]
        t0 = time.perf_counter()
        pid = os.posix_spawn(sys.executable, cmd, dict(os.environ), file_actions=actions)
        _, status, usage = os.wait4(pid, 0)
        elapsed = time.perf_counter() - t0
        if os.waitstatus_to_exitcode(status) != 0:
            err.seek(0)
            raise RuntimeError(f"bakekit {' '.join(map(str, args))} failed: {err.read().decode(errors='replace').strip()}")
    return elapsed, usage.ru_maxrss * 1024


def machine_description() -> dict:
    """What the figures were measured on."""
    info = {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
        with open("/proc/meminfo") as fh:
            info["memory_gb"] = round(int(fh.readline().split()[1]) / 2**20, 1)
    except OSError:
        pass
    import numpy

    info["numpy"] = numpy.__version__
    try:
        load = os.getloadavg()
        info["load_average"] = [round(x, 2) for x in load]
    except OSError:
        pass
    return info


def run_suites(names=None, quick: bool = False, progress=None) -> list[dict]:
    """Run the named suites (default: all available) and return their rows."""
    names = list(names or available_suites())
    rows: list[dict] = []
    for i, name in enumerate(names):
        module = importlib.import_module(f"{__name__}.{name}")
        rows.extend(module.run(quick=quick))
        if progress:
            progress((i + 1) / len(names))
    return rows
