"""``bakekit run --cluster`` and ``--cache``: overhead per entry, speed-up, and a cached re-run.

Every figure comes from whole-process runs of ``bakekit run`` in this session, repeated (3 times, once with
``--quick``); rows give the median and the range. The subprocesses keep their bytecode in a temporary
``PYTHONPYCACHEPREFIX`` (as an installed package has its ``.pyc``; a checkout run with
``PYTHONDONTWRITEBYTECODE`` would compile bakekit on every start, ~20 ms) after one warm-up run.

1. **Overhead per entry** (target ≤ 10 ms): 200 small bakes (64² normal maps) on ``--cluster local:2``.
   ``overhead_ms_per_entry`` = (the run phase − the entries' own run times on their workers / 2) / entries,
   the run phase being the run's ``timings.total`` less ``cluster_close`` (the JSON reports the cluster's
   start and close apart, and the process's own start and planning are paid by ``--jobs 1`` alike).
   Also shown: the same against the entries' in-process time in ``--jobs 1`` (``_vs_jobs1_bakes``:
   contention between two busy workers on two shared cores counts as overhead there), and the previous
   session's whole-run figure (``_whole_run``: process wall − a separately measured LocalCluster start −
   worker run times / 2, which also charges this process's own start and planning to the entries).
   Wall time on a shared two-core machine mostly measures the other sessions, so the row also gives the
   **CPU** the cluster spends per entry beyond the bake (``cpu_overhead_ms_per_entry``: client, scheduler
   and workers, less the same entries run one after another in one process), from a probe that runs the
   recipe runner on a LocalCluster in-process (:data:`CPU_PROBE`).
2. **Speed-up** (target: ``local:2`` ≥ 1.7× faster than ``--jobs 1``): 20 bakes of 1024² height maps, with
   ``--jobs 2`` (the local pool) as a peer; ``bake_phase_speedup`` compares the run phases only (no cluster
   start), which is what a long-lived cluster (``--cluster tcp://...``) gives. The same at an amortised
   size (``AMORTISED`` entries), where the cluster's start is a smaller share.
   **On a long-lived cluster**: the same 20 entries on a cluster started before the timed runs and kept
   (``dask scheduler`` and two ``dask worker --nworkers 1 --nthreads 1``, as the README starts one;
   :func:`long_lived_cluster`), warmed by one run, against ``--jobs 1`` in the same repeats: what a
   build farm's client sees, whose cluster is up already (``speedup`` whole runs, ``bake_phase_speedup``
   without the client's own time, ``client_own_s``: the run's wall time outside its run phase, i.e. the
   process's start, Dask's import, planning, connecting, the probe, closing), and the CPU seconds of
   ``--jobs 1``, of the client and of the two workers (their processes' CPU time before and after).
3. **Cached re-run** (target ≤ 5 %): the 20-entry 1024² recipe re-run unchanged with ``--cache`` against
   its first run (``--jobs 1 --cache``); ``rerun_fraction`` = re-run wall / first-run wall (each repeat: a
   new cache, one first run, the median of three re-runs straight after it), ``rerun_cpu_fraction`` the same
   in CPU seconds (``child_cpu_seconds``). The inputs were written long before (as a build's are), so the
   digest memo trusts them; the outputs are seconds old, so the re-runs hash them again
   (:class:`bakekit.io.cache.DigestMemo`). :func:`cached_rerun` measures this row alone.

Every row also says whether the outputs are byte-identical to ``--jobs 1`` (error = outputs that differ).
Needs the ``cluster`` extra; without it the suite returns no rows and says how to install it.
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bakekit.io.images import write_image

from .harness import child_cpu_seconds, child_env

ENTRY = '[[bake]]\ncommand = "normal"\ninput = "h{i}.png"\noutput = "{out}/n{i}.png"\nstrength = {s}\n\n'
AMORTISED = 100


def _heights(folder: Path, n: int, size: int) -> None:
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    for i in range(n):
        h = 0.5 + 0.4 * np.sin(2 * np.pi * (3 + i % 5) * x) * np.cos(2 * np.pi * (2 + i % 3) * y)
        write_image(folder / f"h{i}.png", h.astype(np.float32), depth="16")


def _recipe(folder: Path, n: int, out: str) -> Path:
    (folder / out).mkdir(exist_ok=True)
    path = folder / f"{out}.toml"
    path.write_text("".join(ENTRY.format(i=i, out=out, s=1 + i % 3) for i in range(n)))
    return path


def _run(folder: Path, recipe: Path, env: dict, *args, cpu: list | None = None) -> tuple[float, dict]:
    """Wall seconds and the ``--json`` summary of one ``bakekit run``; its CPU seconds appended to ``cpu``."""
    c0 = child_cpu_seconds()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "bakekit_cli", "run", recipe.name, "--json", *map(str, args)],
                          cwd=folder, capture_output=True, text=True, env=env)
    elapsed = time.perf_counter() - t0
    if cpu is not None:
        cpu.append(child_cpu_seconds() - c0)
    if proc.returncode != 0:
        raise RuntimeError(f"bakekit run {' '.join(map(str, args))} failed: {proc.stderr.strip()}")
    return elapsed, json.loads(proc.stdout)


def _differ(folder: Path, a: str, b: str, n: int) -> int:
    return sum((folder / a / f"n{i}.png").read_bytes() != (folder / b / f"n{i}.png").read_bytes() for i in range(n))


def _cluster_start(env: dict) -> float:
    """Seconds to start and stop a 2-worker process LocalCluster in a process of its own (Dask's defaults)."""
    code = ("import time, logging, warnings; warnings.simplefilter('ignore'); t = time.perf_counter();"
            "from distributed import LocalCluster, Client\n"
            "if __name__ == '__main__':\n"
            " c = LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, "
            "silence_logs=logging.CRITICAL); cl = Client(c); cl.close(); c.close(); print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp, "start.py")
        script.write_text(code)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, str(script)], capture_output=True, check=True, env=env)
        return time.perf_counter() - t0


