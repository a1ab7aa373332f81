"""Benchmark rows for ``bakekit cubemap``: each filter's error against an analytic environment, and its time.

Rows (see ``cli/bench/__init__.py`` for the shared keys):

* ``filter:<name>``: a panorama of an analytic environment resampled to six faces; ``error`` is the largest
  absolute difference from the environment evaluated at each face texel's centre direction (or, for
  ``area``, from the texel's solid-angle mean) on a ripple-free smooth environment.
* ``grid:cmft-i/N`` and ``grid:py360-i/(N-1)``: the same bilinear resampling on the texel grids those tools
  use (a half-texel shift; an edge-inclusive grid), against the true texel-centre values: what following
  Table 8.19 exactly buys.
* ``target:latlong4096-faces1024``: the whole process in a subprocess (``bakekit cubemap`` on a generated
  4096 x 2048 float EXR, six 1024^2 half EXR faces, bilinear); target <= 1.0 s.
* ``item5:run<k>`` and ``target:item5 ...`` (issue 11, item 5): the same job through ``bakekit cubemap`` and
  through py360convert + OpenImageIO (:data:`PEER_SCRIPT`), both whole processes on the same file, alternating,
  five runs: wall and CPU seconds of each, ratio bakekit / peer per run (target <= 0.5), then the ranges.
  ``python -m bakekit_cli.bench.cubemap [RUNS]`` runs this comparison alone.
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
from bakekit.errors import BakeError

SUITE = "cubemap"


def analytic_environment(d):
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.stack([1 + 0.5 * np.sin(3 * d[..., 0]) * d[..., 1], 1 + 0.5 * d[..., 1] ** 3 + 0.2 * d[..., 2],
                     1 + 0.4 * np.cos(4 * d[..., 2]) + 0.2 * d[..., 0] ** 2], -1).astype(np.float32)


def analytic_panorama(h, w):
    from bakekit.conventions import latlong_to_direction

    xf = (np.arange(w) + 0.5) / w
    yf = (np.arange(h) + 0.5) / h
    return analytic_environment(latlong_to_direction(xf[None, :], yf[:, None]))


def analytic_faces(n):
    from bakekit.conventions import face_directions

    return np.stack([analytic_environment(face_directions(k, n)) for k in range(6)])


def _texel_means(n, k=8):
    """The solid-angle mean of the environment over each face texel: a k x k grid of sub-texel points, each
    weighted by the solid angle its patch subtends, ``dA / (1 + s^2 + t^2)^(3/2)`` on the unit-distance face."""
    from bakekit.conventions import cube_face_direction

    sub = (np.arange(n * k, dtype=np.float64) + 0.5) / (n * k) * 2.0 - 1.0  # sub-texel centres in [-1, 1]
    s, t = sub[None, :], sub[:, None]
    weight = (1.0 + s * s + t * t) ** -1.5
    means = []
    for face in range(6):
        values = analytic_environment(cube_face_direction(face, s + 0 * t, t + 0 * s)).astype(np.float64) * weight[..., None]
        total = values.reshape(n, k, n, k, 3).sum(axis=(1, 3))
        means.append(total / weight.reshape(n, k, n, k).sum(axis=(1, 3))[..., None])
    return np.stack(means).astype(np.float32)


def _row(method, size, compute_s, encode_s, mpix, error, unit="max abs error (radiance ~1)", **extra):
    return {"suite": SUITE, "method": method, "size": int(size), "compute_s": compute_s, "encode_s": encode_s,
            "mpix": mpix, "error": float(error), "error_unit": unit, **extra}


def _filter_rows(h, w, n):
    from bakekit.cubemap import Environment, environment_to_faces

    pano = analytic_panorama(h, w)
    env = Environment("latlong", pano)
    env.padded()
    truth = analytic_faces(n)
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
    from bakekit.conventions import cube_face_direction

    for name, grid in (("grid:cmft-i/N", lambda i: i / n), ("grid:py360-i/(N-1)", lambda i: i / max(1, n - 1))):
        t = time.perf_counter()
        st = grid(np.arange(n, dtype=np.float64)) * 2 - 1
        faces = np.stack([env.sample(cube_face_direction(k, st[None, :], st[:, None]), "bilinear") for k in range(6)])
        dt = time.perf_counter() - t
        rows.append(_row(name, n, round(dt, 4), None, 6 * n * n / 1e6, np.abs(faces - truth).max(), source=f"{w}x{h}"))
    return rows


def _target_latlong(quick):
    from bakekit.io.images import write_image

    h, w, n = (256, 512, 128) if quick else (2048, 4096, 1024)
    with tempfile.TemporaryDirectory(prefix="bakekit-bench-cube-") as tmp:
        src = os.path.join(tmp, "pano.exr")
        write_image(src, analytic_panorama(h, w), depth="float")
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
        from bakekit.bakes.cubemap import read_cube

        err = np.abs(read_cube(out) - analytic_faces(n)).max()
    # the faces are resampled and written by the same tasks (two threads), so "write" holds the resampling
    # too: compute_s is the thread-seconds of resampling, encode_s the wall time of the overlapped step
    return _row("target:latlong4096-faces1024" if not quick else "target:latlong512-faces128", n,
                round(timings.get("compute", 0.0) + timings.get("compute_in_write", 0.0), 4),
                round(timings.get("write", 0.0), 4), 6 * n * n / 1e6, err,
                wall_s=round(wall, 3), read_s=timings.get("read"), target_s=1.0 if not quick else None,
                note="whole process in a subprocess; compute overlaps write")


# The peer of the item 5, a whole process of its own that imports nothing of bakekit: OpenImageIO reads
# the panorama, py360convert.e2c resamples it bilinearly (through OpenCV's remap when OpenCV is installed, as
# the bench-peers extra does), OpenImageIO writes six half-float ZIP EXR faces, each call checked.
PEER_SCRIPT = r"""
import os, sys
import numpy as np
import OpenImageIO as oiio
import py360convert
src, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
inp = oiio.ImageInput.open(src)
if inp is None:
    sys.exit("cannot open " + src + ": " + oiio.geterror())
