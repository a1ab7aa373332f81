"""Benchmark of MikkTSpace tangent generation (``bakekit.tangents``, CONVENTIONS.md §7).

Meshes are made here: UV spheres (seam, poles with degenerate triangles, smooth normals) at several
sizes, up to the 1M-triangle target, and a mirrored-UV sphere (u folded at the seam, so every vertex on
the mirror line is split into two orientation groups). Each row reports the best of a few timed runs
(``compute_s``), the peak traced memory of one run (``peak_mb``, numpy allocations through tracemalloc),
the process's peak resident set so far (``maxrss_mb``, which includes the earlier rows), and the accuracy against the analytic tangent
``dp/du = (-sin phi, cos phi, 0)`` (mirrored: ``-dp/du`` on the mirrored half) away from the poles.
While other work shares the machine, timings are inflated; ``load_average`` says how busy it was.
"""
from __future__ import annotations

import os
import resource
import time
import tracemalloc

import numpy as np

SUITE = "tangents"


def uv_sphere(n_lon: int, n_lat: int, mirrored: bool = False):
    """A unit UV sphere of ``2 * n_lon * n_lat`` triangles, as ``(positions, normals, uvs, faces)``.

    u = phi / 2 pi, v = 1 - theta / pi (v up), a duplicated seam column and exact poles (pole triangles
    with two pole corners are degenerate). ``mirrored``: u = |phi - pi| / pi, so the two halves mirror.
    """
    phi = np.linspace(0, 2 * np.pi, n_lon + 1)
    theta = np.linspace(0, np.pi, n_lat + 1)
    T, PH = np.meshgrid(theta, phi, indexing="ij")
    sin_t, cos_t = np.sin(T), np.cos(T)
    sin_t[[0, -1]] = 0.0
    cos_t[[0, -1]] = [[1.0], [-1.0]]
    positions = np.stack([sin_t * np.cos(PH), sin_t * np.sin(PH), cos_t], -1).reshape(-1, 3)
    u = np.abs(PH - np.pi) / np.pi if mirrored else PH / (2 * np.pi)
    uvs = np.stack([u, 1 - T / np.pi], -1).reshape(-1, 2)
    idx = np.arange((n_lat + 1) * (n_lon + 1)).reshape(n_lat + 1, n_lon + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return positions, positions.copy(), uvs, faces


def _angular_error_deg(tangents, positions, faces, mirrored: bool):
    p = positions[faces]
    ph = np.arctan2(p[..., 1], p[..., 0])
    analytic = np.stack([-np.sin(ph), np.cos(ph), np.zeros_like(ph)], -1)
    if mirrored:  # u grows with phi for phi > pi (y < 0 half, arctan2 < 0) and against it otherwise
        centre_y = p[..., 1].mean(axis=1)
        analytic = np.where((centre_y > 0)[:, None, None], -analytic, analytic)
    ring = np.abs(p[..., 2]) < 0.9
    cos = np.clip(np.sum(tangents[..., :3] * analytic, axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos[ring]))


def run(quick: bool = False) -> list[dict]:
    """Rows: one per mesh size (and the mirrored case), see the module docstring."""
    from bakekit.tangents import mikktspace, mikktspace_corners

    cases = [(32, 16, False), (100, 50, False)] if quick else \
        [(100, 50, False), (316, 158, False), (1000, 500, False), (1000, 500, True)]
    repeats = 1 if quick else 5
    mikktspace(*uv_sphere(8, 4))  # warm-up: the first call imports scipy.sparse.csgraph
    rows = []
    for n_lon, n_lat, mirrored in cases:
        positions, normals, uvs, faces = uv_sphere(n_lon, n_lat, mirrored)
        for api in ("indexed",) if (quick or mirrored) else ("indexed", "corners"):
            if api == "indexed":
                def call():
                    return mikktspace(positions, normals, uvs, faces)
            else:
                corner_p, corner_n, corner_uv = positions[faces], normals[faces], uvs[faces]

                def call():
                    return mikktspace_corners(corner_p, corner_n, corner_uv)
            best = float("inf")
            tangents = None
            for _ in range(repeats):
                start = time.perf_counter()
                tangents = call()
                best = min(best, time.perf_counter() - start)
            tracemalloc.start()
            call()
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            errors = _angular_error_deg(tangents, positions, faces, mirrored)
            w_ok = bool(np.isfinite(tangents).all())
            rows.append({
                "suite": SUITE,
                "method": f"mikktspace {api}" + (" mirrored-uv" if mirrored else ""),
                "size": int(len(faces)),
                "compute_s": round(best, 4),
                "encode_s": None,
                "mpix": len(faces) / 1e6,
                "error": float(errors.mean()),
                "error_unit": "mean angular error vs analytic dp/du, deg (|z| < 0.9)",
                "error_max_deg": float(errors.max()),
                "triangles_per_s": len(faces) / best,
                "peak_mb": round(peak / 2**20, 1),
                "maxrss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                "finite": w_ok,
                "load_average": round(os.getloadavg()[0], 2),
                "target": "<= 1 s at 1M triangles",
            })
    return rows


# --------------------------------------------------------------------------------------------------
# The stability atlas: MikkTSpace against the fraction of zero-area UV triangles
# --------------------------------------------------------------------------------------------------
# tangents have no tolerance of their own: one degree is the bench's choice
ATLAS_TOLERANCE_DEG = 1.0


def atlas(quick: bool = False) -> list[dict]:
    """MikkTSpace's error against the fraction of triangles whose UVs collapse to a point (zero UV area):
    such a triangle has no tangent of its own and takes its corners' from the neighbours sharing them."""
    from bakekit.tangents import mikktspace_corners

    from .atlas import curve

    positions, normals, uvs, faces = uv_sphere(*((64, 32) if quick else (200, 100)))
    corner_p, corner_n, corner_uv = positions[faces], normals[faces], uvs[faces]
    rng = np.random.default_rng(7)
    order = rng.permutation(len(faces))
    fractions = np.geomspace(1e-3, 0.5, 7 if quick else 12)
    errs, worst = [], []
    for f in fractions:
        uv = corner_uv.copy()
        collapsed = order[: max(1, int(round(f * len(faces))))]
        uv[collapsed] = uv[collapsed].mean(axis=1, keepdims=True)
        tangents = mikktspace_corners(corner_p, corner_n, uv)
        e = _angular_error_deg(tangents, positions, faces, False)
        errs.append(float(e.mean()))
        worst.append(float(e.max()))
    return [curve("MikkTSpace vs degenerate UV triangles", "tangents", "mikktspace corners",
                  "fraction of triangles with zero UV area", fractions, errs, "mean angular error vs dp/du, deg",
                  ATLAS_TOLERANCE_DEG, max_error_deg=worst, tolerance_source="bench choice (no library default)",
                  note="UV sphere, random triangles' three corner uvs collapsed to their centroid")]
