"""Capturing a scene (:mod:`bakekit.io.scene` reads the file) into six cube faces, by ray casting (Embree).

Shading is fixed-function GL's diffuse term: ``base * (ambient + (1 - ambient) * colour * max(0, n . L))``
with the interpolated vertex normal turned to face the ray; no light means unlit: ``base`` as it is.
The base colour is the mesh's texture (sampled bilinearly at the hit's UV, v up, CONVENTIONS.md §1), else
its vertex colours, else its colour. Shadows are a second ray towards the light.

Rays start at ``--at`` and go through every face texel (``--samples N``: an N x N grid of sub-texel
positions, averaged).
"""
from __future__ import annotations

import numpy as np

from .errors import OptionError
from .io.scene import Scene, SceneMesh
from .sampling import sample_image, sample_latlong


# ---------------------------------------------------------------------------------------------------
# Capture
# ---------------------------------------------------------------------------------------------------


class _Tracer:
    """Embree over all meshes of a scene, concatenated (:class:`bakekit.raycast.RayScene`: float32 inside
    Embree, geometry shifted to its centre, robust (watertight) triangle tests)."""

    def __init__(self, scene: Scene):
        from .raycast import RayScene

        offsets = np.cumsum([0] + [len(m.positions) for m in scene.meshes])
        self.positions = np.concatenate([m.positions for m in scene.meshes])
        self.faces = np.concatenate([m.faces + o for m, o in zip(scene.meshes, offsets)])
        self.face_mesh = np.concatenate([np.full(len(m.faces), k) for k, m in enumerate(scene.meshes)])
        self.face_base = np.cumsum([0] + [len(m.faces) for m in scene.meshes])
        self.rays = RayScene(self.positions, self.faces)
        self.centre = self.rays.centre

    def run(self, origins: np.ndarray, directions: np.ndarray):
        """Closest hits: ``(triangle (N,) int64, -1 a miss; u, v (N,) float32)``, Embree's barycentrics."""
        r = self.rays.cast(origins, directions)
        return r.triangle, r.u, r.v

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        return self.rays.occluded(origins, directions)


