"""``bakekit run --cluster`` and ``--cache``: overhead per entry, speed-up, and a cached re-run.

Three jobs, each run whole-process in the same session (so the ratios compare like with like):

* 200 small bakes (64² normal maps) with ``--jobs 1`` and on ``--cluster local:2``: the cluster's overhead
  per entry beyond the bake = (cluster wall − cluster start − the bakes' own run time / workers) / entries;
* 20 bakes of 1024² height maps, ``--jobs 1`` against ``--cluster local:2`` (target ≥ 1.7× faster);
* the same 20-entry recipe re-run unchanged with ``--cache`` (target ≤ 5 % of the first run's time).

Every row also says whether the outputs are byte-identical to ``--jobs 1`` (error = outputs that differ).
Needs the ``cluster`` extra; without it the suite returns no rows and says how to install it.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bakekit.io.images import write_image

ENTRY = '[[bake]]\ncommand = "normal"\ninput = "h{i}.png"\noutput = "{out}/n{i}.png"\nstrength = {s}\n\n'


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


def _run(folder: Path, recipe: Path, *args) -> tuple[float, dict]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "bakekit_cli", "run", recipe.name, "--json", *map(str, args)],
                          cwd=folder, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"bakekit run {' '.join(map(str, args))} failed: {proc.stderr.strip()}")
    return elapsed, json.loads(proc.stdout)


def _differ(folder: Path, a: str, b: str, n: int) -> int:
    return sum((folder / a / f"n{i}.png").read_bytes() != (folder / b / f"n{i}.png").read_bytes() for i in range(n))


def _cluster_start() -> float:
    """Seconds to start and stop a 2-worker process LocalCluster (what ``local:2`` pays once per run)."""
    code = ("import time, logging, warnings; warnings.simplefilter('ignore'); t = time.perf_counter();"
            "from distributed import LocalCluster, Client\n"
            "if __name__ == '__main__':\n"
            " c = LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, "
            "silence_logs=logging.CRITICAL); cl = Client(c); cl.close(); c.close(); print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp, "start.py")
        script.write_text(code)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, str(script)], capture_output=True, check=True)
        return time.perf_counter() - t0


def run(quick: bool = False) -> list[dict]:
    try:
        import distributed  # noqa: F401
    except ImportError:
        print("bench cluster: skipped (pip install 'bakekit[cluster]')", file=sys.stderr)
        return []
    small_n, big_n, big_size = (20, 4, 256) if quick else (200, 20, 1024)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bakekit-bench-cluster-") as tmp:
        folder = Path(tmp)
        _heights(folder, small_n, 64)
        one, s_one = _run(folder, _recipe(folder, small_n, "one"), "--jobs", "1")
        start = _cluster_start()
        wall, s_cl = _run(folder, _recipe(folder, small_n, "cl"), "--cluster", "local:2")
        ran = sum(e.get("run_seconds", 0.0) for e in s_cl["entries"])
        overhead = max(0.0, (wall - start - ran / 2) / small_n)
        rows.append({
            "suite": "cluster", "method": f"{small_n} x 64² on --cluster local:2", "size": 64,
            "compute_s": round(wall, 4), "encode_s": None, "mpix": small_n * 64 * 64 / 1e6,
            "error": float(_differ(folder, "one", "cl", small_n)), "error_unit": "outputs differing from --jobs 1",
            "jobs1_s": round(one, 4), "cluster_start_s": round(start, 4),
            "overhead_ms_per_entry": round(1e3 * overhead, 2), "target": "overhead <= 10 ms per entry",
        })
        big = folder / "big"
        big.mkdir()
        _heights(big, big_n, big_size)
        one, _ = _run(big, _recipe(big, big_n, "one"), "--jobs", "1")
        wall, _ = _run(big, _recipe(big, big_n, "cl"), "--cluster", "local:2")
        rows.append({
            "suite": "cluster", "method": f"{big_n} x {big_size}² on --cluster local:2", "size": big_size,
            "compute_s": round(wall, 4), "encode_s": None, "mpix": big_n * big_size ** 2 / 1e6,
            "error": float(_differ(big, "one", "cl", big_n)), "error_unit": "outputs differing from --jobs 1",
            "jobs1_s": round(one, 4), "speedup": round(one / wall, 3), "target": "speed-up >= 1.7x",
        })
        recipe = _recipe(big, big_n, "cached")
        first, _ = _run(big, recipe, "--jobs", "1", "--cache", big / "cache")
        again, summary = _run(big, recipe, "--jobs", "1", "--cache", big / "cache")
        rows.append({
            "suite": "cluster", "method": f"{big_n} x {big_size}² re-run with --cache", "size": big_size,
            "compute_s": round(again, 4), "encode_s": None, "mpix": big_n * big_size ** 2 / 1e6,
            "error": float(_differ(big, "one", "cached", big_n)), "error_unit": "outputs differing from --jobs 1",
            "first_run_s": round(first, 4), "rerun_fraction": round(again / first, 4),
            "cache_hits": summary["stats"].get("cache_hits"), "target": "re-run <= 5 % of the first run",
        })
    return rows
