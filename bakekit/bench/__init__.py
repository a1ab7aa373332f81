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

from ..errors import BakeError

SUITES = ("normal", "bump", "tangents", "mesh", "lightvec", "cubemap", "compare", "ibl")


def available_suites() -> list[str]:
    import importlib.util

    return [s for s in SUITES if importlib.util.find_spec(f"{__name__}.{s}") is not None]


# The child records the high-water mark of its own address space (VmHWM) at exit. getrusage's ru_maxrss
# would not do: Linux carries the parent's high-water mark across fork/vfork and exec into the child.
_CHILD = """
import atexit, os
def _record_peak():
    with open('/proc/self/status') as status:
        kb = next(line.split()[1] for line in status if line.startswith('VmHWM'))
    with open(os.environ['BAKEKIT_BENCH_PEAK'], 'w') as out:
        out.write(kb)
atexit.register(_record_peak)
from bakekit_cli.main import main
main()
"""


def whole_process(args: list[str]) -> tuple[float, int]:
    """Run ``bakekit ARGS`` in a fresh process; return (wall seconds, peak RSS bytes of that process)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        peak_file = os.path.join(tmp, "peak")
        env = dict(os.environ, BAKEKIT_BENCH_PEAK=peak_file)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _CHILD, *map(str, args)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        elapsed = time.perf_counter() - t0
        if proc.returncode != 0:
            raise BakeError(f"bakekit {' '.join(map(str, args))} failed: {proc.stderr.decode(errors='replace').strip()}")
        with open(peak_file) as fh:
            peak = int(fh.read()) * 1024
    return elapsed, peak


def best_time(fn, repeat: int = 3) -> float:
    """The shortest of ``repeat`` wall-clock runs of ``fn()``, in seconds."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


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
