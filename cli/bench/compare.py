"""Benchmark of ``bakekit compare`` (whole process, as CI runs it) and of ``bakekit run`` against one-by-one.

compare rows: two normal maps (or images) of ``size``^2 written once, then ``bakekit compare A B --json``
timed as a fresh process (reading both files dominates). The error is how far compare's float32
figures sit from a float64 reference computed here on the same decoded values (so it measures
compare's own arithmetic, not the maps): ``|mean_compare - mean_float64|`` in degrees for normal maps,
the relative RMSE difference for images.

run rows: ``n`` small normal bakes as one recipe with ``--jobs 1`` and ``--jobs 2``, against the same
bakes as ``n`` separate ``bakekit normal`` processes; ``error`` is the number of outputs whose bytes
differ from the one-by-one bakes (0 expected), ``ratio`` the run time over the one-by-one time.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bakekit.encode import encode_vectors
from bakekit.io.images import read_image, write_image
from .harness import whole_process  # wall time and the child's own peak memory (VmHWM)

def _normals(size: int, seed: int, noise: float = 0.0, tilt_deg: float = 0.0) -> np.ndarray:
    """A smooth tangent-space normal field ``(size, size, 3) float32`` (a sum of sinusoid bumps), optionally
    tilted about x and jittered by ``noise`` (a re-bake that moved a little)."""
    rng = np.random.default_rng(seed)
    x = (np.arange(size, dtype=np.float32) + 0.5) / size
    gx = 0.35 * np.cos(2 * np.pi * 7 * x)[None, :] + 0.15 * np.cos(2 * np.pi * 23 * x)[None, :]
    gy = 0.30 * np.cos(2 * np.pi * 5 * x)[:, None] + 0.10 * np.sin(2 * np.pi * 31 * x)[:, None]
    n = np.empty((size, size, 3), dtype=np.float32)
    n[..., 0] = -gx
    n[..., 1] = -gy
    n[..., 2] = 1.0
    if tilt_deg:
        t = math.radians(tilt_deg)
        y, z = n[..., 1].copy(), n[..., 2].copy()
        n[..., 1] = math.cos(t) * y - math.sin(t) * z
        n[..., 2] = math.sin(t) * y + math.cos(t) * z
    if noise:
        n += rng.normal(0.0, noise, size=n.shape).astype(np.float32)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n


def _reference_angles(path_a, path_b) -> np.ndarray:
    """float64 angles between the decoded maps, row block by row block (the reference compare is checked on)."""
    a = read_image(path_a, max_pixels=1 << 31).pixels
    b = read_image(path_b, max_pixels=1 << 31).pixels
    out = np.empty(a.shape[:2], dtype=np.float64)
    for r0 in range(0, a.shape[0], 256):
        va = 2.0 * a[r0:r0 + 256].astype(np.float64) - 1.0
        vb = 2.0 * b[r0:r0 + 256].astype(np.float64) - 1.0
        cross = np.linalg.norm(np.cross(va, vb), axis=-1)
        out[r0:r0 + 256] = np.degrees(np.arctan2(cross, np.sum(va * vb, axis=-1)))
    return out


def _compare_rows(size: int, folder: Path, repeats: int) -> list[dict]:
    rows = []
    cases = [("normal 8-bit PNG", "png", "8"), ("normal 16-bit PNG", "png", "16"), ("normal half EXR", "exr", "half")]
    for method, ext, depth in cases:
        a, b = folder / f"a{depth}.{ext}", folder / f"b{depth}.{ext}"
        write_image(a, encode_vectors(_normals(size, 1)), depth=depth)
        write_image(b, encode_vectors(_normals(size, 2, noise=0.004, tilt_deg=0.3)), depth=depth)
        best, rss = math.inf, 0
        for _ in range(repeats):
            t, peak, summary = whole_process(["compare", a, b, "--kind", "normal"], summary=True)
            best, rss = min(best, t), max(rss, peak)
        ref = _reference_angles(a, b)
        rows.append({
            "suite": "compare", "method": method, "size": size, "note": "encode_s: decoding both files",
            "compute_s": summary["timings"].get("compute"), "encode_s": summary["timings"].get("read"),
            "whole_process_s": round(best, 4), "peak_rss_mb": round(rss / 2**20, 1),
            "mpix": size * size / 1e6,
            "error": abs(summary["stats"]["mean_deg"] - float(ref.mean())),
            "error_unit": "deg, |mean angle - float64 reference|",
            "p95_error_deg": abs(summary["stats"]["p95_deg"] - float(np.percentile(ref, 95))),
            "max_error_deg": abs(summary["stats"]["max_deg"] - float(ref.max())),
            "mean_deg": summary["stats"]["mean_deg"],
            "target": "whole process <= 1 s at 4096^2 (8-bit PNG)" if depth == "8" else None,
        })
        del ref
    # an image comparison (8-bit colour): RMSE against float64
    a, b = folder / "ia.png", folder / "ib.png"
    rng = np.random.default_rng(5)
    base = (0.5 + 0.4 * _normals(size, 3)[..., [2, 0, 1]]).clip(0, 1)
    write_image(a, base)
    write_image(b, (base + rng.normal(0, 0.01, base.shape).astype(np.float32)).clip(0, 1))
    t, peak, summary = whole_process(["compare", a, b, "--kind", "image"], summary=True)
    pa = read_image(a, max_pixels=1 << 31).pixels.astype(np.float64)
    pb = read_image(b, max_pixels=1 << 31).pixels.astype(np.float64)
    rmse = math.sqrt(float(np.mean((pa - pb) ** 2)))
    rows.append({
        "suite": "compare", "method": "image 8-bit PNG", "size": size,
        "compute_s": summary["timings"].get("compute"), "encode_s": summary["timings"].get("read"),
        "whole_process_s": round(t, 4), "peak_rss_mb": round(peak / 2**20, 1), "mpix": size * size / 1e6,
        "error": abs(summary["stats"]["rmse"] - rmse) / rmse, "error_unit": "relative RMSE difference vs float64",
    })
    return rows


RECIPE_ENTRY = """
[[bake]]
command = "normal"
input = "h{i}.png"
output = "{out}/n{i}.png"
strength = {strength}
method = "{method}"
"""


def _run_rows(n: int, size: int, folder: Path) -> list[dict]:
    methods = ("central", "sobel", "scharr", "central4")
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    for i in range(n):
        h = 0.5 + 0.4 * np.sin(2 * np.pi * (3 + i % 5) * x) * np.cos(2 * np.pi * (2 + i % 3) * y)
        write_image(folder / f"h{i}.png", h.astype(np.float32), depth="16")
    args = [(i, 1 + i % 4, methods[i % len(methods)]) for i in range(n)]
    for out in ("one", "j1", "j2"):
        (folder / out).mkdir(exist_ok=True)
    env = dict(os.environ)
    # one by one: n separate processes, as a Makefile without bakekit run would do
    t0 = time.perf_counter()
    for i, strength, method in args:
        subprocess.run([sys.executable, "-m", "bakekit_cli", "normal", f"h{i}.png", "-o", f"one/n{i}.png",
                        "--strength", str(strength), "--method", method], cwd=folder, check=True, env=env,
                       capture_output=True)
    one_by_one = time.perf_counter() - t0
    rows = []
    for jobs in (1, 2):
        out = f"j{jobs}"
        text = "".join(RECIPE_ENTRY.format(i=i, out=out, strength=s, method=m) for i, s, m in args)
        (folder / f"r{jobs}.toml").write_text(text)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "bakekit_cli", "run", f"r{jobs}.toml", "--jobs", str(jobs)],
                       cwd=folder, check=True, env=env, capture_output=True)
        elapsed = time.perf_counter() - t0
        differ = sum((folder / out / f"n{i}.png").read_bytes() != (folder / "one" / f"n{i}.png").read_bytes()
                     for i in range(n))
        rows.append({
            "suite": "run", "method": f"recipe of {n} normal bakes, --jobs {jobs}", "size": size,
            "compute_s": round(elapsed, 4), "encode_s": None, "mpix": n * size * size / 1e6,
            "error": float(differ), "error_unit": "outputs whose bytes differ from one-by-one",
            "one_by_one_s": round(one_by_one, 4), "ratio": round(elapsed / one_by_one, 4),
            "target": "--jobs 2 <= 60 % of one-by-one" if jobs == 2 else None,
        })
    return rows


def run(quick: bool = False) -> list[dict]:
    """Rows for compare (4096^2, or 256^2 when ``quick``) and for run (20 bakes of 128^2, or 2 when quick)."""
    with tempfile.TemporaryDirectory(prefix="bakekit-bench-compare-") as tmp:
        folder = Path(tmp)
        rows = _compare_rows(256 if quick else 4096, folder, 1 if quick else 3)
        run_folder = folder / "run"
        run_folder.mkdir()
        rows += _run_rows(2 if quick else 20, 64 if quick else 128, run_folder)
    return rows