def _sample_texture(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear, repeating, v up (CONVENTIONS.md §1): texel (r, c) centre at u = (c+.5)/W, v = 1-(r+.5)/H."""
    h, w = texture.shape[:2]
    return sample_image(texture, np.mod(uv[:, 0], 1.0) * w, np.mod(1.0 - uv[:, 1], 1.0) * h, "bilinear", "wrap")


def shade_rays(scene: Scene, tracer: _Tracer | None, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Linear radiance ``(M, 3) float32`` seen along unit ``directions (M, 3)`` from ``origin``."""
    m = len(directions)
    out = np.empty((m, 3), dtype=np.float64)
    if tracer is not None:
        prim, u, v = tracer.run(origin, directions)
    else:
        prim = np.full(m, -1)
        u = v = np.zeros(m, dtype=np.float32)
    miss = prim < 0
    if np.any(miss):
        if scene.panorama is not None:
            out[miss] = sample_latlong(scene.panorama, directions[miss], "bilinear", scene.panorama_convention)
        else:
            out[miss] = scene.background
    hit = np.flatnonzero(~miss)
    if len(hit):
        f = prim[hit]
        bary = np.stack([1.0 - u[hit] - v[hit], u[hit], v[hit]], axis=1).astype(np.float64)
        np.clip(bary, 0.0, 1.0, out=bary)
        bary /= bary.sum(axis=1, keepdims=True)
        base = np.empty((len(hit), 3))
        normal = np.empty((len(hit), 3))
        mesh_of = tracer.face_mesh[f]
        for k, mesh in enumerate(scene.meshes):
            sel = np.flatnonzero(mesh_of == k)
            if not len(sel):
                continue
            tri = mesh.faces[f[sel] - tracer.face_base[k]]
            b = bary[sel][:, :, None]
            normal[sel] = (mesh.normals[tri] * b).sum(axis=1)
            if mesh.base == "texture":
                uv = (mesh.uvs[tri] * b).sum(axis=1)
                base[sel] = _sample_texture(mesh.texture, uv)
            elif mesh.base == "vertex":
                base[sel] = (mesh.vertex_colours[tri] * b).sum(axis=1)
            else:
                base[sel] = mesh.colour
        d = directions[hit]
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        normal = np.where(length > 0, normal / np.where(length > 0, length, 1.0), -d)
        facing = np.sum(normal * d, axis=1) > 0
        normal[facing] *= -1.0  # turn the normal towards the ray's origin
        if scene.light_towards is None:
            shade = np.ones((len(hit), 3))
        else:
            ndotl = np.clip(normal @ scene.light_towards, 0.0, None)
            if scene.shadows and tracer is not None:
                lit = np.flatnonzero(ndotl > 0)
                if len(lit):
                    t = np.asarray(scene.light_towards)
                    # the hit point, from the ray's distance along it, lifted off the surface
                    tri = tracer.faces[f[lit]]
                    p = (tracer.positions[tri] * bary[lit][:, :, None]).sum(axis=1)
                    scale = 1e-4 * max(1.0, float(np.abs(tracer.positions).max()))
                    blocked = tracer.occluded(p + normal[lit] * scale, np.broadcast_to(t, p.shape))
                    ndotl[lit[blocked]] = 0.0
            shade = scene.ambient + (1.0 - scene.ambient) * ndotl[:, None] * scene.light_colour[None, :]
        out[hit] = base * shade
    return out.astype(np.float32)


def capture_faces(scene: Scene, at, size: int, samples: int = 1, yaw_deg: float = 0.0, progress=None) -> np.ndarray:
    """Render ``scene`` from ``at`` into six ``size x size`` faces ``(6, N, N, 3) float32`` (CONVENTIONS.md §4).

    Each texel averages ``samples x samples`` rays through a regular grid of sub-texel positions (with
    ``samples = 1``, the ray through the texel centre). ``yaw_deg`` turns the captured environment about +Y,
    as ``--yaw`` does for panoramas.
    """
    from .conventions import cube_face_direction, texel_centres
    from .cubemap import yaw_matrix
    from .progress import report

    try:
        origin = np.asarray(at, dtype=np.float64)
    except (TypeError, ValueError):
        origin = None
    if origin is None or origin.shape != (3,) or not np.isfinite(origin).all():
        raise OptionError(f"{at!r} is not a finite point X,Y,Z", "at")
    tracer = _Tracer(scene) if scene.meshes else None
    k = int(samples)
    offsets = texel_centres(k)
    faces = np.zeros((6, size, size, 3), dtype=np.float32)
    rot = yaw_matrix(yaw_deg) if yaw_deg else None
    idx = (np.arange(size, dtype=np.float64))
    for face in range(6):
        acc = np.zeros((size * size, 3), dtype=np.float64)
        for oy in offsets:
            for ox in offsets:
                sc = (idx[None, :] + ox) / size * 2 - 1
                tc = (idx[:, None] + oy) / size * 2 - 1
                d = cube_face_direction(face, *np.broadcast_arrays(sc, tc)).reshape(-1, 3)
                d /= np.linalg.norm(d, axis=1, keepdims=True)
                if rot is not None:
                    d = d @ rot  # out(d) = scene(R^T d)
                acc += shade_rays(scene, tracer, origin, d)
        faces[face] = (acc / (k * k)).reshape(size, size, 3)
        report(progress, (face + 1) / 6)
    return faces


def benchmark_scene(triangles: int = 100_000) -> Scene:
    """A generated scene of about ``triangles`` triangles around the origin (a torus ring, a floor, a dome)."""
    n_torus = int(triangles * 0.8)
    seg = max(8, int(np.sqrt(n_torus / 2 * 1.25)))
    sides = max(4, int(n_torus / 2 / seg))
    a = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    b = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    A, Bm = np.meshgrid(a, b, indexing="ij")
    normal = np.stack([np.cos(A) * np.cos(Bm), np.sin(Bm), np.sin(A) * np.cos(Bm)], -1).reshape(-1, 3)
    pos = 3.0 * np.stack([np.cos(A), np.zeros_like(A), np.sin(A)], -1).reshape(-1, 3) + 0.8 * normal
    i, j = np.meshgrid(np.arange(seg), np.arange(sides), indexing="ij")
    v00 = i * sides + j
    v10 = ((i + 1) % seg) * sides + j
    v01 = i * sides + (j + 1) % sides
    v11 = ((i + 1) % seg) * sides + (j + 1) % sides
    tris = np.concatenate([np.stack([v00, v10, v01], -1).reshape(-1, 3), np.stack([v10, v11, v01], -1).reshape(-1, 3)])
    torus = SceneMesh(pos, tris, normal, "vertex", np.full(3, 0.8), vertex_colours=0.5 + 0.5 * np.abs(normal))
    g = max(2, int(np.sqrt((triangles - len(tris)) / 2)))
    xs = np.linspace(-10, 10, g + 1)
    X, Z = np.meshgrid(xs, xs, indexing="ij")
    fpos = np.stack([X, np.full_like(X, -1.5), Z], -1).reshape(-1, 3)
    fi, fj = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
    f00 = fi * (g + 1) + fj
    ftris = np.concatenate([np.stack([f00, f00 + 1, f00 + g + 1], -1).reshape(-1, 3),
                            np.stack([f00 + 1, f00 + g + 2, f00 + g + 1], -1).reshape(-1, 3)])
    floor = SceneMesh(fpos, ftris, np.tile([0.0, 1.0, 0.0], (len(fpos), 1)), "colour", np.array([0.6, 0.55, 0.5]))
    return Scene(None, [torus, floor], background=np.array([0.3, 0.45, 0.8]), light_towards=np.array([0.3, 0.9, 0.3]) /
                 np.linalg.norm([0.3, 0.9, 0.3]), ambient=0.2)


__all__ = ["benchmark_scene", "capture_faces", "shade_rays"]
