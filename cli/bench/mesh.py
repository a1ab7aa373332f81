"""Benchmark of ``bakekit mesh``: the issue's displaced sphere, speed, memory and error against samples.

The case (issue 4): HIGH a 720 x 360-segment UV sphere displaced by ``r = 1 + a sin(k theta) sin(k phi)``
(a = 0.05, k = 8; 516,960 triangles, analytic vertex normals) in a binary PLY; LOW a 32 x 16-segment UV
sphere of radius 1 (960 triangles, unit normals) in a PLY with uvs. Both are generated here.

Error: every texel whose centre LOW covers is decoded through LOW's MikkTSpace frame exactly as a
consumer does (CONVENTIONS.md §7: unnormalised interpolated T, N; B = w cross(N, T) per pixel) and
compared with the analytic normal of the displaced sphere on the ray. LOW's vertices lie on the unit
sphere with unit radial normals, so the interpolated normal at p is p / |p| and every ray is radial:
the analytic hit is ``r(theta, phi) p / |p|`` with theta, phi those of p. Errors are measured on the
float bake, before quantisation (8-bit storage alone adds about 0.17 deg, CONVENTIONS.md §2).

Speed (issue 12's targets): rays per second of the in-process bake at 1024^2, 1 sample (rays over the
bake's wall time, the median of :data:`RAY_REPEATS`, with the range and the CPU ns per ray); and
``bakekit mesh`` in a subprocess, whole process (interpreter start to exit), HIGH as binary PLY or OBJ,
LOW as OBJ, at 1024^2 and 2048^2: wall and CPU time as (min, median, max) of
:data:`WHOLE_PROCESS_REPEATS` runs after a warm-up, its peak resident memory (the child's own VmHWM at
exit: the harness's recipe; ``ru_maxrss`` would carry the parent's high-water mark into the child), and
Blender 5.2's bake step alone (:data:`BLENDER_BAKE_S`) over it. The machine has 2 shared cores: read the
ranges, and the CPU time when the wall time is noisy. Rows follow the harness's schema (``suite``,
``method``, ``size``, ``compute_s``, ``encode_s``, ``mpix``, ``error``, ``error_unit``) plus the keys
in :data:`COLUMNS` and ``timings`` (the CLI's stages: read, build, compute, pad, write).
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from bakekit.io.meshes import MeshData

AMPLITUDE, FREQUENCY = 0.05, 8
RAY_REPEATS = 3  # in-process 1-sample bakes per size for the rays/s range (compute: the median wall of these)
COLUMNS = ("error", "p99_deg", "rays_per_s", "rays_per_s_range", "cpu_ns_per_ray", "whole_process_s", "wall_range_s",
           "cpu_range_s", "peak_mb", "blender_bake_step_over_this", "target")


# ---------------------------------------------------------------------------------------------------
# The analytic case
# ---------------------------------------------------------------------------------------------------
def sphere_grid(segments_u: int, segments_v: int):
    """Angles of a UV sphere's vertex grid: ``theta (nv+1, nu+1)`` from +z, ``phi`` from +x, and uvs.

    u = phi / 2 pi, v = 1 - theta / pi (OpenGL v-up: the north pole is the top row, §1).
    """
    theta = np.linspace(0.0, np.pi, segments_v + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, segments_u + 1)
    theta, phi = np.meshgrid(theta, phi, indexing="ij")
    uv = np.column_stack([(phi / (2 * np.pi)).ravel(), (1.0 - theta / np.pi).ravel()])
    return theta, phi, uv


def sphere_faces(segments_u: int, segments_v: int) -> np.ndarray:
    """Counter-clockwise (outward, and counter-clockwise in uv) triangles of the grid; the pole rows keep
    one triangle per quad (the other would have two equal positions)."""
    i, j = np.meshgrid(np.arange(segments_v), np.arange(segments_u), indexing="ij")
    a = i * (segments_u + 1) + j
    b, c = a + 1, a + segments_u + 1
    d = c + 1
    first = np.stack([a, c, d], -1)[: segments_v - 1]  # (a, c, d) is degenerate in the south row
    second = np.stack([a, d, b], -1)[1:]  # (a, d, b) is degenerate in the north row
    return np.concatenate([first.reshape(-1, 3), second.reshape(-1, 3)]).astype(np.int64)


def _sin_theta(theta: np.ndarray) -> np.ndarray:
    """sin(theta) with the pole rows exactly 0, so the pole's copies share one position (and weld)."""
    st = np.sin(theta)
    st[0], st[-1] = 0.0, 0.0
    return st


