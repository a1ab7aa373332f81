"""Benchmark rows for ``bakekit cubemap``: each filter's error against an analytic environment, and its time.

Rows (see ``bakekit/bench/__init__.py`` for the shared keys):

* ``filter:<name>``: a panorama of an analytic environment resampled to six faces; ``error`` is the largest
  absolute difference from the environment evaluated at each face texel's centre direction (or, for
  ``area``, from the texel's solid-angle mean) on a ripple-free smooth environment.
* ``grid:cmft-i/N`` and ``grid:py360-i/(N-1)``: the same bilinear resampling on the texel grids those tools
  use (a half-texel shift; an edge-inclusive grid), against the true texel-centre values: what following
  Table 8.19 exactly buys.
* ``target:latlong4096-faces1024``: the whole process in a subprocess (``bakekit cubemap`` on a generated
  4096 x 2048 float EXR, six 1024^2 half EXR faces, bilinear); target <= 1.0 s.
* ``target:scene100k-faces512``: scene capture of a ~100k-triangle scene to six 512^2 faces; target <= 2 s.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from ..errors import BakeError

SUITE = "cubemap"


def _env(d):
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.stack([1 + 0.5 * np.sin(3 * d[..., 0]) * d[..., 1], 1 + 0.5 * d[..., 1] ** 3 + 0.2 * d[..., 2],
                     1 + 0.4 * np.cos(4 * d[..., 2]) + 0.2 * d[..., 0] ** 2], -1).astype(np.float32)


def _pano(h, w):
    from ..conventions import latlong_to_direction

    xf = (np.arange(w) + 0.5) / w
    yf = (np.arange(h) + 0.5) / h
    return _env(latlong_to_direction(xf[None, :], yf[:, None]))


def _truth(n):
    from ..conventions import face_directions

    return np.stack([_env(face_directions(k, n)) for k in range(6)])


def _texel_means(n, k=8):
    """The solid-angle mean of the environment over each face texel (k x k weighted samples)."""
    from ..cubemap import _face_grid, _subsample_offsets

    off = _subsample_offsets(k)
    means = []
    for face in range(6):
        d, wgt = _face_grid(face, n, slice(0, n), off)
        means.append(np.einsum("rwkc,rwk->rwc", _env(d), wgt) / wgt.sum(-1)[..., None])
    return np.stack(means).astype(np.float32)


def _row(method, size, compute_s, encode_s, mpix, error, unit="max abs error (radiance ~1)", **extra):
    return {"suite": SUITE, "method": method, "size": int(size), "compute_s": compute_s, "encode_s": encode_s,
            "mpix": mpix, "error": float(error), "error_unit": unit, **extra}


def _filter_rows(h, w, n):
    from ..cubemap import Environment, environment_to_faces

    pano = _pano(h, w)
    env = Environment("latlong", pano)
    env.padded()
    truth = _truth(n)
    mean = _texel_means(n)
    rows = []
    for f in ("nearest", "bilinear", "bicubic", "area"):
        t = time.perf_counter()
        faces = environment_to_faces(env, n, f)
        dt = time.perf_counter() - t
        rows.append(_row(f"filter:{f}", n, round(dt, 4), None, 6 * n * n / 1e6,
                         np.abs(faces - (mean if f == "area" else truth)).max(), source=f"{w}x{h}",
                         truth="texel solid-angle mean" if f == "area" else "texel-centre value"))
    # the grids other tools sample on, resampled bilinearly, against the texel-centre truth
    from ..conventions import cube_face_direction

    for name, grid in (("grid:cmft-i/N", lambda i: i / n), ("grid:py360-i/(N-1)", lambda i: i / max(1, n - 1))):
        t = time.perf_counter()
        st = grid(np.arange(n, dtype=np.float64)) * 2 - 1
        faces = np.stack([env.sample(cube_face_direction(k, st[None, :], st[:, None]), "bilinear") for k in range(6)])
        dt = time.perf_counter() - t
        rows.append(_row(name, n, round(dt, 4), None, 6 * n * n / 1e6, np.abs(faces - truth).max(), source=f"{w}x{h}"))
    return rows


def _target_latlong(quick):
    from ..io.images import write_image

    h, w, n = (256, 512, 128) if quick else (2048, 4096, 1024)
    with tempfile.TemporaryDirectory(prefix="bakekit-bench-cube-") as tmp:
        src = os.path.join(tmp, "pano.exr")
        write_image(src, _pano(h, w), depth="float")
        out = os.path.join(tmp, "faces")
        exe = os.path.join(os.path.dirname(sys.executable), "bakekit")
        cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "bakekit_cli.main"]
        t = time.perf_counter()
        proc = subprocess.run(cmd + ["cubemap", src, "-o", out, "--size", str(n), "--filter", "bilinear", "--json",
                                     "--depth", "half"], capture_output=True, text=True)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            raise BakeError(f"bakekit cubemap failed: {proc.stderr.strip()}")
        import json

        timings = json.loads(proc.stdout)["timings"]
        from ..bakes.cubemap import read_cube

        err = np.abs(read_cube(out) - _truth(n)).max()
    # the faces are resampled and written by the same tasks (two threads), so "write" holds the resampling
    # too: compute_s is the thread-seconds of resampling, encode_s the wall time of the overlapped step
    return _row("target:latlong4096-faces1024" if not quick else "target:latlong512-faces128", n,
                round(timings.get("compute", 0.0) + timings.get("compute_in_write", 0.0), 4),
                round(timings.get("write", 0.0), 4), 6 * n * n / 1e6, err,
                wall_s=round(wall, 3), read_s=timings.get("read"), target_s=1.0 if not quick else None,
                note="whole process in a subprocess; compute overlaps write")


def _target_scene(quick):
    from ..scene import benchmark_scene, capture_faces

    n = 64 if quick else 512
    scene = benchmark_scene(20_000 if quick else 100_000)
    t = time.perf_counter()
    faces = capture_faces(scene, (0.0, 0.0, 0.0), n)
    dt = time.perf_counter() - t
    return _row("target:scene100k-faces512" if not quick else "target:scene20k-faces64", n, round(dt, 4), None,
                6 * n * n / 1e6, 0.0 if np.isfinite(faces).all() else math.nan, unit="NaN count (0 = clean)",
                triangles=scene.triangles, target_s=2.0 if not quick else None)


def run(quick: bool = False) -> list[dict]:
    rows = _filter_rows(128, 256, 32) if quick else _filter_rows(1024, 2048, 256)
    rows.append(_target_latlong(quick))
    try:
        rows.append(_target_scene(quick))
    except ImportError:  # scene capture not available
        pass
    return rows
