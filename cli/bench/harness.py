"""What every suite shares: timing, whole-process runs with their own peak memory, the machine described."""
from __future__ import annotations

import os
import platform
import sys
import time

from bakekit.errors import BakeError


# The child records the high-water mark of its own address space (VmHWM) at exit. getrusage's ru_maxrss
# would not do: Linux carries the parent's high-water mark across fork/vfork and exec into the child.
CHILD_SCRIPT = """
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


def whole_process(args: list[str], summary: bool = False):
    """Run ``bakekit ARGS`` in a fresh process; return (wall seconds, peak RSS bytes of that process), and
    with ``summary`` its ``--json`` summary as a third item (one run for both the timing and the figures)."""
    import json
    import subprocess
    import tempfile

    args = [*map(str, args), *(["--json"] if summary else [])]
    with tempfile.TemporaryDirectory() as tmp:
        peak_file = os.path.join(tmp, "peak")
        script = os.path.join(tmp, "bakekit")  # named as the console script, which it then is (its exit too)
        with open(script, "w") as fh:
            fh.write(CHILD_SCRIPT)
        env = child_env(BAKEKIT_BENCH_PEAK=peak_file)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, script, *args], env=env,
                              stdout=subprocess.PIPE if summary else subprocess.DEVNULL, stderr=subprocess.PIPE)
        elapsed = time.perf_counter() - t0
        if proc.returncode != 0:
            raise BakeError(f"bakekit {' '.join(args)} failed: {proc.stderr.decode(errors='replace').strip()}")
        with open(peak_file) as fh:
            peak = int(fh.read()) * 1024
    if summary:
        return elapsed, peak, json.loads(proc.stdout)
    return elapsed, peak


def child_env(**extra: str) -> dict:
    """The environment of a timed child: this process's, with the bytecode cache (``__pycache__``) on, as an
    installed bakekit runs, plus ``extra``. A checkout run with ``PYTHONDONTWRITEBYTECODE`` would recompile
    bakekit's sources in every child (~0.1 s that no installed copy pays, and a peer with fewer modules would
    look faster than it is)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(extra)
    return env


def child_cpu_seconds() -> float:
    """User + system CPU seconds of every child process this one has waited for (``getrusage``
    ``RUSAGE_CHILDREN``): the difference around a run is that run's CPU time, its threads included."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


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