def _cos_sin_phi(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of phi with the seam column (phi = 2 pi) equal to the first, so the seam welds."""
    cp, sp = np.cos(phi), np.sin(phi)
    cp[:, -1], sp[:, -1] = cp[:, 0], sp[:, 0]
    return cp, sp


def displaced_radius(theta, phi, a=AMPLITUDE, k=FREQUENCY):
    return 1.0 + a * np.sin(k * theta) * np.sin(k * phi)


def analytic_normal(theta, phi, a=AMPLITUDE, k=FREQUENCY) -> np.ndarray:
    """Unit outward normal of ``r = 1 + a sin(k theta) sin(k phi)`` at (theta, phi): ``(..., 3)``.

    ``grad(|x| - r) = e_r - (r_theta / r) e_theta - (r_phi / (r sin theta)) e_phi``; at the poles
    ``sin(k theta) / sin(theta)`` is taken as its limit k (the surface has a kink there).
    """
    theta, phi = np.asarray(theta, dtype=np.float64), np.asarray(phi, dtype=np.float64)
    r = displaced_radius(theta, phi, a, k)
    r_theta = a * k * np.cos(k * theta) * np.sin(k * phi)
    st = np.sin(theta)
    ratio = np.where(np.abs(st) > 1e-12, np.sin(k * theta) / np.where(np.abs(st) > 1e-12, st, 1.0),
                     k * np.cos(k * theta) / np.cos(theta))
    r_phi_over_sin = a * k * ratio * np.cos(k * phi)
    ct, cp, sp = np.cos(theta), np.cos(phi), np.sin(phi)
    e_r = np.stack([st * cp, st * sp, ct], -1)
    e_theta = np.stack([ct * cp, ct * sp, -st], -1)
    e_phi = np.stack([-sp, cp, np.zeros_like(sp)], -1)
    g = e_r - (r_theta / r)[..., None] * e_theta - (r_phi_over_sin / r)[..., None] * e_phi
    return g / np.linalg.norm(g, axis=-1, keepdims=True)


def displaced_sphere(segments_u: int = 720, segments_v: int = 360, a=AMPLITUDE, k=FREQUENCY) -> MeshData:
    """HIGH: the displaced UV sphere with analytic vertex normals and uvs."""
    theta, phi, uv = sphere_grid(segments_u, segments_v)
    r = displaced_radius(theta, phi, a, k)
    st, cp, sp = _sin_theta(theta), *_cos_sin_phi(phi)
    positions = np.stack([r * st * cp, r * st * sp, r * np.cos(theta)], -1).reshape(-1, 3)
    normals = analytic_normal(theta, phi, a, k).reshape(-1, 3)
    return MeshData(positions, sphere_faces(segments_u, segments_v), normals=normals, uvs=uv)


def uv_sphere(segments_u: int = 32, segments_v: int = 16, radius: float = 1.0) -> MeshData:
    """LOW: a UV sphere with unit radial normals; its seam and pole vertices are duplicated in uv."""
    theta, phi, uv = sphere_grid(segments_u, segments_v)
    st, cp, sp = _sin_theta(theta), *_cos_sin_phi(phi)
    unit = np.stack([st * cp, st * sp, np.cos(theta)], -1).reshape(-1, 3)
    return MeshData(radius * unit, sphere_faces(segments_u, segments_v), normals=unit, uvs=uv)


def sphere_errors(low: MeshData, baked: np.ndarray, corner_tangents: np.ndarray, space: str = "tangent",
                  reference: str = "point", box_samples: int = 64, a=AMPLITUDE, k=FREQUENCY) -> np.ndarray:
    """Angular error in degrees ``(N,)`` at every texel whose centre LOW covers (see the module docstring).

    ``baked``: ``(H, W, 3)`` the bake (tangent or object space) before padding. ``reference="point"``: the
    analytic normal at the texel centre's surface point. ``"box"``: the analytic normal averaged over a
    stratified grid of ``box_samples`` (default 8 x 8) points of the texel: the texel's box-filtered truth,
    what supersampling converges to (positions on LOW follow the rasteriser's rules, extrapolated at island
    edges).
    """
    from bakekit.encode import angular_error_deg, normalise_vectors
    from bakekit.raster import Rasteriser

    h, w, _ = baked.shape
    r = Rasteriser(low.uvs, low.faces, w, h, 1).band(0, h)
    tri, bary = r.triangle, r.bary
    value = baked.reshape(-1, 3)[r.texel].astype(np.float64)
    if space == "tangent":
        # the consumer's decode (§7), written out here independently of the baker
        cn = low.normals[low.faces][tri]
        ct = corner_tangents[tri]
        n = np.einsum("nk,nkc->nc", bary, cn)
        t = np.einsum("nk,nkc->nc", bary, ct[:, :, :3])
        sign = np.einsum("nk,nk->n", bary, ct[:, :, 3])
        b = sign[:, None] * np.cross(n, t)
        decoded = normalise_vectors(value[:, :1] * t + value[:, 1:2] * b + value[:, 2:3] * n)
    else:
        decoded = normalise_vectors(value)

    def truth_at(triangle, weights):
        p = np.einsum("nk,nkc->nc", weights, low.positions[low.faces][triangle])
        direction = p / np.linalg.norm(p, axis=1, keepdims=True)
        theta = np.arccos(np.clip(direction[:, 2], -1.0, 1.0))
        phi = np.mod(np.arctan2(direction[:, 1], direction[:, 0]), 2 * np.pi)
        return analytic_normal(theta, phi, a, k)

    if reference == "point":
        truth = truth_at(tri, bary)
    else:
        fine = Rasteriser(low.uvs, low.faces, w, h, box_samples, band_rows=max(1, (1 << 16) // (box_samples * w)))
        sums = np.zeros((h * w, 3))
        for r0, r1 in fine.bands():
            s = fine.band(r0, r1)
            start = np.flatnonzero(np.r_[True, s.texel[1:] != s.texel[:-1]]) if len(s) else np.zeros(0, int)
            if len(start):
                sums[s.texel[start]] += np.add.reduceat(truth_at(s.triangle, s.bary), start, axis=0)
        truth = normalise_vectors(sums[r.texel])
    return angular_error_deg(decoded, truth)


def error_summary(errors: np.ndarray) -> dict:
    return {"mean_deg": float(errors.mean()), "p99_deg": float(np.percentile(errors, 99)),
            "max_deg": float(errors.max()), "texels": int(len(errors))}


# ---------------------------------------------------------------------------------------------------
# The benchmark
# ---------------------------------------------------------------------------------------------------
def write_case(folder: Path, high_segments=(720, 360), low_segments=(32, 16)) -> tuple[Path, Path]:
    from bakekit.io.meshes import write_mesh

    high_path, low_path = folder / "high.ply", folder / "low.ply"
    write_mesh(high_path, displaced_sphere(*high_segments))
    write_mesh(low_path, uv_sphere(*low_segments))
    return high_path, low_path


def _cli_run(args: list[str]) -> tuple[float, float, dict]:
    """Run ``bakekit mesh ARGS --json`` in a fresh interpreter: (wall seconds, peak MB, its JSON summary);
    peak memory is the child's own (:func:`bakekit_cli.bench.harness.whole_process`)."""
    from .harness import whole_process

    elapsed, peak, summary = whole_process(["mesh", *args], summary=True)
    return elapsed, peak / 2**20, summary


WHOLE_PROCESS_REPEATS = 3
BLENDER_BAKE_S = (3.3, 3.9)
"""Blender 5.2's bake step alone on this case (bpy, the same machine; issue 12): the issue's targets are
about 4x faster than it, whole process."""
WHOLE_PROCESS_TARGETS = {1024: "<= 0.8 s", 2048: "<= 2.0 s, <= 600 MB"}
RAYS_TARGET = ">= 4e6 rays/s (1 spp, 1024^2)"


def _spread(values, digits: int | None = 3) -> tuple:
    """``(min, median, max)`` of ``values``, rounded to ``digits`` (None: whole numbers)."""
    values = sorted(values)
    return tuple(round(v, digits) for v in (values[0], values[len(values) // 2], values[-1]))


def _cli_runs(args: list[str], repeats: int = WHOLE_PROCESS_REPEATS, warm_up: bool = True) -> dict:
    """``repeats`` whole-process runs of ``bakekit mesh ARGS`` (after one warm-up run that fills the bytecode
    and file caches): wall and CPU seconds (the child's user + system time, from ``RUSAGE_CHILDREN``) as
    ``(min, median, max)``, the largest peak RSS in MB, rays/s as reported, and the median-wall run's summary."""
    from .harness import child_cpu_seconds

    runs = []
    if warm_up:
        _cli_run(args)
    for _ in range(repeats):
        before = child_cpu_seconds()
        elapsed, peak_mb, summary = _cli_run(args)
        runs.append((elapsed, child_cpu_seconds() - before, peak_mb, summary))
    runs.sort(key=lambda r: r[0])
    return {"wall": _spread(r[0] for r in runs), "cpu": _spread(r[1] for r in runs),
            "peak_mb": max(r[2] for r in runs), "rays_per_s": _spread((r[3]["stats"].get("rays_per_s") or 0 for r in runs), None),
            "summary": runs[len(runs) // 2][3]}


def whole_process_rows(folder: Path, high_ply: Path, low_ply: Path, quick: bool = False) -> list[dict]:
    """The issue's whole-process targets: HIGH as binary PLY (1024^2, 2048^2) and as OBJ (1024^2), LOW as OBJ,
    1 sample, PNG 8-bit; and LOW as PLY at 4 samples. Wall and CPU as (min, median, max) of
    :data:`WHOLE_PROCESS_REPEATS` runs (1 when quick), and Blender's bake step alone
    (:data:`BLENDER_BAKE_S`) over the median wall time."""
    from bakekit.io.meshes import read_mesh, write_mesh

    low_obj, high_obj = folder / "low.obj", folder / "high.obj"
    write_mesh(low_obj, uv_sphere(32, 16))
    cases = [(high_ply, low_obj, 1024, 1)]
    if not quick:  # quick: one run of the first case, a smoke test of this code within --quick's minute
        write_mesh(high_obj, read_mesh(high_ply))
        cases += [(high_ply, low_obj, 2048, 1), (high_obj, low_obj, 1024, 1), (high_ply, low_ply, 1024, 4)]
    rows = []
    for high_path, low_path, size, samples in cases:
        measured = _cli_runs([str(high_path), str(low_path), "-o", str(folder / f"w{size}.png"), "--size", str(size),
                              "--samples", str(samples), "--front", "0.1", "--rear", "0.1"],
                             repeats=1 if quick else WHOLE_PROCESS_REPEATS, warm_up=not quick)
        stats, timings = measured["summary"]["stats"], measured["summary"]["timings"]
        wall = measured["wall"]
        rows.append({"suite": "mesh", "method": f"bakekit mesh, whole process, HIGH {high_path.suffix[1:].upper()}, "
                                                f"LOW {low_path.suffix[1:].upper()}, {samples} spp", "size": size,
                     "compute_s": timings.get("compute"), "encode_s": timings.get("write"), "mpix": size * size / 1e6,
                     "error": None, "error_unit": "mean angular error, deg", "whole_process_s": wall[1],
                     "wall_range_s": wall, "cpu_range_s": measured["cpu"], "peak_mb": round(measured["peak_mb"], 1),
                     "rays_per_s": measured["rays_per_s"][1], "rays_per_s_range": measured["rays_per_s"],
                     "rays": stats.get("rays"), "misses": stats.get("misses"), "timings": timings,
                     "samples": samples, "high_faces": stats.get("high_faces"),
                     "blender_bake_step_over_this": (round(BLENDER_BAKE_S[0] / wall[1], 2),
                                                     round(BLENDER_BAKE_S[1] / wall[1], 2)),
                     "target": WHOLE_PROCESS_TARGETS.get(size) if samples == 1 and low_path == low_obj else None})
    return rows


def run(quick: bool = False) -> list[dict]:
    """Rows for the harness: error against samples (in process) and whole-process speed and memory (CLI).

    Error rows (``method`` "raycast N spp"): ``error`` is the mean angular error against the analytic
    normal at the texel centre (the issue's measure); ``box_*`` keys compare with the texel's
    box-filtered analytic normal (what supersampling estimates). Speed rows ("bakekit mesh, whole
    process"): the CLI on the binary PLY case, 1 sample, PNG 8-bit output, wall time from start to exit.
    """
    from bakekit.meshbake import HighScene, bake_normals
    from bakekit.tangents import mikktspace

    rows = []
    high_segments = (180, 90) if quick else (720, 360)
    error_sizes = (128,) if quick else (1024,)
    sample_counts = (1, 4) if quick else (1, 4, 16)
    low = uv_sphere(32, 16)
    high = displaced_sphere(*high_segments)
    tangents = mikktspace(low.positions, low.normals, low.uvs, low.faces)
    start = time.perf_counter()
    scene = HighScene(high)
    build = time.perf_counter() - start
    for size in error_sizes:
        for samples in sample_counts:
            walls, cpus = [], []
            for _ in range(RAY_REPEATS if samples == 1 else 1):  # the rays/s target: a range of runs
                start, cpu_start = time.perf_counter(), time.process_time()
                result = bake_normals(low, scene, size, size, samples=samples, front=0.1, rear=0.1,
                                      corner_tangents=tangents)
                walls.append(time.perf_counter() - start)
                cpus.append(time.process_time() - cpu_start)
            compute = sorted(walls)[len(walls) // 2]
            point = error_summary(sphere_errors(low, result.normals, tangents))
            box = error_summary(sphere_errors(low, result.normals, tangents, reference="box",
                                              box_samples=16 if quick else 64))
            rows.append({"suite": "mesh", "method": f"raycast {samples} spp", "size": size, "compute_s": compute,
                         "encode_s": None, "mpix": size * size / 1e6, "error": point["mean_deg"],
                         "error_unit": "mean angular error, deg", "p99_deg": point["p99_deg"],
                         "max_deg": point["max_deg"], "box_mean_deg": box["mean_deg"], "box_p99_deg": box["p99_deg"],
                         "box_max_deg": box["max_deg"], "samples": samples, "rays": result.stats["rays"],
                         "rays_per_s": result.stats["rays"] / compute, "misses": result.stats["misses"],
                         "rays_per_s_range": _spread((result.stats["rays"] / w for w in walls), None),
                         "cpu_range_s": _spread(cpus), "cpu_ns_per_ray": round(1e9 * min(cpus) / result.stats["rays"]),
                         "high_faces": high.n_faces, "build_s": build,
                         "target": RAYS_TARGET if samples == 1 and size == 1024 else None})
    rows += adaptive_rows(low, scene, tangents, error_sizes, quick)
    with tempfile.TemporaryDirectory() as tmp:
        rows += _reader_rows(Path(tmp), high)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        high_path, low_path = write_case(folder, high_segments)
        rows += whole_process_rows(folder, high_path, low_path, quick)
    return rows


def _reader_rows(folder: Path, high) -> list[dict]:
    """Read time of HIGH (the displaced sphere) as OBJ, binary PLY and GLB, in process (best of 2):
    bakekit's own readers (issue 12: a 517k-triangle OBJ in <= 0.4 s, no trimesh)."""
    from bakekit.io.meshes import read_mesh, write_mesh

    rows = []
    for ext in ("obj", "ply", "glb"):
        path = folder / f"high.{ext}"
        write_mesh(path, high)
        best = min(_timed(read_mesh, path) for _ in range(2))
        rows.append({"suite": "mesh", "method": f"read {ext.upper()}", "size": high.n_faces, "compute_s": best,
                     "encode_s": None, "mpix": high.n_faces / 1e6, "error": None, "error_unit": None,
                     "bytes": path.stat().st_size, "target": "<= 0.4 s" if ext == "obj" else None})
    return rows


def _timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


# --------------------------------------------------------------------------------------------------
# The stability atlas: ray distance (misses when too short, another surface when too long) and samples
# --------------------------------------------------------------------------------------------------
# mesh has no tolerance of its own yet: half a degree (about three 8-bit steps of a normal map) is the
# bench's choice until `mesh --samples auto` brings one
ATLAS_TOLERANCE_DEG = 0.5
SHELL_RADIUS = 1.25


def with_shell(high: MeshData, radius: float = SHELL_RADIUS, segments=(64, 32)) -> MeshData:
    """HIGH plus a concentric outward-facing sphere of ``radius`` around it (a coat over a body: geometry a
    too-long ray reaches before the surface it was meant for)."""
    shell = uv_sphere(*segments, radius=radius)
    return MeshData(np.concatenate([high.positions, shell.positions]),
                    np.concatenate([high.faces, shell.faces + len(high.positions)]),
                    normals=np.concatenate([high.normals, shell.normals]))


def atlas(quick: bool = False) -> list[dict]:
    """The displaced sphere's bake error against the ray distance (front = rear = d, a shell at 1.25 around
    HIGH), against a cage's offset, and against the samples per texel (against the texel's box-filtered
    truth)."""
    from bakekit.meshbake import HighScene, bake_normals
    from bakekit.tangents import mikktspace

    from .atlas import curve

    size = 128 if quick else 512
    low = uv_sphere(32, 16)
    tangents = mikktspace(low.positions, low.normals, low.uvs, low.faces)
    high = displaced_sphere(*((180, 90) if quick else (720, 360)))
    unit = "mean angular error, deg"
    scene = HighScene(with_shell(high))
    distances = np.geomspace(0.005, 1.0, 8 if quick else 15)
    errs, misses = [], []
    for d in distances:
        result = bake_normals(low, scene, size, size, samples=1, front=float(d), rear=float(d),
                              corner_tangents=tangents)
        errs.append(float(sphere_errors(low, result.normals, tangents).mean()))
        misses.append(result.stats["misses"] / max(1, result.stats["rays"]))
    curves = [curve("mesh bake vs ray distance", "mesh", "raycast 1 spp", "ray distance (front = rear, or the cage offset)",
                    distances, errs, unit, ATLAS_TOLERANCE_DEG, miss_fraction=misses, label="raycast 1 spp, front = rear",
                    tolerance_source="bench choice (mesh has no default tolerance yet)",
                    note=f"HIGH displaced by up to {AMPLITUDE}: shorter rays miss; a shell at {SHELL_RADIUS} "
                         "is hit first by rays starting beyond it")]
    # the cage: LOW pushed out radially by c, rays from the cage through LOW and 0.1 beyond
    offsets = np.geomspace(0.005, 1.0, 8 if quick else 15)
    errs = []
    for c in offsets:
        result = bake_normals(low, scene, size, size, samples=1, rear=0.1, cage=low.positions * (1.0 + float(c)),
                              corner_tangents=tangents)
        errs.append(float(sphere_errors(low, result.normals, tangents).mean()))
    curves.append(curve("mesh bake vs ray distance", "mesh", "raycast 1 spp", "ray distance (front = rear, or the cage offset)",
                        offsets, errs, unit, ATLAS_TOLERANCE_DEG, label="raycast 1 spp, cage offset c (rear 0.1)",
                        tolerance_source="bench choice (mesh has no default tolerance yet)",
                        note="the cage: LOW scaled by 1 + c, so rays start at the cage instead of front along n"))
    scene = HighScene(high)
    counts = (1, 4) if quick else (1, 4, 16, 64)
    box_samples = 16 if quick else 256
    from bakekit.raster import SAMPLE_COUNTS

    counts = [c for c in counts if c in SAMPLE_COUNTS]
    box, point = [], []
    for samples in counts:
        result = bake_normals(low, scene, size, size, samples=samples, front=0.1, rear=0.1, corner_tangents=tangents)
        box.append(float(sphere_errors(low, result.normals, tangents, reference="box",
                                                box_samples=box_samples).mean()))
        point.append(float(sphere_errors(low, result.normals, tangents).mean()))
    for method, errs, truth in (("raycast, against the texel's mean normal", box, "box"),
                                ("raycast, against the centre's normal", point, "point")):
        curves.append(curve("mesh bake vs samples per texel", "mesh", method, "samples per texel", counts, errs,
                            unit, ATLAS_TOLERANCE_DEG, tolerance_source="bench choice (mesh has no default yet)",
                            note=f"{size}^2 map; supersampling converges to the box-filtered truth; the "
                                 "error left is HIGH's tessellation"))
    return curves


# --------------------------------------------------------------------------------------------------
# --samples auto against uniform 4 samples: error against the texel-averaged analytic normal, and time
# --------------------------------------------------------------------------------------------------
def adaptive_comparison(low, scene, tangents, size: int, quick: bool = False) -> dict:
    """Uniform 4 samples and ``samples="auto"`` on the displaced sphere: box-filtered errors, rays, best time
    of 2 (1 when quick). The issue's target: auto reaches uniform 4's error in <= 0.5x its time."""
    from bakekit.meshbake import bake_normals, bake_normals_adaptive

    box = 16 if quick else 64
    out = {}
    for name, fn in (("4", lambda: bake_normals(low, scene, size, size, samples=4, front=0.1, rear=0.1,
                                                 corner_tangents=tangents)),
                     ("auto", lambda: bake_normals_adaptive(low, scene, size, size, front=0.1, rear=0.1,
                                                            corner_tangents=tangents))):
        best, result = float("inf"), None
        for _ in range(1 if quick else 2):
            start = time.perf_counter()
            result = fn()
            best = min(best, time.perf_counter() - start)
        out[name] = dict(seconds=best, rays=result.stats["rays"], stats=result.stats,
                         box=error_summary(sphere_errors(low, result.normals, tangents, reference="box",
                                                         box_samples=box)))
    return out


def adaptive_rows(low, scene, tangents, sizes, quick: bool) -> list[dict]:
    rows = []
    for size in sizes:
        c = adaptive_comparison(low, scene, tangents, size, quick)
        auto, four = c["auto"], c["4"]
        rows.append({"suite": "mesh", "method": "raycast auto spp (1, 4 where the normal varies)", "size": size,
                     "compute_s": auto["seconds"], "encode_s": None, "mpix": size * size / 1e6,
                     "error": auto["box"]["mean_deg"], "error_unit": "mean angular error vs texel-averaged normal, deg",
                     "box_p99_deg": auto["box"]["p99_deg"], "box_max_deg": auto["box"]["max_deg"],
                     "uniform4_box_mean_deg": four["box"]["mean_deg"], "uniform4_s": four["seconds"],
                     "time_ratio": auto["seconds"] / four["seconds"], "rays": auto["rays"],
                     "resampled_fraction": auto["stats"]["resampled_fraction"],
                     "estimated_error_deg": auto["stats"]["estimated_error_deg"],
                     "note": "target: error <= uniform 4's in <= 0.5x its time"})
    return rows