CPU_PROBE = r"""
import json, os, sys, time, warnings
warnings.simplefilter("ignore")
from bakekit_cli import cluster as cl
from bakekit_cli.run import execute_entry
from bakekit.recipe import Entry, run_entries

if __name__ == "__main__":
    n = int(sys.argv[1])
    entries = [Entry(i + 1, f"e{i}", "normal", [f"h{i}.png", "-o", f"cpu/n{i}.png", "--strength", str(1 + i % 3)],
                     [f"h{i}.png"], [f"cpu/n{i}.png"]) for i in range(n)]
    os.makedirs("cpu", exist_ok=True)
    for e in entries[:4]:
        execute_entry(e.command, e.argv, os.getcwd())  # warm: imports, page cache
    c0 = time.process_time()
    for e in entries:
        execute_entry(e.command, e.argv, os.getcwd())
    serial = time.process_time() - c0
    client, cluster = cl.connect(cl.ClusterAddress(True, 2), 30)
    pool = cl.ClusterPool(client, cluster)
    w0, c0 = client.run(time.process_time), time.process_time()
    pool_shutdown, pool.shutdown = pool.shutdown, lambda **kw: None
    run_entries(entries, os.getcwd(), execute_entry, jobs=n, pool_factory=lambda w: pool, always_pool=True)
    w1, c1 = client.run(time.process_time), time.process_time()
    pool_shutdown()
    print(json.dumps({"serial_cpu": serial, "client_cpu": c1 - c0,
                      "workers_cpu": sum(w1[k] - w0[k] for k in w0),
                      "entries_cpu": sum(d["cpu_seconds"] for d in pool.details.values())}))
"""


