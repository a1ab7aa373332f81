"""Benchmark rows for ``bakekit ibl``: every method and level against the brute-force sum, the LUT against a
high-node reference, the constant environment, SH, the whole process, and cmgen side by side when on PATH.

The environment (:func:`sun_environment`): a sky gradient, a ground, three coloured lobes and a sun of 500
times the sky covering 1.5 degrees, 512 x 256 float (``quick``: 128 x 64, faces 64). Rows:

* ``auto:level<k>`` / ``reference:level<k>``: the multi-resolution quadrature and the brute-force sum over
  every source texel, per level of the default (gltf) chain; ``error`` is the relative RMSE of luminance,
  sqrt(mean(((Y - Y_ref) / Y_ref)^2)) over the level's texels, against the reference (``rmse_over_rms``:
  sqrt(mean((Y - Y_ref)^2)) / sqrt(mean(Y_ref^2)), which the sun's texels dominate). Target: 1 % where
  r >= 0.3. ``auto:irradiance`` likewise (target 0.5 %).
* ``auto:cmgen-level<k>`` and ``cmgen:level<k>``: bakekit and cmgen (Filament's, 1024 samples) at cmgen's
  own levels (cmgen's roughness map, lod = r(2 - r), its 5 levels from 256 to 16), against the reference.
  cmgen's faces are matched to GL's Table 8.19 by the per-face flip that best matches its level 0.
* ``lut:dfg128`` (and ``lut:multiscatter128``): the LUT against the same quadrature with 1024 x 16 nodes;
  max absolute error (target 0.01).
* ``sh:radiance``: the SH from the 512 x 256 source against the SH of the same analytic environment
  rendered at 2048 x 1024; max difference / L00 (target 1 %).
* ``constant``: a constant environment through the whole chain; max relative deviation (target 0.2 %).
* ``target:latlong512-ibl256``: ``bakekit ibl`` in a subprocess, whole process, 256^2 chain + irradiance + SH
  + LUT; ``cmgen:whole-256`` the same input through ``cmgen -x`` (its 256^2 chain); target: bakekit <= 0.5x
  cmgen in the same run.
"""
from __future__ import annotations

import glob
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from bakekit.errors import BakeError

SUITE = "ibl"
SUN_DIRECTION = np.array([0.45, 0.55, 0.70]) / np.linalg.norm([0.45, 0.55, 0.70])


