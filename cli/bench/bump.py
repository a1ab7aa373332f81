"""Benchmark of ``bakekit bump``: exact against blinn against "sample d into a height map, then differentiate".

Reference: an independent high-precision evaluation at a subsample of the texel centres -- the surface,
the seed's 3-vector cross product (:func:`bakekit.bump.perturbed_normals_vector`) and the bump in long
double (x87 80-bit, 64-bit mantissa), with d_u, d_v by the complex step in ``clongdouble`` (no symbolic
differentiation, no subtraction). Errors are angles in degrees against it.

Methods (torus R = 1, r = 0.25, the three-term expression :data:`THREE_TERMS`):

* ``exact``: :func:`bakekit.bump.bake_bump_arrays`, every term of p'_u x p'_v.
* ``blinn``: the same without d n_u, d n_v (its own error against exact is the model's error).
* ``height map + exact frame``: d sampled on the map grid, then :class:`bakekit.bump.BumpMap` (d_u, d_v by
  wrap-around central differences over one texel) through the exact formula: what a height-map pipeline with a correct frame achieves.
* ``height map + bakekit normal``: d sampled on the grid, then :func:`bakekit.height.height_to_normals`
  (central differences, one scalar strength ``S = W / (2 pi R)``): the flat height-field formula ignores the
  surface's metric and curvature, as a generic pipeline does.

Also: the amplitude at which Blinn's approximation first exceeds 0.1 deg (max over a 256^2 map) on the
torus and the sphere, for ``A sin(16 pi u) sin(8 pi v)``, by bisection (the error grows as A^2).
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from bakekit import expr as E
from bakekit.conventions import texel_centre_axes
from bakekit.bump import BumpMap, bake_bump_arrays, perturbed_normals_vector
from bakekit.encode import angular_error_deg
from .harness import best_time
from bakekit.surfaces import make_surface
from bakekit.parallel import available_cpus

THREE_TERMS = "0.02*sin(16*pi*u)*sin(8*pi*v) + 0.01*cos(12*pi*u)*cos(6*pi*v) + 0.005*sin(40*pi*(u+v))"
SUBSAMPLE = 96  # reference texels per side (the long-double evaluation is slow)



def _sample_index(size: int, count: int = SUBSAMPLE) -> np.ndarray:
    return np.unique(np.linspace(0, size - 1, min(size, count)).round().astype(np.int64))


def reference_normals(surface, expression: E.BumpExpression, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Long-double, complex-step tangent-frame normals at (u, v) (broadcastable), as float64."""
    ul, vl = u.astype(np.longdouble), v.astype(np.longdouble)
    d = np.asarray(expression.value(ul, vl))
    c_u, c_v = E.complex_step_derivatives(expression, ul, vl)
    _, tangent = perturbed_normals_vector(surface, d, c_u, c_v, ul, vl)
    return tangent.astype(np.float64)


