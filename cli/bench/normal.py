"""Benchmark of ``bakekit normal``: every derivative method against analytic truth, compute and encoding timed apart.

The reference field (:func:`sinusoid_field`) is ``h = A sin(2 pi k x)`` over texel centres, A chosen so
the steepest slope is ``slope_deg`` at strength 1 (the issue's target case); a product sinusoid
``A sin(2 pi k x) sin(2 pi k r)`` is reported too, as a harder two-axis case. Exact normals follow
CONVENTIONS.md §2. Error is measured on interior texels (a 4-texel margin) so edge
handling does not mix into the method's own error.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from bakekit.encode import angular_error_deg, decode_vectors, dequantised_value, quantise
from .harness import best_time, whole_process
from bakekit.height import DERIVATIVE_METHODS, dequantise_heights, encode_normal_map, height_to_normals

MARGIN = 4


FIELDS = ("x", "y", "product")


def sinusoid_field(size: int, cycles_per_texel: float, slope_deg: float = 45.0, tileable: bool = True,
                   kind: str = "x", height: int | None = None):
    """``(h (H, W) float64, n_true (H, W, 3) float64)``: an analytic sinusoid at strength 1.

    ``kind="x"``: ``h = A sin(w x)`` (the issue's reference field); ``"y"``: ``h = A sin(w r)``;
    ``"product"``: ``h = A sin(w x) sin(w r)``; x the column and r the row coordinate of texel centres,
    w = 2 pi k, A chosen so the steepest slope, ``A w``, is ``slope_deg``. With ``tileable`` the frequency
    is rounded to a whole number of cycles across the map. The exact normal follows CONVENTIONS.md §2
    (y = +v towards row 0, so dh/dy = -dh/dr).
    """
    rows = height or size
    k = cycles_per_texel
    if tileable:
        k = max(1, round(k * size)) / size
    w = 2 * np.pi * k
    amplitude = np.tan(np.radians(slope_deg)) / w
    x = np.arange(size) + 0.5
    r = np.arange(rows) + 0.5
    sx, cx = np.sin(w * x)[None, :], np.cos(w * x)[None, :]
    sr, cr = np.sin(w * r)[:, None], np.cos(w * r)[:, None]
    one_r, one_x = np.ones((rows, 1)), np.ones((1, size))
    if kind == "x":
        h, dh_dx, dh_dr = amplitude * sx * one_r, amplitude * w * cx * one_r, 0.0 * sx * one_r
    elif kind == "y":
        h, dh_dx, dh_dr = amplitude * sr * one_x, 0.0 * sr * one_x, amplitude * w * cr * one_x
    elif kind == "product":
        h, dh_dx, dh_dr = amplitude * sx * sr, amplitude * w * cx * sr, amplitude * w * sx * cr
    else:
        raise ValueError(f"unknown field {kind!r}; valid: {', '.join(FIELDS)}")
    n = np.stack([-dh_dx, dh_dr, np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return h, n


def smooth_unit_field(size: int, cycles: float = 1.0, slope_deg: float = 30.0):
    """A smooth field with h in [0, 1] (for quantisation studies) and its exact normal at the implied strength.

    Returns ``(h, strength, n_true)``: ``h = 0.5 + 0.25 (sin(2 pi c x/W) + sin(2 pi c y/W))``; strength makes
    the steepest slope ``slope_deg``.
    """
    x = (np.arange(size) + 0.5) / size
    w = 2 * np.pi * cycles
    h = 0.5 + 0.25 * (np.sin(w * x)[None, :] + np.sin(w * x)[:, None])
    max_slope_per_texel = 0.25 * w / size * np.sqrt(2)
    strength = np.tan(np.radians(slope_deg)) / max_slope_per_texel
    dh_dx = 0.25 * w / size * np.cos(w * x)[None, :] * np.ones((size, 1))
    dh_dy = -0.25 * w / size * np.cos(w * x)[:, None] * np.ones((1, size))
    n = np.stack([-strength * dh_dx, -strength * dh_dy, np.ones((size, size))], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return h, strength, n


def interior_error(n: np.ndarray, n_true: np.ndarray, margin: int = MARGIN) -> np.ndarray:
    """Angular errors in degrees over the interior texels."""
    sl = (slice(margin, -margin or None), slice(margin, -margin or None))
    return angular_error_deg(n[sl], n_true[sl]).ravel()


def method_error(method: str, size: int, cycles_per_texel: float, slope_deg: float = 45.0, kind: str = "x") -> float:
    """Mean interior angular error (deg) of ``method`` on the tileable sinusoid, float heights, float output."""
    h, n_true = sinusoid_field(size, cycles_per_texel, slope_deg, kind=kind)
    edges = "wrap"
    n = height_to_normals(h, method=method, edges=edges)
    return float(interior_error(n, n_true).mean())



def run(quick: bool = False) -> list[dict]:
    """Rows for the report: every method at each size (error at 1/32 cycles per texel, 45 deg), plus
    output quantisation, 8-bit input terracing with and without ``--dequantize``, and whole-process runs."""
    from bakekit.io.images import write_image

    sizes = (128,) if quick else (1024, 2048, 4096)
    rows: list[dict] = []
    cases = [(size, "x") for size in sizes] + [(sizes[0], "product")]
    for method in DERIVATIVE_METHODS:  # warm-up: a method's first call imports its modules (scipy.fft)
        height_to_normals(np.zeros((16, 16), np.float32), method=method, edges="wrap")
    for size, kind in cases:
        h, n_true = sinusoid_field(size, 1 / 32, kind=kind)
        h32 = h.astype(np.float32)
        for method in DERIVATIVE_METHODS:
            compute = best_time(lambda: encode_normal_map(h32, method=method, edges="wrap", depth="16"),
                                repeat=3)
            n = height_to_normals(h32, method=method, edges="wrap")
            err = interior_error(n, n_true)
            stored = encode_normal_map(h32, method=method, edges="wrap", depth="16")
            with tempfile.TemporaryDirectory() as tmp:
                png = os.path.join(tmp, "n.png")
                encode_s = best_time(lambda: write_image(png, stored, depth="16"), repeat=1)
                exr = os.path.join(tmp, "n.exr")
                half = encode_normal_map(h32, method=method, edges="wrap", depth="half")
                encode_exr = best_time(lambda: write_image(exr, half, depth="half"), repeat=1)
            rows.append(dict(suite="normal", method=method, size=size, compute_s=compute, encode_s=encode_s,
                             encode_exr_half_s=encode_exr, mpix=size * size / 1e6, error=float(err.mean()),
                             error_p99=float(np.percentile(err, 99)), error_max=float(err.max()),
                             error_unit="mean angular error, deg",
                             field=kind,
                             note=f"float heights, {kind} sinusoid, 1/32 cycles per texel, steepest slope 45 deg"))
    # spectral near Nyquist on tileable input
    size = 128 if quick else 1024
    for k in (0.25, 0.45):
        h, n_true = sinusoid_field(size, k)
        n = height_to_normals(h, method="spectral")
        e = interior_error(n, n_true)
        rows.append(dict(suite="normal", method="spectral", size=size, compute_s=None, encode_s=None,
                         mpix=size * size / 1e6, error=float(e.mean()), error_max=float(e.max()),
                         error_unit="mean angular error, deg", note=f"tileable, {k} cycles per texel"))
    # output quantisation on the central4 result (nearly exact normals), over a field with many distinct normals:
    # the one-axis sinusoid holds only 32, which biases the estimate (0.24 deg for 8 bits instead of 0.17)
    h, n_true = sinusoid_field(size, 1 / 29.37, kind="product", tileable=False)
    n = height_to_normals(h, method="central4", edges="wrap").astype(np.float64)
    base = interior_error(n, n_true).mean()
    for depth in ("8", "16"):
        stored = quantise(0.5 * n + 0.5, depth)
        decoded = decode_vectors(dequantised_value(stored, depth))
        added = interior_error(decoded, n_true).mean() - base
        rows.append(dict(suite="normal", method=f"output {depth}-bit", size=size, compute_s=None, encode_s=None,
                         mpix=size * size / 1e6, error=float(interior_error(decoded, n.astype(np.float64)).mean()),
                         error_added=float(added), error_unit="mean angular error, deg",
                         note="quantisation of the encoded normal alone (rounding), product field, many normals"))
    # 8-bit terracing of the input, with and without --dequantize
    hq_size = 128 if quick else 1024
    h, strength, n_true = smooth_unit_field(hq_size, cycles=2, slope_deg=30)
    for bits in (8, 16):
        levels = (1 << bits) - 1
        hq = (np.floor(h * levels + 0.5) / levels).astype(np.float32)
        variants = [("central", hq)]
        if bits == 8:
            t0 = time.perf_counter()
            hd = dequantise_heights(hq, levels=levels, edges="clamp")
            dq_s = time.perf_counter() - t0
            variants.append(("central + dequantize", hd))
        for label, hh in variants:
            n = height_to_normals(hh, method="central", strength=strength, edges="clamp")
            e = interior_error(n, n_true)
            rows.append(dict(suite="normal", method=f"{label}, {bits}-bit input", size=hq_size,
                             compute_s=dq_s if "dequantize" in label else None, encode_s=None,
                             mpix=hq_size * hq_size / 1e6, error=float(e.mean()), error_max=float(e.max()),
                             error_unit="mean angular error, deg", note="smooth field, 2 cycles, 30 deg slope"))
    if not quick:
        rows.extend(_whole_process_rows())
    return rows


def _whole_process_rows() -> list[dict]:
    from bakekit.io.images import write_image

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in (256, 4096):
            h, _ = sinusoid_field(size, 1 / 64, slope_deg=30)
            h = (h - h.min()) / (h.max() - h.min())
            src = os.path.join(tmp, f"h{size}.png")
            write_image(src, h.astype(np.float32), depth="16")
            outs = [("n.png", ["--depth", "16"]), ("n.exr", [])] if size == 4096 else [("n.png", [])]
            for name, extra in outs:
                out = os.path.join(tmp, name)
                best, peak = float("inf"), 0
                for _ in range(3):
                    t, p = whole_process(["normal", src, "-o", out, "--strength", "8", *extra])
                    best, peak = min(best, t), max(peak, p)
                rows.append(dict(suite="normal", method=f"whole process -> {name} {' '.join(extra)}".strip(),
                                 size=size, compute_s=best, encode_s=None, mpix=size * size / 1e6, error=None,
                                 error_unit="", peak_rss_mb=peak / 2**20, whole_process=True,
                                 note="16-bit PNG height in, bakekit normal in a fresh process"))
    return rows


# --------------------------------------------------------------------------------------------------
# The stability atlas: where each derivative method fails
# --------------------------------------------------------------------------------------------------
def _field_error(h: np.ndarray, n_true: np.ndarray, method: str, strength: float = 1.0, edges: str = "wrap",
                 margin: int = MARGIN) -> float:
    return float(interior_error(height_to_normals(h, method=method, strength=strength, edges=edges), n_true,
                                margin).mean())


def atlas(quick: bool = False) -> list[dict]:
    """Curves: every method against frequency up to Nyquist; spectral on tileable against non-tileable input;
    every method against input noise; 8-bit input with and without ``--dequantize`` against slope."""
    from bakekit.height import DEFAULT_TOLERANCE_DEG

    from .atlas import curve

    tol = DEFAULT_TOLERANCE_DEG
    SOURCE = "bakekit.height.DEFAULT_TOLERANCE_DEG, normal --tolerance"  # noqa: N806
    unit = "mean angular error, deg"
    curves = []
    # 1. frequency: the product sinusoid at 45 deg (two axes, so Sobel's and Scharr's cross-smoothing shows),
    # a whole number of cycles across (so wrap edges are exact), every texel
    width = 128 if quick else 512
    freqs = np.geomspace(1 / 128, 0.45, 9 if quick else 17)  # at exactly 0.5 the samples miss the slope
    for method in DERIVATIVE_METHODS:
        errs = []
        for k in freqs:
            h, n_true = sinusoid_field(width, k, 45.0, tileable=True, kind="product")
            errs.append(_field_error(h, n_true, method, margin=0))
        curves.append(curve("height methods vs frequency", "normal", method, "cycles per texel", freqs, errs, unit,
                            tol, tolerance_source=SOURCE, note="h = A sin(2 pi k x) sin(2 pi k y), steepest slope 45 deg, wrap edges"))
    # 2. spectral at the borders: whole cycles (tileable) against half a cycle left over (the periodic
    # extension jumps at the border, and the ringing spreads inwards)
    for tileable, label in ((True, "spectral, tileable input"), (False, "spectral, non-tileable input")):
        errs = []
        for k in freqs:
            whole = max(1, round(k * width))
            k_used = whole / width if tileable else (whole + 0.5) / width
            h, n_true = sinusoid_field(width, k_used, 45.0, tileable=False, kind="x", height=16)
            errs.append(_field_error(h, n_true, "spectral", margin=0))
        curves.append(curve("spectral: tileable vs non-tileable input", "normal", "spectral", "cycles per texel",
                            freqs, errs, unit, tol, label=label, tolerance_source=SOURCE,
                            note="x sinusoid, whole cycles across the map or half a cycle over; every texel"))
    # 3. input noise: white noise on a 1/128 product sinusoid (45 deg; every method within tolerance without
    # noise); sigma in height units at strength 1
    size = 128 if quick else 256
    h, n_true = sinusoid_field(size, 1 / 128, 45.0, kind="product")
    noise = np.random.default_rng(13).standard_normal(h.shape)
    sigmas = np.geomspace(1e-5, 3e-2, 7 if quick else 13)
    for method in DERIVATIVE_METHODS:
        errs = [_field_error(h + s * noise, n_true, method) for s in sigmas]
        curves.append(curve("height methods vs input noise", "normal", method, "noise sigma (texel height units)",
                            sigmas, errs, unit, tol, tolerance_source=SOURCE,
                            note="1/128-cycle product sinusoid at 45 deg plus white noise; Sobel/Scharr smooth"))
    # 4. 8-bit input: terracing against slope, without and with --dequantize
    size = 128 if quick else 256
    slopes = (2.0, 5.0, 10.0, 20.0, 30.0, 45.0, 60.0) if not quick else (2.0, 10.0, 30.0, 60.0)
    plain, dequantised = [], []
    for slope in slopes:
        h, strength, n_true = smooth_unit_field(size, cycles=2, slope_deg=slope)
        hq = (np.floor(h * 255 + 0.5) / 255).astype(np.float32)
        plain.append(_field_error(hq, n_true, "central", strength, edges="clamp"))
        hd = dequantise_heights(hq, levels=255, edges="clamp", iterations=16 if quick else 48)
        dequantised.append(_field_error(hd, n_true, "central", strength, edges="clamp"))
    for method, errs in (("central, 8-bit input", plain), ("central + dequantize, 8-bit input", dequantised)):
        curves.append(curve("8-bit input vs slope", "normal", method, "steepest slope (deg)", slopes, errs, unit, tol,
                            log_x=False, tolerance_source=SOURCE,
                            note="smooth 2-cycle field in [0, 1] quantised to 8 bits, strength for the slope"))
    return curves