pano = inp.read_image(0, 0, 0, 3, "float")
inp.close()
if pano is None:
    sys.exit("cannot read " + src)
faces = py360convert.e2c(pano, face_w=n, mode="bilinear", cube_format="list")
os.makedirs(out, exist_ok=True)
for k, face in enumerate(faces):
    path = os.path.join(out, "face%d.exr" % k)
    spec = oiio.ImageSpec(n, n, 3, "half")
    spec.attribute("compression", "zip")
    o = oiio.ImageOutput.create(path)
    if o is None or not o.open(path, spec) or not o.write_image(face.astype(np.float16)) or not o.close():
        sys.exit("cannot write " + path + ": " + oiio.geterror())
"""
ITEM5_METHOD = "target:item5 bakekit / (py360convert + OpenImageIO)"
ITEM5_TARGET = 0.5


def _timed_child(cmd: list[str]) -> tuple[float, float]:
    """Run ``cmd`` to completion; its wall seconds and CPU seconds (user + system, the child and every
    process it waited for, from ``getrusage(RUSAGE_CHILDREN)``)."""
    from .harness import child_cpu_seconds, child_env

    before = child_cpu_seconds()
    t = time.perf_counter()
    # both sides as installed copies run: with their .pyc files
    proc = subprocess.run(cmd, capture_output=True, text=True, env=child_env())
    wall = time.perf_counter() - t
    cpu = child_cpu_seconds() - before
    if proc.returncode != 0:
        raise BakeError(f"{' '.join(cmd[:3])} ... failed: {proc.stderr.strip()[-400:]}")
    return wall, cpu


def _exr_faces_kind(folder: str) -> set:
    """(width, height, pixel type, compression) of every EXR in ``folder``, to check both sides wrote alike."""
    import OpenImageIO as oiio

    kinds = set()
    for name in sorted(os.listdir(folder)):
        if name.endswith(".exr"):
            inp = oiio.ImageInput.open(os.path.join(folder, name))
            spec = inp.spec()
            kinds.add((spec.width, spec.height, str(spec.format), spec.get_string_attribute("compression")))
            inp.close()
    return kinds


def item5_rows(quick: bool = False, runs: int | None = None) -> list[dict]:
    """Issue 11 item 5: a 4096 x 2048 float panorama (one EXR file, ZIP) to six 1024^2 half-float ZIP EXR faces,
    bilinear, ``bakekit cubemap`` against py360convert + OpenImageIO, both whole processes, alternating which
    goes first, ``runs`` times (5; 2 when quick, at 512 x 256 -> 128^2). One row per run: both wall times,
    ``ratio`` = bakekit / peer (target <= 0.5), and the same for CPU seconds (user + system); then one row with
    the ranges. Both sides' faces are checked to be the same size, pixel type and compression."""
    try:
        import py360convert  # noqa: F401
    except ImportError:
        return [{"suite": SUITE, "method": ITEM5_METHOD, "size": None, "compute_s": None, "encode_s": None,
                 "mpix": None, "error": None, "error_unit": None,
                 "skipped": "py360convert not installed: pip install 'bakekit[bench-peers]'"}]
    from bakekit.io.images import write_image

    from .peers import _best_match_error

    h, w, n = (256, 512, 128) if quick else (2048, 4096, 1024)
    runs = runs or (2 if quick else 5)
    exe = os.path.join(os.path.dirname(sys.executable), "bakekit")
    ours_cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "bakekit_cli.main"]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bakekit-bench-item5-") as tmp:
        src = os.path.join(tmp, "pano.exr")
        write_image(src, analytic_panorama(h, w), depth="float", compression="zip")
        for k in range(runs):
            ours_out, peer_out = os.path.join(tmp, f"ours{k}"), os.path.join(tmp, f"peer{k}")
            ours = ours_cmd + ["cubemap", src, "-o", ours_out, "--from", "latlong", "--size", str(n),
                               "--filter", "bilinear", "--depth", "half", "--compression", "zip"]
            peer = [sys.executable, "-c", PEER_SCRIPT, src, peer_out, str(n)]
            if k % 2 == 0:
                ours_t, peer_t = _timed_child(ours), _timed_child(peer)
            else:
                peer_t, ours_t = _timed_child(peer), _timed_child(ours)
            if k == 0:
                kinds = _exr_faces_kind(ours_out) | _exr_faces_kind(peer_out)
                if len(kinds) != 1:
                    raise BakeError(f"item 5: the two sides wrote different faces: {sorted(kinds)}")
                from bakekit.bakes.cubemap import read_cube
                from bakekit.io.images import read_image

                truth = analytic_faces(n)
                error = float(np.abs(read_cube(ours_out) - truth).max())
                peer_faces = np.stack([read_image(os.path.join(peer_out, f"face{f}.exr")).pixels for f in range(6)])
                peer_error = _best_match_error(peer_faces, truth)
            ratio, cpu_ratio = ours_t[0] / peer_t[0], ours_t[1] / peer_t[1]
            rows.append({"suite": SUITE, "method": f"item5:run{k + 1}", "size": n, "compute_s": None,
                         "encode_s": None, "mpix": 6 * n * n / 1e6, "error": error,
                         "error_unit": "max abs error (radiance ~1)", "whole_process_s": round(ours_t[0], 3),
                         "bakekit_s": round(ours_t[0], 3), "peer_s": round(peer_t[0], 3), "ratio": round(ratio, 3),
                         "bakekit_cpu_s": round(ours_t[1], 3), "peer_cpu_s": round(peer_t[1], 3),
                         "cpu_ratio": round(cpu_ratio, 3), "peer_error": peer_error,
                         "summary": f"bakekit {ours_t[0]:.2f} s, peer {peer_t[0]:.2f} s, ratio {ratio:.2f} (wall); "
                                    f"CPU {ours_t[1]:.2f} s against {peer_t[1]:.2f} s, ratio {cpu_ratio:.2f}"})
    walls = [r["ratio"] for r in rows]
    cpus = [r["cpu_ratio"] for r in rows]
    met = max(walls) <= ITEM5_TARGET
    rows.append({"suite": SUITE, "method": ITEM5_METHOD, "size": n, "compute_s": None, "encode_s": None,
                 "mpix": 6 * n * n / 1e6, "error": error, "error_unit": "max abs error (radiance ~1)",
                 "ratio_min": min(walls), "ratio_max": max(walls), "cpu_ratio_min": min(cpus),
                 "cpu_ratio_max": max(cpus), "target": ITEM5_TARGET, "met": met,
                 "cpu_met": max(cpus) <= ITEM5_TARGET, "peer_error": peer_error,
                 "summary": f"{w}x{h} float EXR -> 6 x {n}^2 half ZIP EXR, whole processes, {runs} alternating runs: "
                            f"bakekit / peer {min(walls):.2f}-{max(walls):.2f} wall, {min(cpus):.2f}-{max(cpus):.2f} "
                            f"CPU (target <= {ITEM5_TARGET}: {'met' if met else 'NOT met'} on every run's wall time, "
                            f"{'met' if max(cpus) <= ITEM5_TARGET else 'NOT met'} on every run's CPU time)",
                 "note": "peer: OpenImageIO read, py360convert.e2c bilinear (OpenCV remap), OpenImageIO write, "
                         "same input file, same face size, pixel type and compression (checked)"})
    return rows