def _errors(normals: np.ndarray, reference: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    return angular_error_deg(normals[np.ix_(rows, cols)].astype(np.float64), reference)


def _texel_centres(size: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``size x size`` map's texel centres as a ``(1, W)`` row of u and an ``(H, 1)`` column of v (§1)."""
    u, v = texel_centre_axes(size, size)
    return u[None, :], v[:, None]


def _height_map_exact_frame(surface, expression, size):
    """d sampled at the texel centres, then bakekit's own height-map bump (:class:`bakekit.bump.BumpMap`:
    wrap-around central differences over one texel) through the exact formula."""
    u, v = _texel_centres(size)
    d = np.ascontiguousarray(np.broadcast_to(expression.value(u, v), (size, size)))
    return bake_bump_arrays(surface, BumpMap(d, wrap_u=True, wrap_v=True), size, size, model="exact").normals


def _height_map_flat(expression, size, major_radius):
    from bakekit.height import height_to_normals

    u, v = _texel_centres(size)
    d = np.ascontiguousarray(np.broadcast_to(expression.value(u, v), (size, size)), dtype=np.float32)
    return height_to_normals(d, method="central", strength=size / (2 * np.pi * major_radius), edges="wrap")


def blinn_threshold(surface_name: str, size: int = 256, target_deg: float = 0.1, **params) -> tuple[float, float]:
    """The amplitude A at which blinn's max error for ``A sin(16 pi u) sin(8 pi v)`` reaches ``target_deg``.

    Returns ``(A, error at A)``. Starts from the A^2 law, then bisects in log A.
    """
    surface = make_surface(surface_name, **params)

    def err(a):
        return bake_bump_arrays(surface, f"{float(a)!r}*sin(16*pi*u)*sin(8*pi*v)", size, size, model="blinn").stats[
            "blinn_max_error_deg"]

    a0 = 1e-3
    guess = a0 * np.sqrt(target_deg / err(a0))
    lo, hi = guess / 2, guess * 2
    while err(lo) > target_deg:
        lo /= 2
    while err(hi) < target_deg:
        hi *= 2
    for _ in range(30):
        mid = np.sqrt(lo * hi)
        if err(mid) < target_deg:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1 + 1e-4:
            break
    return float(hi), float(err(hi))


def run(quick: bool = False) -> list[dict]:
    """Rows: each method at each size (torus, three-term expression), blinn thresholds, a whole-process run."""
    from bakekit.io.images import write_image

    surface = make_surface("torus", major_radius=1.0, minor_radius=0.25)
    expression = E.parse(THREE_TERMS)
    sizes = (128,) if quick else (512, 1024, 2048)
    repeat = 1 if quick else 3
    rows: list[dict] = []
    threads = min(available_cpus(), 4)
    for size in sizes:
        idx = _sample_index(size)
        u_ref, v_ref = _texel_centres(size)
        u_ref, v_ref = u_ref[:, idx], v_ref[idx, :]
        reference = reference_normals(surface, expression, u_ref, v_ref)
        methods = {
            "exact": lambda: bake_bump_arrays(surface, expression, size, size, model="exact").normals,
            "blinn": lambda: bake_bump_arrays(surface, expression, size, size, model="blinn",
                                              blinn_error=False).normals,
            "height map + exact frame": lambda: _height_map_exact_frame(surface, expression, size),
            "height map + bakekit normal": lambda: _height_map_flat(expression, size, 1.0),
        }
        for method, fn in methods.items():
            compute = best_time(fn, repeat)
            normals = fn()
            err = _errors(normals, reference, idx, idx)
            # float32 storage of the map rounds to ~1e-5 deg; the float64 arrays are the method's own error
            err64 = None
            if method == "exact":
                from bakekit.bump import perturbed_normals

                n64 = perturbed_normals(surface, expression, u_ref, v_ref)
                err64 = angular_error_deg(n64, reference)
            with tempfile.TemporaryDirectory() as tmp:
                png = os.path.join(tmp, "n.png")
                pixels = (0.5 * normals + 0.5).astype(np.float32)
                encode_s = best_time(lambda: write_image(png, pixels, depth="8"), 1)
            row = dict(suite="bump", method=method, size=size, compute_s=compute, encode_s=encode_s,
                       mpix=size * size / 1e6, error=float(err.mean()), error_max=float(err.max()),
                       error_unit="mean angular error, deg", surface="torus R=1 r=0.25", threads=threads,
                       note="vs long-double + complex-step reference on a subsample; error of the float32 map")
            if err64 is not None:
                row.update(error_float64_max=float(err64.max()), error_float64_mean=float(err64.mean()))
            rows.append(row)
    # blinn thresholds
    for name, params in (("torus", {"major_radius": 1.0, "minor_radius": 0.25}), ("sphere", {"radius": 1.0})):
        t0 = time.perf_counter()
        amplitude, at = blinn_threshold(name, size=64 if quick else 256, **params)
        rows.append(dict(suite="bump", method=f"blinn 0.1 deg threshold ({name})", size=64 if quick else 256,
                         compute_s=time.perf_counter() - t0, encode_s=None, mpix=None, error=amplitude,
                         error_at_threshold_deg=at, error_unit="amplitude A (world units)",
                         relative_amplitude=amplitude / (params.get("minor_radius") or params["radius"]),
                         note=f"A sin(16 pi u) sin(8 pi v) on the {name}; blinn's max error over the map = 0.1 deg"))
    if not quick:
        from .harness import whole_process

        with tempfile.TemporaryDirectory() as tmp:
            wall, rss = whole_process(["bump", "--surface", "torus", "--bump", THREE_TERMS, "--size", "2048",
                                       "-o", os.path.join(tmp, "n.png"), "--quiet"])
        rows.append(dict(suite="bump", method="exact (bakekit bump, whole process, 8-bit PNG)", size=2048,
                         compute_s=wall, encode_s=None, mpix=2048 * 2048 / 1e6, error=None, error_unit=None,
                         peak_rss_mb=rss / 2**20, note="wall time of the command including imports and writing"))
    return rows


# --------------------------------------------------------------------------------------------------
# The stability atlas: where Blinn's model (d n_u, d n_v dropped) fails
# --------------------------------------------------------------------------------------------------
BLINN_BUMP = "{a!r}*sin(16*pi*u)*sin(8*pi*v)"


def blinn_max_error_deg(surface, amplitude: float, size: int) -> float:
    """Largest angle (deg) between Blinn's and the exact normals of ``A sin(16 pi u) sin(8 pi v)`` over the
    texel centres of a ``size``^2 map, both from :func:`bakekit.bump.perturbed_normals` in float64."""
    from bakekit.bump import perturbed_normals

    u, v = _texel_centres(size)
    bump = E.parse(BLINN_BUMP.format(a=float(amplitude)))
    exact = perturbed_normals(surface, bump, u, v, model="exact")
    blinn = perturbed_normals(surface, bump, u, v, model="blinn")
    return float(angular_error_deg(blinn, exact).max())


def atlas(quick: bool = False) -> list[dict]:
    """Blinn's error against the bump's amplitude on plane, sphere and torus, and against the surface's
    curvature at a fixed amplitude (sphere radius, torus tube radius)."""
    from bakekit.bump import DEFAULT_TOLERANCE_DEG

    from .atlas import curve

    size = 48 if quick else 128
    SOURCE = "bakekit.bump.DEFAULT_TOLERANCE_DEG, bump --tolerance"  # noqa: N806
    unit = "max angle Blinn vs exact, deg"
    curves = []
    amplitudes = np.geomspace(1e-4, 0.1, 7 if quick else 13)
    for name, params, label in (("plane", {}, "plane"), ("sphere", {"radius": 1.0}, "sphere R = 1"),
                                ("torus", {"major_radius": 1.0, "minor_radius": 0.25}, "torus R = 1, r = 0.25")):
        surface = make_surface(name, **params)
        errs = [blinn_max_error_deg(surface, a, size) for a in amplitudes]
        curves.append(curve("Blinn vs amplitude", "bump", "blinn", "bump amplitude A (world units)", amplitudes,
                            errs, unit, DEFAULT_TOLERANCE_DEG, label=label, tolerance_source=SOURCE,
                            note="A sin(16 pi u) sin(8 pi v); on the plane n_u = n_v = 0, so Blinn is exact"))
    radii = np.geomspace(0.05, 20.0, 7 if quick else 13)
    amplitude = 0.005
    for name, label in (("sphere", "sphere of radius R"), ("torus", "torus, tube r = R, major 4 R")):
        errs = []
        for r in radii:
            surface = (make_surface("sphere", radius=float(r)) if name == "sphere" else
                       make_surface("torus", major_radius=float(4 * r), minor_radius=float(r)))
            errs.append(blinn_max_error_deg(surface, amplitude, size))
        curves.append(curve("Blinn vs curvature", "bump", "blinn", "curvature 1 / R (per world unit), A = 0.005",
                            1.0 / radii[::-1], errs[::-1], unit, DEFAULT_TOLERANCE_DEG, label=label,
                            tolerance_source=SOURCE,
                            note="A = 0.005 fixed; the dropped terms grow as A times the curvature"))
    return curves