def _cpu_overhead(folder: Path, n: int, env: dict) -> dict:
    """CPU seconds of a cluster run of ``n`` entries (client and scheduler, workers, the entries themselves)
    and of the same entries run one after another in one process: wall time on a loaded two-core machine
    mostly measures the other sessions, CPU time what this code costs."""
    script = folder / "cpu_probe.py"
    script.write_text(CPU_PROBE)
    proc = subprocess.run([sys.executable, str(script), str(n)], cwd=folder, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"cpu probe failed: {proc.stderr.strip()[-500:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _spread(values: list[float], digits: int = 3) -> tuple[float, list[float]]:
    return round(statistics.median(values), digits), [round(min(values), digits), round(max(values), digits)]


def _phase(summary: dict) -> float:
    """The run phase of a ``--cluster`` run: the entries, without the cluster's start and close."""
    t = summary["timings"]
    return t["total"] - t.get("cluster_close", 0.0)


def run(quick: bool = False) -> list[dict]:
    try:
        import distributed  # noqa: F401 - only whether the extra is installed
    except ImportError:
        print("bench cluster: skipped (pip install 'bakekit[cluster]')", file=sys.stderr)
        return []
    small_n, big_n, big_size, amortised = (20, 4, 256, 12) if quick else (200, 20, 1024, AMORTISED)
    repeats = 1 if quick else 3
    rows = []
    with tempfile.TemporaryDirectory(prefix="bakekit-bench-cluster-") as tmp:
        folder = Path(tmp)
        env = child_env(PYTHONPYCACHEPREFIX=str(folder / "pycache"))
        _heights(folder, small_n, 64)
        one_recipe, cl_recipe = _recipe(folder, small_n, "one"), _recipe(folder, small_n, "cl")
        _run(folder, cl_recipe, env, "--cluster", "local:2")  # warm-up: bytecode, page cache
        start = _cluster_start(env)
        ones, walls, over, over_j1, over_whole, starts = [], [], [], [], [], []
        for _ in range(repeats):
            one, s_one = _run(folder, one_recipe, env, "--jobs", "1")
            wall, s_cl = _run(folder, cl_recipe, env, "--cluster", "local:2")
            ran = sum(e["run_seconds"] for e in s_cl["entries"])
            baked = sum(e["seconds"] for e in s_one["entries"])
            ones.append(one)
            walls.append(wall)
            starts.append(s_cl["timings"]["cluster_start"])
            over.append(1e3 * (_phase(s_cl) - ran / 2) / small_n)
            over_j1.append(1e3 * (_phase(s_cl) - baked / 2) / small_n)
            over_whole.append(1e3 * max(0.0, wall - start - ran / 2) / small_n)
        overhead, overhead_range = _spread(over, 2)
        cpu = [_cpu_overhead(folder, small_n, env) for _ in range(repeats)]
        cpu_over = [1e3 * (c["client_cpu"] + c["workers_cpu"] - c["serial_cpu"]) / small_n for c in cpu]
        rows.append({
            "suite": "cluster", "method": f"{small_n} x 64² on --cluster local:2", "size": 64,
            "compute_s": _spread(walls)[0], "encode_s": None, "mpix": small_n * 64 * 64 / 1e6,
            "error": float(_differ(folder, "one", "cl", small_n)), "error_unit": "outputs differing from --jobs 1",
            "jobs1_s": _spread(ones)[0], "cluster_start_s": _spread(starts)[0],
            "cluster_start_own_process_s": round(start, 3),
            "overhead_ms_per_entry": overhead, "overhead_ms_range": overhead_range,
            "overhead_ms_per_entry_vs_jobs1_bakes": _spread(over_j1, 2)[0],
            "overhead_ms_per_entry_whole_run": _spread(over_whole, 2)[0],
            "cpu_overhead_ms_per_entry": _spread(cpu_over, 2)[0], "cpu_overhead_ms_range": _spread(cpu_over, 2)[1],
            "cpu_ms_per_entry_in_process": round(1e3 * statistics.median(c["serial_cpu"] for c in cpu) / small_n, 2),
            "target": "overhead <= 10 ms per entry",
        })
        big = folder / "big"
        big.mkdir()
        _heights(big, max(big_n, amortised), big_size)
        for n, label in ((big_n, ""), (amortised, " (amortised)")):
            recipes = {name: _recipe(big, n, f"{name}{n}") for name in ("one", "two", "cl")}
            ones, twos, cls, phases, one_phase, starts = [], [], [], [], [], []
            for _ in range(repeats if n == big_n else 1):
                one, s_one = _run(big, recipes["one"], env, "--jobs", "1")
                two, _ = _run(big, recipes["two"], env, "--jobs", "2")
                wall, s_cl = _run(big, recipes["cl"], env, "--cluster", "local:2")
                ones.append(one)
                twos.append(two)
                cls.append(wall)
                phases.append(_phase(s_cl))
                one_phase.append(s_one["timings"]["total"])
                starts.append(s_cl["timings"]["cluster_start"])
            speedups = [o / c for o, c in zip(ones, cls)]
            rows.append({
                "suite": "cluster", "method": f"{n} x {big_size}² on --cluster local:2{label}", "size": big_size,
                "compute_s": _spread(cls)[0], "encode_s": None, "mpix": n * big_size ** 2 / 1e6,
                "error": float(_differ(big, f"one{n}", f"cl{n}", n)), "error_unit": "outputs differing from --jobs 1",
                "jobs1_s": _spread(ones)[0], "jobs2_s": _spread(twos)[0], "cluster_start_s": _spread(starts)[0],
                "speedup": _spread(speedups)[0], "speedup_range": _spread(speedups)[1],
                "jobs2_speedup": round(statistics.median(o / t for o, t in zip(ones, twos)), 3),
                "bake_phase_speedup": round(statistics.median(o / p for o, p in zip(one_phase, phases)), 3),
                "target": "speed-up >= 1.7x",
            })
        rows.append(_long_lived_row(big, env, big_n, big_size, repeats))
        rows.append(_rerun_row(big, env, big_n, big_size, repeats))
    return rows


def _rerun_row(big: Path, env: dict, n: int, size: int, repeats: int) -> dict:
    """Row 3: an unchanged ``n``-entry recipe re-run with ``--cache`` against its first run (inputs ``h{i}.png``
    in ``big``, written earlier; the ``one{n}`` outputs of ``--jobs 1`` to compare with, if there)."""
    recipe = _recipe(big, n, "cached")
    firsts, agains, first_cpu, again_cpu, every = [], [], [], [], []
    for r in range(repeats):
        cache = big / f"cache{r}"
        cpu: list[float] = []
        first, _ = _run(big, recipe, env, "--jobs", "1", "--cache", cache, cpu=cpu)
        again = []
        for _ in range(3):
            t, summary = _run(big, recipe, env, "--jobs", "1", "--cache", cache, cpu=cpu)
            again.append(t)
        firsts.append(first)
        agains.append(statistics.median(again))
        first_cpu.append(cpu[0])
        again_cpu.append(statistics.median(cpu[1:]))
        every += again
    fractions = [a / f for a, f in zip(agains, firsts)]
    cpu_fractions = [a / f for a, f in zip(again_cpu, first_cpu)]
    compared = (big / f"one{n}").is_dir()
    return {
        "suite": "cluster", "method": f"{n} x {size}² re-run with --cache", "size": size,
        "compute_s": _spread(agains)[0], "encode_s": None, "mpix": n * size ** 2 / 1e6,
        "error": float(_differ(big, f"one{n}", "cached", n)) if compared else None,
        "error_unit": "outputs differing from --jobs 1",
        "first_run_s": _spread(firsts)[0], "first_run_range": _spread(firsts)[1],
        "rerun_s_range": _spread(every, 4)[1], "rerun_cpu_s": _spread(again_cpu, 4)[0],
        "rerun_fraction": _spread(fractions, 4)[0], "rerun_fraction_range": _spread(fractions, 4)[1],
        "rerun_cpu_fraction": _spread(cpu_fractions, 4)[0], "rerun_cpu_fraction_range": _spread(cpu_fractions, 4)[1],
        "cache_hits": summary["stats"].get("cache_hits"), "target": "re-run <= 5 % of the first run",
    }


def cached_rerun(quick: bool = False, repeats: int = 3) -> dict:
    """Row 3 alone, in a folder of its own (the inputs written first, as the full suite has them long before
    it gets to this row: :data:`INPUT_AGE_S` earlier)."""
    n, size = (4, 256) if quick else (20, 1024)
    with tempfile.TemporaryDirectory(prefix="bakekit-bench-rerun-") as tmp:
        folder = Path(tmp)
        env = child_env(PYTHONPYCACHEPREFIX=str(folder / "pycache"))
        _heights(folder, n, size)
        one = _recipe(folder, n, f"one{n}")
        _run(folder, one, env, "--jobs", "1")  # the outputs to compare with; also warms bytecode and page cache
        time.sleep(max(0.0, INPUT_AGE_S - (time.time() - (folder / "h0.png").stat().st_mtime)))
        return _rerun_row(folder, env, n, size, repeats)


INPUT_AGE_S = 3.0  # cached_rerun's inputs are at least this old when first hashed (the memo's margin is 2 s)


# ---------------------------------------------------------------------------------------------------
# A cluster that is up before the run (row 2, long-lived)
# ---------------------------------------------------------------------------------------------------
class long_lived_cluster:  # noqa: N801 - used as a context manager, like open()
    """``with long_lived_cluster(folder, env) as address:`` a scheduler and ``workers`` worker processes
    started as the README starts a real cluster (``dask scheduler``; ``dask worker --nworkers 1 --nthreads 1``
    per machine, here all on this one), all stopped again at the end (only the processes started here)."""

    def __init__(self, folder: Path, env: dict, workers: int = 2, timeout: float = 60.0):
        self.folder, self.env, self.workers, self.timeout = folder, env, workers, timeout
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> str:
        import distributed

        info = self.folder / "scheduler.json"
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": self.env, "cwd": self.folder}
        try:
            self.procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", "0",
                                                "--no-dashboard", "--scheduler-file", str(info)], **quiet))
            deadline = time.monotonic() + self.timeout
            while not info.is_file() or not info.read_text().strip():
                if time.monotonic() > deadline or self.procs[0].poll() is not None:
                    raise RuntimeError("dask scheduler did not start")
                time.sleep(0.05)
            time.sleep(0.1)  # the file is written whole, but give it its moment
            address = json.loads(info.read_text())["address"]
            for _ in range(self.workers):
                self.procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                                    "--nworkers", "1", "--nthreads", "1", "--no-dashboard"], **quiet))
            with distributed.Client(address, timeout=self.timeout, set_as_default=False) as client:
                client.wait_for_workers(self.workers, timeout=self.timeout)
            return address
        except BaseException:
            self.__exit__()
            raise

    def __exit__(self, *exc) -> None:
        import signal

        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)  # dask's own clean stop (a worker's nanny stops its worker)
        for proc in reversed(self.procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _long_lived_row(big: Path, env: dict, n: int, size: int, repeats: int) -> dict:
    """Row 2, long-lived: ``n`` entries on a running 2-worker cluster (``--cluster tcp://...``) against
    ``--jobs 1``, in the same repeats."""
    import distributed

    recipes = {name: _recipe(big, n, f"{name}{n}") for name in ("one", "tcp")}
    ones, tcps, phases, one_phase, starts, one_cpu, client_cpu, workers_cpu = [], [], [], [], [], [], [], []
    with long_lived_cluster(big, env) as address, \
            distributed.Client(address, timeout=60, set_as_default=False) as watcher:
        _run(big, recipes["tcp"], env, "--cluster", address)  # warm: the workers import bakekit once, as a farm's have
        for _ in range(repeats):
            one, s_one = _run(big, recipes["one"], env, "--jobs", "1", cpu=one_cpu)
            before = watcher.run(time.process_time)
            wall, s_tcp = _run(big, recipes["tcp"], env, "--cluster", address, cpu=client_cpu)
            after = watcher.run(time.process_time)
            workers_cpu.append(sum(after[w] - before[w] for w in before if w in after))
            ones.append(one)
            tcps.append(wall)
            phases.append(_phase(s_tcp))
            one_phase.append(s_one["timings"]["total"])
            starts.append(wall - _phase(s_tcp))  # the client's own time: all but the run phase
    speedups = [o / t for o, t in zip(ones, tcps)]
    return {
        "suite": "cluster", "method": f"{n} x {size}² on a running cluster (tcp://, 2 workers)", "size": size,
        "compute_s": _spread(tcps)[0], "encode_s": None, "mpix": n * size ** 2 / 1e6,
        "error": float(_differ(big, f"one{n}", f"tcp{n}", n)), "error_unit": "outputs differing from --jobs 1",
        "jobs1_s": _spread(ones)[0], "client_own_s": _spread(starts)[0],
        "speedup": _spread(speedups)[0], "speedup_range": _spread(speedups)[1],
        "bake_phase_speedup": round(statistics.median(o / p for o, p in zip(one_phase, phases)), 3),
        "bake_phase_speedup_range": _spread([o / p for o, p in zip(one_phase, phases)])[1],
        "jobs1_cpu_s": _spread(one_cpu)[0], "client_cpu_s": _spread(client_cpu)[0],
        "workers_cpu_s": _spread(workers_cpu)[0],
        "target": "speed-up >= 1.7x",
    }