def sun_environment(width: int = 512, height: int = 256, sun_ratio: float = 500.0, sun_diameter_deg: float = 1.5,
                    supersample: int = 6) -> np.ndarray:
    """The bench's environment ``(H, W, 3) float32`` (OpenEXR lat-long), each texel the mean of ss x ss samples."""
    from bakekit.conventions import latlong_to_direction

    ss = supersample
    xs = (np.arange(width * ss) + 0.5) / (width * ss)
    out = np.zeros((height, width, 3))
    rows = max(1, 32 // ss) * ss
    sky_at_sun = np.mean(np.array([0.35, 0.55, 1.0]) * (0.4 + 0.6 * SUN_DIRECTION[1]))
    for r0 in range(0, height * ss, rows):
        ys = (np.arange(r0, min(height * ss, r0 + rows)) + 0.5) / (height * ss)
        d = latlong_to_direction(xs[None, :], ys[:, None])
        y = d[..., 1:2]
        sky = np.where(y > 0, np.array([0.35, 0.55, 1.0]) * (0.4 + 0.6 * y) + np.array([0.3, 0.25, 0.2]) * (1 - y) ** 4,
                       np.array([0.18, 0.14, 0.10]) * (0.6 + 0.4 * (-y)))
        for c, col, k in (((-0.7, 0.2, 0.68), (2.0, 0.4, 0.2), 40.0), ((0.5, -0.3, -0.81), (0.2, 1.5, 0.4), 25.0),
                          ((-0.2, 0.9, -0.4), (0.6, 0.3, 2.2), 60.0)):
            c = np.array(c) / np.linalg.norm(c)
            sky = sky + np.array(col) * np.exp(k * (d @ c - 1))[..., None]
        in_sun = (d @ SUN_DIRECTION) >= math.cos(math.radians(sun_diameter_deg / 2))
        sky = sky + in_sun[..., None] * (sun_ratio * sky_at_sun)
        h = sky.shape[0] // ss
        out[r0 // ss:r0 // ss + h] = sky.reshape(h, ss, width, ss, 3).mean(axis=(1, 3))
    return out.astype(np.float32)


def _row(method, size, compute_s, error, unit="relative RMSE of luminance vs brute force", **extra):
    return {"suite": SUITE, "method": method, "size": int(size), "compute_s": compute_s, "encode_s": None,
            "mpix": 6 * size * size / 1e6, "error": float(error), "error_unit": unit, **extra}


def _rel(a, b) -> float:
    from bakekit.ibl import luminance

    ya, yb = luminance(a), luminance(b)
    return float(np.sqrt(np.mean(((ya - yb) / np.maximum(yb, 1e-12)) ** 2)))


def _rms_ratio(a, b) -> float:
    """The other common measure: RMSE of luminance over the RMS of the reference's (dominated by the sun)."""
    from bakekit.ibl import relative_rmse

    return relative_rmse(a, b)


def _cpu_seconds(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _level_rows(env, base, size, quick):
    from bakekit import ibl

    src = ibl.source_texels(env)
    pyramid = ibl.build_pyramid(base)
    sizes = ibl.chain_sizes(size, 8 if not quick else 4)
    rough = ibl.level_roughness(len(sizes), "gltf")
    rows = []
    for k, (n, r) in enumerate(zip(sizes, rough)):
        if k == 0:
            continue
        kernel = ibl.ggx_kernel(r * r)
        fast, wall, cpu = _cpu_seconds(lambda: ibl.convolve_cube(pyramid, n, kernel))
        ref, rwall, rcpu = _cpu_seconds(lambda: ibl.convolve_reference(*src, n, kernel))
        rows.append(_row(f"auto:level{k}", n, round(wall, 4), _rel(fast, ref), roughness=round(float(r), 4),
                         rmse_over_rms=round(_rms_ratio(fast, ref), 6),
                         cpu_s=round(cpu, 3), target=0.01 if r >= 0.3 else None))
        rows.append(_row(f"reference:level{k}", n, round(rwall, 4), 0.0, roughness=round(float(r), 4),
                         cpu_s=round(rcpu, 3), source_texels=int(src[1].size)))
    n_irr = 32 if not quick else 8
    fast, wall, cpu = _cpu_seconds(lambda: ibl.irradiance_cube(base, n_irr, pyramid=pyramid))
    ref, rwall, _ = _cpu_seconds(lambda: ibl.irradiance_cube(None, n_irr, method="reference", source=src))
    rows.append(_row("auto:irradiance", n_irr, round(wall, 4), _rel(fast, ref), cpu_s=round(cpu, 3), target=0.005,
                     rmse_over_rms=round(_rms_ratio(fast, ref), 6)))
    rows.append(_row("reference:irradiance", n_irr, round(rwall, 4), 0.0))
    return rows, src, pyramid


def _cmgen_faces(folder, prefix):
    from bakekit.io.images import read_image

    return np.stack([read_image(os.path.join(folder, f"{prefix}{name}.exr")).pixels[..., :3]
                     for name in ("px", "nx", "py", "ny", "pz", "nz")])


_DIHEDRAL = [lambda f: f, lambda f: f[::-1], lambda f: f[:, ::-1], lambda f: f[::-1, ::-1],
             lambda f: f.transpose(1, 0, 2), lambda f: f.transpose(1, 0, 2)[::-1],
             lambda f: f.transpose(1, 0, 2)[:, ::-1], lambda f: f.transpose(1, 0, 2)[::-1, ::-1]]


def _match_orientation(cm0, ours0):
    """The face permutation (identity, X swapped or Z swapped) and per-face flip mapping cmgen's level 0 onto
    GL's Table 8.19 best (smallest mean relative difference)."""
    best = None
    for perm in ((0, 1, 2, 3, 4, 5), (1, 0, 2, 3, 4, 5), (0, 1, 2, 3, 5, 4)):
        flips, total = [], 0.0
        for f in range(6):
            errs = [float(np.mean(np.abs(t(cm0[perm[f]]) - ours0[f]) / (np.abs(ours0[f]) + 1e-3)))
                    for t in _DIHEDRAL]
            flips.append(int(np.argmin(errs)))
            total += min(errs)
        if best is None or total < best[0]:
            best = (total, perm, flips)
    return best[1], best[2]


def _cmgen_rows(src_path, env, base, src, pyramid, tmp):
    """cmgen's chain and bakekit's at cmgen's levels, both against the reference."""
    from bakekit import ibl
    from bakekit.cubemap import environment_to_faces

    exe = shutil.which("cmgen")
    if exe is None:
        return [], None
    out = os.path.join(tmp, "cmgen")
    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    proc = subprocess.run([exe, "--quiet", "--format=exr", "--size=256", "-x", out, src_path], capture_output=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise BakeError(f"cmgen failed: {proc.stderr.decode(errors='replace').strip()}")
    folder = os.path.dirname(glob.glob(os.path.join(out, "**", "m0_px.exr"), recursive=True)[0])
    levels = sorted(int(os.path.basename(p)[1:].split("_")[0]) for p in glob.glob(os.path.join(folder, "m*_px.exr")))
    cm0 = _cmgen_faces(folder, "m0_")
    ours0 = base if base.shape[1] == cm0.shape[1] else environment_to_faces(env, cm0.shape[1], "area")
    perm, flips = _match_orientation(cm0, ours0)
    rows = []
    for k in levels[1:]:
        raw = _cmgen_faces(folder, f"m{k}_")
        theirs = np.stack([_DIHEDRAL[flips[f]](raw[perm[f]]) for f in range(6)])
        n = theirs.shape[1]
        lod = k / (len(levels) - 1)
        r = 1.0 - math.sqrt(max(0.0, 1.0 - lod))  # cmgen: lod = r (2 - r)
        kernel = ibl.ggx_kernel(r * r)
        ref = ibl.convolve_reference(*src, n, kernel)
        fast, fwall, _ = _cpu_seconds(lambda: ibl.convolve_cube(pyramid, n, kernel))
        rows.append(_row(f"cmgen:level{k}", n, None, _rel(theirs, ref), roughness=round(r, 4),
                         rmse_over_rms=round(_rms_ratio(theirs, ref), 6)))
        rows.append(_row(f"auto:cmgen-level{k}", n, round(fwall, 4), _rel(fast, ref), roughness=round(r, 4),
                         rmse_over_rms=round(_rms_ratio(fast, ref), 6)))
    return rows, wall


def _lut_rows(quick):
    from bakekit import dfg

    size = 128 if not quick else 32
    rows = []
    nov = (np.arange(size) + 0.5) / size
    ref = np.stack([np.stack(dfg.dfg_terms(nov, (j + 0.5) / size, (1024, 16)), axis=-1) for j in range(size)])
    for kind in dfg.LUT_KINDS:
        lut, wall, cpu = _cpu_seconds(lambda: dfg.dfg_lut(size, kind))
        truth = ref if kind == "single" else np.stack([ref[..., 1], ref.sum(-1)], axis=-1)
        rows.append(_row(f"lut:{kind}{size}", size, round(wall, 4), float(np.abs(lut - truth).max()),
                         unit="max abs error vs 1024 x 16-node quadrature", target=0.01, cpu_s=round(cpu, 3)))
    return rows


def _sh_row(pano, quick):
    from bakekit import ibl, sh
    from bakekit.cubemap import Environment

    d, omega, L = ibl.source_texels(Environment("latlong", pano))
    ours = sh.project(d, omega, L)
    w = pano.shape[1] * 4
    fine = sun_environment(w, w // 2, supersample=2)
    d, omega, L = ibl.source_texels(Environment("latlong", fine))
    truth = sh.project(d, omega, L)
    return _row("sh:radiance", pano.shape[1], None, float(np.abs(ours - truth).max() / np.abs(truth[0]).max()),
                unit="max |L_lm - L_lm(4x finer source)| / L00", target=0.01)


def _constant_row(quick):
    from bakekit import ibl

    n = 64 if quick else 256
    base = np.full((6, n, n, 3), 1.7, np.float32)
    pyramid = ibl.build_pyramid(base)
    worst = 0.0
    for m, r in zip(ibl.chain_sizes(n, 8)[1:], ibl.level_roughness(len(ibl.chain_sizes(n, 8)), "gltf")[1:]):
        worst = max(worst, float(np.abs(ibl.convolve_cube(pyramid, m, ibl.ggx_kernel(r * r)) / 1.7 - 1).max()))
    worst = max(worst, float(np.abs(ibl.irradiance_cube(base, 32, pyramid=pyramid) / 1.7 - 1).max()))
    return _row("constant", n, None, worst, unit="max relative deviation from the constant", target=0.002)


def run(quick: bool = False) -> list[dict]:
    from bakekit.cubemap import Environment, environment_to_faces
    from bakekit.io.images import write_image
    from .harness import whole_process

    w, size = (128, 64) if quick else (512, 256)
    pano = sun_environment(w, w // 2)
    env = Environment("latlong", pano)
    base = environment_to_faces(env, size, "area")
    rows, src, pyramid = _level_rows(env, base, size, quick)
    rows += _lut_rows(quick)
    rows.append(_sh_row(pano, quick))
    rows.append(_constant_row(quick))
    with tempfile.TemporaryDirectory(prefix="bakekit-bench-ibl-") as tmp:
        src_path = os.path.join(tmp, "sun.exr")
        write_image(src_path, pano, depth="float")
        wall, peak = whole_process(["ibl", src_path, "-o", os.path.join(tmp, "ibl"), "--size", str(size), "--quiet"])
        cm_rows, cm_wall = ([], None) if quick else _cmgen_rows(src_path, env, base, src, pyramid, tmp)
        wall2, _ = whole_process(["ibl", src_path, "-o", os.path.join(tmp, "ibl"), "--size", str(size), "--quiet"])
    wall = min(wall, wall2)
    rows.append(_row(f"target:latlong{w}-ibl{size}", size, round(wall, 3), 0.0, unit="(timing row)",
                     wall_s=round(wall, 3), peak_rss_mb=round(peak / 2**20, 1),
                     cmgen_s=None if cm_wall is None else round(cm_wall, 3),
                     ratio_to_cmgen=None if cm_wall is None else round(wall / cm_wall, 3), target_ratio=0.5,
                     load_average=[round(x, 2) for x in os.getloadavg()]))
    if cm_wall is not None:
        rows.append(_row("cmgen:whole-256", 256, round(cm_wall, 3), 0.0, unit="(timing row)", wall_s=round(cm_wall, 3)))
    rows += cm_rows
    return rows


if __name__ == "__main__":  # python -m bakekit_cli.bench.ibl [--quick]: the rows, one per line
    import json

    for row in run(quick="--quick" in sys.argv):
        print(json.dumps(row))