def _target_scene(quick):
    from bakekit.scene import benchmark_scene, capture_faces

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
    rows.extend(item5_rows(quick))
    try:
        rows.append(_target_scene(quick))
    except ImportError:  # scene capture not available
        pass
    return rows


# --------------------------------------------------------------------------------------------------
# The stability atlas: each filter against the output/source resolution ratio
# --------------------------------------------------------------------------------------------------
# cubemap has no radiance tolerance yet: 1 % of a radiance of about 1 is the bench's choice
ATLAS_TOLERANCE = 0.01
DETAIL = 20.0  # radians^-1: the detail's frequency, resolved by the source panorama (~8 texels a period)


def detailed_environment(d):
    """:func:`analytic_environment` plus detail, ``0.25 sin(20 x) cos(20 z)``: what a minifying filter
    must average away rather than alias."""
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    detail = 0.25 * np.sin(DETAIL * d[..., 0]) * np.cos(DETAIL * d[..., 2])
    return (analytic_environment(d) + detail[..., None]).astype(np.float32)


def face_texel_means(env, n, k):
    """The solid-angle mean of ``env`` over each face texel, from k x k weighted sub-texel points."""
    from bakekit.conventions import cube_face_direction

    sub = (np.arange(n * k, dtype=np.float64) + 0.5) / (n * k) * 2.0 - 1.0
    s, t = np.broadcast_arrays(sub[None, :], sub[:, None])
    weight = (1.0 + s * s + t * t) ** -1.5
    wsum = weight.reshape(n, k, n, k).sum(axis=(1, 3))[..., None]
    return np.stack([(env(cube_face_direction(face, s, t)).astype(np.float64) * weight[..., None])
                     .reshape(n, k, n, k, 3).sum(axis=(1, 3)) / wsum for face in range(6)])


