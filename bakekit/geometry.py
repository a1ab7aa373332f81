"""Mesh geometry over plain arrays: face normals, welded smooth vertex normals, vertices split per corner.

Pure numpy, no file I/O (it sits low in the layers: io, the bakes and the domain modules use it).
Shapes: ``positions (V, 3) float64``, ``faces (F, 3) int64`` counter-clockwise front.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .errors import MeshError


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box ``(lo (3,), hi (3,))`` of ``points (N, 3)`` (N >= 1), column by column: numpy's
    ``points.min(axis=0)`` walks a (N, 3) array through its buffered strided reduction, ~20 times slower
    (10 ms against 0.5 ms for 260k points); the values are the same, a minimum being exact."""
    points = np.asarray(points)
    lo = np.array([points[:, k].min() for k in range(points.shape[1])])
    hi = np.array([points[:, k].max() for k in range(points.shape[1])])
    return lo, hi


def split_vertices_by_corner(mesh, corner_tangents: np.ndarray):
    """Duplicate vertices whose corners carry different tangents, so a per-vertex tangent is exact.

    ``corner_tangents``: ``(F, 3, 4)`` per-corner tangents (MikkTSpace's output, §7). Returns a new mesh
    whose ``tangents`` hold them per vertex; each new vertex copies its original's other attributes.
    Vertices come out ordered by original index, then by tangent value (deterministic); a vertex whose
    corners all agree keeps a single copy.
    """
    corner_tangents = np.asarray(corner_tangents, dtype=np.float64).reshape(-1, 3, 4)
    if corner_tangents.shape[0] != mesh.n_faces:
        raise MeshError(f"{mesh.path or 'mesh'}: {corner_tangents.shape[0]} faces of tangents for "
                        f"{mesh.n_faces} faces")
    vid = mesh.faces.reshape(-1)
    t = corner_tangents.reshape(-1, 4)
    keys = np.column_stack([vid.astype(np.float64), t])
    keys = keys + 0.0  # -0.0 and 0.0 are the same tangent
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    source = unique[:, 0].astype(np.int64)

    def take(a):
        return None if a is None else a[source]

    return replace(mesh, positions=mesh.positions[source], faces=inverse.reshape(-1, 3), normals=take(mesh.normals),
                   uvs=take(mesh.uvs), tangents=unique[:, 1:], colors=take(mesh.colors))


def face_normals(positions: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals ``(F, 3)`` and face areas ``(F,)``; a degenerate face gets (0, 0, 0) and area 0."""
    p = np.asarray(positions, dtype=np.float64)[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    n = np.divide(cross, double_area[:, None], out=np.zeros_like(cross), where=double_area[:, None] > 0)
    return n, 0.5 * double_area


def smooth_normals(positions: np.ndarray, faces: np.ndarray,
                   fallback: tuple[float, float, float] | None = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Area-weighted vertex normals ``(V, 3)``, welded across vertices with exactly equal positions.

    Welding by position means a UV seam (duplicated vertices) is not a hard edge. A vertex touched only
    by degenerate faces gets ``fallback``, (0, 0, 1) by default so nothing downstream sees NaN;
    ``fallback=None`` leaves it (0, 0, 0), for callers that define their own result there.
    """
    positions = np.asarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    _, weld = np.unique(positions + 0.0, axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    p = positions[faces]
    area_normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # |.| = 2 area: area weighting
    corner_vertex = weld[faces].reshape(-1)
    corner_normal = np.repeat(area_normal, 3, axis=0)
    total = np.column_stack([np.bincount(corner_vertex, weights=corner_normal[:, k], minlength=weld.max() + 1)
                             for k in range(3)])
    n = total[weld]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    if fallback is not None:
        out[length[:, 0] == 0] = fallback
    return out


def fan_triangles(corner_vertices: np.ndarray, corner_counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of polygons as fans from their first corner: ``(0, i, i + 1)``, i = 1 .. k - 2.

    ``corner_vertices (C,) int64``: every polygon's corners in order, one polygon after another;
    ``corner_counts (P,) int64``: corners per polygon (polygons of 0, 1 or 2 corners give no triangle).
    Returns ``(triangles (T, 3) int64, polygon (T,) int64)``, the source polygon of each triangle, in order.
    """
    corner_vertices = np.asarray(corner_vertices, dtype=np.int64).reshape(-1)
    corner_counts = np.asarray(corner_counts, dtype=np.int64).reshape(-1)
    if len(corner_counts) and np.all(corner_counts == 3):
        return corner_vertices.reshape(-1, 3), np.arange(len(corner_counts))
    first = np.cumsum(corner_counts) - corner_counts
    per = np.maximum(corner_counts - 2, 0)
    polygon = np.repeat(np.arange(len(corner_counts)), per)
    i = np.arange(len(polygon)) - np.repeat(np.cumsum(per) - per, per)
    base = first[polygon]
    return (np.column_stack([corner_vertices[base], corner_vertices[base + i + 1], corner_vertices[base + i + 2]]),
            polygon)
