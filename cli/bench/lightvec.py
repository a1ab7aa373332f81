"""Benchmark of ``bakekit lightvec`` and ``bakekit preview``.

Two studies:

* **preview speed**: the Utah teapot tessellated to about 100k triangles (40 x 40 quads per patch, 102,400
  triangles) rendered at 1024^2 with a normal map and a colour texture: compute (ray casting and shading)
  and PNG encoding timed in process, and the whole ``bakekit preview`` process timed in a fresh process
  (the issue's target: <= 1.5 s).
* **per-vertex against per-texel light vectors**: one triangle of edge length ``s`` (equilateral, in
  z = 0), a point light at distance ``d`` (straight above a corner, and 30 degrees above the plane from the
  centroid);
  the light vector fixed-function GL interpolates from the three vertices (not renormalised) is compared
  with the exact vector at 4,000 points of the triangle. ``error`` is the mean angular error in degrees;
  ``max_error_deg`` and ``mean_shortening`` (1 - |L_interp|, which darkens DOT3 by the same factor) are
  extra keys; ``size`` is ``s/d`` in hundredths.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from bakekit.encode import angular_error_deg
from .harness import whole_process

RATIOS = (0.01, 0.03, 0.1, 0.3, 1.0, 2.0, 4.0)


PLACEMENTS = ("over-corner", "30deg-off-centroid")


def interpolation_error(ratio: float, placement: str = "over-corner", samples: int = 4000, seed: int = 0) -> dict:
    """Angular error of interpolated per-vertex light vectors over a triangle with edge/distance = ``ratio``.

    ``placement``: the light at distance 1 straight above a corner (``over-corner``), or at distance 1 from
    the centroid 30 degrees above the triangle's plane (``30deg-off-centroid``). (Straight above the
    centroid the three vertex vectors are symmetric and the interpolated direction is exact; only its
    length shrinks.)
    """
    rng = np.random.default_rng(seed)
    s = float(ratio)  # light distance 1
    corners = np.array([[0.0, 0.0, 0.0], [s, 0.0, 0.0], [0.5 * s, 0.5 * np.sqrt(3.0) * s, 0.0]])
    centroid = corners.mean(axis=0)
    if placement == "over-corner":
        light = corners[0] + np.array([0.0, 0.0, 1.0])
    else:
        e = np.radians(30.0)
        light = centroid + np.array([np.cos(e), 0.0, np.sin(e)])
    to_light = light - corners
    vertex_L = to_light / np.linalg.norm(to_light, axis=1, keepdims=True)  # in the flat frame T=x, B=y, N=z
    r = rng.random((samples, 2))
    flip = r.sum(axis=1) > 1
    r[flip] = 1 - r[flip]
    bary = np.column_stack([1 - r.sum(axis=1), r])
    points = bary @ corners
    interpolated = bary @ vertex_L
    exact = (light - points) / np.linalg.norm(light - points, axis=1, keepdims=True)
    length = np.linalg.norm(interpolated, axis=1)
    err = angular_error_deg(interpolated / length[:, None], exact)
    return {"mean_deg": float(err.mean()), "max_deg": float(err.max()), "shortening": float(np.mean(1 - length)),
            "dot3_error": float(np.mean(np.abs(np.clip(interpolated[:, 2], 0, 1) - np.clip(exact[:, 2], 0, 1))))}


def _scene(segments: int, texture_size: int, folder: str) -> tuple[str, str, str]:
    from bakekit.io.images import write_image
    from bakekit.io.meshes import MeshData, write_mesh
    from bakekit.teapot import teapot
    from bakekit import lightvec

    mesh = MeshData(**teapot(segments))
    L_ts, _ = lightvec.tangent_light_vectors(mesh.positions, mesh.normals, mesh.tangents, (4.0, 6.0, 5.0))
    mesh.colors = lightvec.encode_light_vectors(L_ts).astype(np.float64)
    mesh_path = os.path.join(folder, "teapot_lv.ply")
    write_mesh(mesh_path, mesh)
    rng = np.random.default_rng(1)
    n = rng.normal(0, 0.2, (texture_size, texture_size, 3))
    n[..., 2] = 1.0
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    normal_path = os.path.join(folder, "normal.png")
    colour_path = os.path.join(folder, "colour.png")
    write_image(normal_path, 0.5 * n + 0.5)
    write_image(colour_path, rng.random((texture_size, texture_size, 3)), colorspace="srgb")
    return mesh_path, normal_path, colour_path


def preview_rows(quick: bool) -> list[dict]:
    from bakekit.io.images import write_image
    from bakekit.io.meshes import read_mesh
    from bakekit.preview import Camera, RayCaster, render

    segments, size = (8, 128) if quick else (40, 1024)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        mesh_path, normal_path, colour_path = _scene(segments, 256, folder)
        mesh = read_mesh(mesh_path)
        from bakekit.io.images import read_image

        nm = read_image(normal_path).pixels
        cm = read_image(colour_path).pixels
        camera = Camera(eye=(3.5, 3.0, 7.0), target=(0.2, 0.0, 0.0), fov=42.0, width=size, height=size)
        t0 = time.perf_counter()
        caster = RayCaster(mesh.positions, mesh.faces)
        build = time.perf_counter() - t0
        t0 = time.perf_counter()
        result = render(mesh, camera, normal_map=nm, color_map=cm, filter="linear", raycaster=caster)
        compute = time.perf_counter() - t0 + build
        t0 = time.perf_counter()
        write_image(os.path.join(folder, "out.png"), result.image, colorspace="srgb")
        encode = time.perf_counter() - t0
        out = os.path.join(folder, "whole.png")
        wall, rss = whole_process(["preview", mesh_path, "-o", out, "--size", size, "--normal-map", normal_path,
                                   "--color", colour_path, "--eye", "3.5,3,7", "--target", "0.2,0,0", "--fov", 42])
        rows.append({
            "suite": "lightvec", "method": "preview dot3 (Embree)", "size": size, "compute_s": round(compute, 4),
            "encode_s": round(encode, 4), "mpix": size * size / 1e6, "error": 0.0,
            "error_unit": "none (a speed row; agreement with OpenGL is asserted in tests/test_gl_dot3.py)",
            "triangles": int(mesh.n_faces), "bvh_build_s": round(build, 4), "whole_process_s": round(wall, 3),
            "peak_rss_mb": round(rss / 2**20, 1), "covered_pixels": int(result.coverage.sum()),
            "target_whole_process_s": 1.5,
        })
    return rows


def interpolation_rows(quick: bool) -> list[dict]:
    rows = []
    ratios = RATIOS[::2] if quick else RATIOS
    for placement in PLACEMENTS:
        for ratio in ratios:
            t0 = time.perf_counter()
            e = interpolation_error(ratio, placement, samples=1000 if quick else 4000)
            rows.append({
                "suite": "lightvec", "method": f"per-vertex vs per-texel light vectors, light {placement}",
                "size": int(round(ratio * 100)), "compute_s": round(time.perf_counter() - t0, 5), "encode_s": None,
                "mpix": (1000 if quick else 4000) / 1e6, "error": e["mean_deg"],
                "error_unit": "mean angular error, deg", "max_error_deg": e["max_deg"],
                "mean_shortening": e["shortening"], "mean_dot3_error": e["dot3_error"],
                "triangle_edge_over_light_distance": ratio,
            })
    return rows


def run(quick: bool = False) -> list[dict]:
    """All rows; ``quick`` uses a small teapot at 128^2 and fewer ratios (a few seconds)."""
    return interpolation_rows(quick) + preview_rows(quick)


# --------------------------------------------------------------------------------------------------
# The stability atlas: per-vertex light vectors against triangle size over light distance
# --------------------------------------------------------------------------------------------------
# lightvec has no tolerance of its own yet (`--per auto` will bring one): one degree is the bench's choice
ATLAS_TOLERANCE_DEG = 1.0


def atlas(quick: bool = False) -> list[dict]:
    """The interpolated per-vertex light vector's error against the exact per-texel one, against the
    triangle's edge over the light's distance, for both light placements."""
    from .atlas import curve

    ratios = np.geomspace(0.003, 4.0, 8 if quick else 16)
    samples = 1000 if quick else 4000
    curves = []
    for placement in PLACEMENTS:
        errs = [interpolation_error(r, placement, samples=samples)["mean_deg"] for r in ratios]
        curves.append(curve("light vectors vs triangle size / light distance", "lightvec",
                            f"per-vertex vs per-texel light vectors, light {placement}",
                            "triangle edge / light distance", ratios, errs, "mean angular error, deg",
                            ATLAS_TOLERANCE_DEG, label=f"per-vertex, light {placement}",
                            tolerance_source="bench choice (lightvec has no default tolerance yet)",
                            note="fixed-function interpolation of the three vertex vectors, not renormalised"))
    return curves