def atlas(quick: bool = False) -> list[dict]:
    """Mean abs error of each filter against the face texels' solid-angle means, against the ratio of the
    output's resolution to the source's (face size over a quarter of the panorama's width)."""
    from bakekit.conventions import latlong_to_direction
    from bakekit.cubemap import FILTERS, Environment, environment_to_faces

    from .atlas import curve

    h, w = (128, 256) if quick else (512, 1024)
    xf, yf = (np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h
    env = Environment("latlong", detailed_environment(latlong_to_direction(xf[None, :], yf[:, None])))
    native = w // 4
    ratios = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1, 2) if quick else (1 / 32, 1 / 16, 1 / 8, 1 / 4, 1 / 2, 1, 2)
    sizes = [max(2, int(round(native * r))) for r in ratios]
    truths = [face_texel_means(detailed_environment, n, max(4, int(np.ceil(2 * native / n)))) for n in sizes]
    curves = []
    for f in FILTERS:
        errs = [float(np.abs(environment_to_faces(env, n, f) - truth).mean()) for n, truth in zip(sizes, truths)]
        curves.append(curve("cube-map filters vs output/source resolution", "cubemap", f"filter:{f}",
                            "face size / (panorama width / 4)", [n / native for n in sizes], errs,
                            "mean abs error vs texel solid-angle mean", ATLAS_TOLERANCE,
                            tolerance_source="bench choice (cubemap has no radiance tolerance yet)",
                            note=f"{w}x{h} panorama of a smooth environment with detail at {DETAIL:g} rad^-1; "
                                 "below 1 the faces minify (point filters alias), above 1 they magnify"))
    return curves


if __name__ == "__main__":  # python -m bakekit_cli.bench.cubemap [RUNS] [--quick]: issue 11 item 5 alone
    import json

    quick = "--quick" in sys.argv
    counts = [int(a) for a in sys.argv[1:] if a.isdigit()]
    for row in item5_rows(quick=quick, runs=counts[0] if counts else None):
        print(row.get("summary") or row.get("skipped"))
        if "--json" in sys.argv:
            print(json.dumps(row))
