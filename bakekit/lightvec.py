"""Tangent-space light vectors and the DOT3 texture stages of the seed (CONVENTIONS.md §3).

The seed feeds a normal map and a per-vertex light vector into two texture stages::

    stage 1  GL_COMBINE / GL_DOT3_RGB:  out = clamp(4 ((a.r-.5)(b.r-.5) + (a.g-.5)(b.g-.5) + (a.b-.5)(b.b-.5)), 0, 1)
             Arg0 = normal-map texel, Arg1 = primary colour = 0.5 L_ts + 0.5
    stage 2  GL_MODULATE:  out = previous * texture      (GL_DECAL: out = texture, for RGB textures)

and its Cg program computes ``dot(2 N - 1, 2 L - 1) * Color + Ambient`` with no clamp before the
framebuffer clamps the sum. bakekit adds one optional stage after stage 2 for ``ambient`` (``GL_ADD`` of a
constant colour; zero by default, which is the seed exactly).

The light vector at a vertex is ``L_ts = (L.T, L.B, L.N)`` for the unit vector L from the vertex towards the
light (or towards a light at infinity, ``directional``), with ``B = w (N x T)`` (§7). Fixed-function GL
interpolates the encoded colour linearly across a triangle and does not renormalise: near a point light
and over a large triangle the interpolated vector is shorter than 1 and turned (the bench measures it).

Singular places, each with a defined result (never NaN):

* light at a vertex (``|light - p|`` below ``1e-12`` of the scene scale): L_ts = (0, 0, 1), as for a light
  straight above the surface;
* light on or behind the surface: L_ts is encoded as it is (its z is <= 0); DOT3 clamps N.L to 0, the Cg
  program lets it go negative before adding ambient;
* degenerate tangent frame (T zero, not finite or parallel to N): T is replaced by a fixed perpendicular of N
  (world +X projected off N, or world +Y where N is along X) and w = +1; counted in the stats;
* zero or missing normals: the area-weighted normal of the faces around the vertex, welded across UV seams
  (:func:`bakekit.geometry.smooth_normals`), so both sides of a seam get the same normal; where that too is zero,
  L_ts = (0, 0, 1);
* meshes without UVs: no tangent frame exists; the fixed perpendicular frame above is used for every vertex
  (with a warning). L_ts.z = L.N, and hence a flat-normal DOT3, is still exact.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .encode import encode_vectors, normalise_vectors
from .errors import InputError, MeshError, OptionError
from .geometry import smooth_normals
from .raster import pad_texels, texel_coverage
from .summary import BakeSummary
from .tangents import fallback_tangents

TEXENV_MODES = ("modulate", "decal")
PROGRAMS = ("fixed", "cg")
_COINCIDENT = 1e-12


# ---------------------------------------------------------------------------------------------------
# Light vectors over arrays
# ---------------------------------------------------------------------------------------------------


def light_directions(positions: np.ndarray, light, directional: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors from ``positions`` ``(N, 3)`` towards ``light`` ``(3,)``, ``(N, 3) float64``.

    ``directional``: ``light`` is the direction towards a light at infinity (normalised; the zero vector is
    an :class:`OptionError`). Returns ``(L, coincident)`` where ``coincident`` ``(N,) bool`` marks vertices
    the point light sits on; their L is zero.
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    light = np.asarray(light, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(light)):
        raise OptionError(f"light {tuple(light)} is not finite", "light")
    if directional:
        length = float(np.linalg.norm(light))
        if length == 0.0:
            raise OptionError("a directional light needs a non-zero direction", "light")
        return np.broadcast_to(light / length, p.shape).copy(), np.zeros(len(p), dtype=bool)
    d = light[None, :] - p
    length = np.linalg.norm(d, axis=1)
    scale = max(1.0, float(np.abs(p).max(initial=0.0)), float(np.abs(light).max()))
    coincident = length <= _COINCIDENT * scale
    L = d / np.where(coincident, 1.0, length)[:, None]
    L[coincident] = 0.0
    return L, coincident


def tangent_frames(normals: np.ndarray, tangents: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal frames ``T, B, N`` (each ``(V, 3) float64``) from normals and tangents ``(V, 4)`` (xyz, w).

    T is Gram-Schmidt'd off N; ``B = w (N x T)`` (§7). ``tangents=None`` (no UVs) gives the fallback frame for
    every vertex. Returns ``(T, B, N, degenerate)``, ``degenerate (V,) bool`` marking replaced tangents.
    Zero normals stay zero here (callers handle them).
    """
    n = normalise_vectors(normals)
    v = len(n)
    if tangents is None:
        t_raw = np.zeros((v, 3))
        w = np.ones(v)
    else:
        tan = np.asarray(tangents, dtype=np.float64).reshape(v, -1)
        finite = np.all(np.isfinite(tan[:, :3]), axis=1)
        t_raw = np.where(finite[:, None], tan[:, :3], 0.0)  # a tangent with any non-finite part is unusable
        w = np.where(tan[:, 3] < 0, -1.0, 1.0) if tan.shape[1] > 3 else np.ones(v)
        # scale by the largest component first: a tiny tangent (1e-161) would otherwise square into subnormals
        scale = np.max(np.abs(t_raw), axis=1, keepdims=True)
        t_raw = t_raw / np.where(scale > 0, scale, 1.0)
    t_perp = t_raw - np.sum(t_raw * n, axis=1, keepdims=True) * n
    length = np.linalg.norm(t_perp, axis=1)
    raw_length = np.linalg.norm(t_raw, axis=1)
    degenerate = ~(length > 1e-6 * np.maximum(raw_length, 1e-300)) | (raw_length == 0)
    t = np.where(degenerate[:, None], fallback_tangents(n), t_perp / np.where(degenerate, 1.0, length)[:, None])
    w = np.where(degenerate, 1.0, w)
    b = w[:, None] * np.cross(n, t)
    return t, b, n, degenerate


def tangent_light_vectors(
    positions: np.ndarray,
    normals: np.ndarray,
    tangents: np.ndarray | None,
    light,
    directional: bool = False,
    faces: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """Per-vertex unit light vectors in the tangent frame, ``L_ts = (L.T, L.B, L.N)``, ``(V, 3) float64`` (§3).

    ``positions``, ``normals`` ``(V, 3)``; ``tangents`` ``(V, 4)`` or ``None`` (no UVs); ``faces`` ``(F, 3)`` is
    used to rebuild missing or zero normals. Returns ``(L_ts, stats)``; the module docstring lists the
    singular places and their results, and ``stats`` counts each.
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if normals is None:
        if faces is None:
            raise MeshError("mesh has neither normals nor faces to compute them from")
        normals = smooth_normals(p, faces, fallback=None)
    n_in = normalise_vectors(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
    zero_normal = np.linalg.norm(n_in, axis=1) == 0
    if np.any(zero_normal) and faces is not None:
        n_in[zero_normal] = smooth_normals(p, faces, fallback=None)[zero_normal]
        zero_normal = np.linalg.norm(n_in, axis=1) == 0
    t, b, n, degenerate = tangent_frames(n_in, tangents)
    L, coincident = light_directions(p, light, directional)
    L_ts = np.stack([np.sum(L * t, axis=1), np.sum(L * b, axis=1), np.sum(L * n, axis=1)], axis=1)
    undefined = coincident | zero_normal
    L_ts[undefined] = (0.0, 0.0, 1.0)
    stats = {
        "vertices": int(len(p)),
        "light_at_vertex": int(coincident.sum()),
        "behind_surface": int(np.sum(~undefined & (L_ts[:, 2] <= 0.0))),
        "degenerate_tangents": int(np.sum(degenerate & ~zero_normal)) if tangents is not None else 0,
        "zero_normals": int(zero_normal.sum()),
    }
    return L_ts, stats


def encode_light_vectors(L_ts: np.ndarray) -> np.ndarray:
    """``0.5 L + 0.5`` in [0, 1], ``(V, 3) float32`` (§3); the colour ``glColor3f`` receives."""
    return encode_vectors(np.clip(L_ts, -1.0, 1.0))


def pixel_light_vectors(
    positions: np.ndarray, normals: np.ndarray, tangents: np.ndarray | None, light, directional: bool = False
) -> np.ndarray:
    """Exact unit L_ts at interpolated surface points (per pixel or per texel), ``(N, 3) float64``.

    ``positions``, ``normals`` ``(N, 3)`` and ``tangents`` ``(N, 4)`` are interpolated and unnormalised; the
    frame is renormalised as a per-pixel consumer does. Singular places as :func:`tangent_light_vectors`.
    """
    L_ts, _ = tangent_light_vectors(positions, normals, tangents, light, directional)
    return L_ts


# ---------------------------------------------------------------------------------------------------
# The texture stages (§3), over arrays of colours in [0, 1]
# ---------------------------------------------------------------------------------------------------


def dot3_rgb(arg0: np.ndarray, arg1: np.ndarray) -> np.ndarray:
    """``GL_DOT3_RGB``: ``clamp(4 sum((a - .5)(b - .5)), 0, 1)``, ``(..., 3)`` in, ``(...)`` out (§3).

    Written to all three channels by GL; here returned once (broadcast it).
    """
    a = np.asarray(arg0, dtype=np.float32)
    b = np.asarray(arg1, dtype=np.float32)
    d = np.sum((a - np.float32(0.5)) * (b - np.float32(0.5)), axis=-1) * np.float32(4.0)
    return np.clip(d, 0.0, 1.0)


def texenv(previous: np.ndarray, texture: np.ndarray, mode: str = "modulate") -> np.ndarray:
    """Stage 2: ``modulate`` ``previous * texture`` or ``decal`` ``texture`` (RGB textures), ``(..., 3)``."""
    if mode == "modulate":
        return np.asarray(previous, dtype=np.float32) * np.asarray(texture, dtype=np.float32)
    if mode == "decal":
        texture = np.asarray(texture, dtype=np.float32)
        return np.broadcast_to(texture, np.broadcast_shapes(np.shape(previous), texture.shape)).copy()
    raise OptionError(f"unknown texture environment {mode!r}; valid: {', '.join(TEXENV_MODES)}", "texenv")


def fixed_function_dot3(
    normal_texel: np.ndarray, light_colour: np.ndarray, colour: np.ndarray, mode: str = "modulate", ambient=(0.0, 0.0, 0.0)
) -> np.ndarray:
    """The seed's two stages plus an optional ``GL_ADD`` of ``ambient``: ``(..., 3) float32`` in [0, 1] (§3)."""
    stage1 = dot3_rgb(normal_texel, light_colour)[..., None]
    stage2 = texenv(stage1, colour, mode)
    ambient = np.asarray(ambient, dtype=np.float32)
    if np.any(ambient != 0):
        stage2 = np.clip(stage2 + ambient, 0.0, 1.0)
    return stage2


def cg_program(normal_texel: np.ndarray, light_colour: np.ndarray, colour: np.ndarray, ambient=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The seed's Cg fragment program: ``clamp(dot(2N-1, 2L-1) * Color + Ambient, 0, 1)``, ``(..., 3) float32``.

    The dot product is not clamped before ambient is added; only the framebuffer clamps (§3).
    """
    n = np.float32(2.0) * (np.asarray(normal_texel, dtype=np.float32) - np.float32(0.5))
    light = np.float32(2.0) * (np.asarray(light_colour, dtype=np.float32) - np.float32(0.5))
    diffuse = np.sum(n * light, axis=-1, keepdims=True)
    return np.clip(diffuse * np.asarray(colour, dtype=np.float32) + np.asarray(ambient, dtype=np.float32), 0.0, 1.0)


# ---------------------------------------------------------------------------------------------------
# Sources: mesh files and built-in surfaces
# ---------------------------------------------------------------------------------------------------


def with_tangent_frame(mesh, summary: BakeSummary | None = None):
    """``mesh`` with normals and per-vertex tangents: the file's own, else MikkTSpace (§7), splitting vertices
    whose corners disagree; without UVs, the fixed fallback frame (a warning says so)."""
    from dataclasses import replace

    from .geometry import split_vertices_by_corner

    if mesh.normals is None:
        mesh = replace(mesh, normals=smooth_normals(mesh.positions, mesh.faces))
        if summary is not None:
            summary.choices["normals"] = "computed (area-weighted, welded by position)"
    if mesh.tangents is not None:
        if summary is not None:
            builtin = mesh.path is None or not Path(mesh.path).exists()
            summary.choices.setdefault("tangents", "analytic (built-in surface)" if builtin else "from the file")
        return mesh
    if mesh.uvs is None:
        if summary is not None:
            summary.choices["tangents"] = "fallback frame (mesh has no UVs)"
            summary.warn(f"{mesh.path or 'mesh'} has no UVs, so it has no tangent frame; light vectors are in a "
                         "fixed frame around each normal (only their z, L.N, is meaningful)")
        n = normalise_vectors(mesh.normals)
        return replace(mesh, tangents=np.concatenate([fallback_tangents(n), np.ones((len(n), 1))], axis=1))
    from .tangents import mikktspace

    corner = mikktspace(mesh.positions, mesh.normals, mesh.uvs, mesh.faces)
    if summary is not None:
        summary.choices["tangents"] = "MikkTSpace"
    return split_vertices_by_corner(mesh, corner)


# ---------------------------------------------------------------------------------------------------
# UV-space baking (per texel)
# ---------------------------------------------------------------------------------------------------


def uv_coverage(uvs: np.ndarray, faces: np.ndarray, width: int, height: int):
    """Which triangle covers each texel centre in UV space, and where: :func:`bakekit.raster.texel_coverage`
    (edges inclusive; on a shared edge or where islands overlap, the lowest-index triangle).

    Returns ``(face (H, W) int64, -1 where uncovered; bary (H, W, 3) float64)``, row 0 the top row (v near 1).
    """
    return texel_coverage(uvs, faces, width, height)


def bake_light_texture(mesh, light, directional: bool, width: int, height: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """Per-texel light vectors in UV space: ``(encoded (H, W, 3) float32, covered (H, W) bool, stats)``.

    At each covered texel centre (:func:`uv_coverage`) the position, normal and tangent are interpolated and
    L_ts is computed exactly (:func:`pixel_light_vectors`). Uncovered texels are edge-padded by the rule of
    every UV-space bake (:func:`bakekit.raster.pad_texels`: ring by ring, each the renormalised mean of its
    filled neighbours, over the whole texture), so bilinear filtering at island borders does not pull in
    garbage.
    """
    from .raycast import interpolate

    if mesh.uvs is None:
        raise MeshError(f"{mesh.path or 'mesh'}: has no UVs, so a per-texel light-vector texture has no layout")
    face, bary = uv_coverage(mesh.uvs, mesh.faces, width, height)
    covered = face >= 0
    if not covered.any():
        raise InputError(f"{mesh.path or 'mesh'}: no texel centre of a {width}x{height} texture lies inside the UVs")
    idx = np.nonzero(covered.ravel())[0]
    f, b = face.ravel()[idx], bary.reshape(-1, 3)[idx]
    p = interpolate(mesh.positions, mesh.faces, f, b)
    n = interpolate(mesh.normals, mesh.faces, f, b)
    t = interpolate(mesh.tangents, mesh.faces, f, b)
    t[:, 3] = np.where(t[:, 3] < 0, -1.0, 1.0)
    L_ts, stats = tangent_light_vectors(p, n, t, light, directional)
    field = np.zeros((height * width, 3), dtype=np.float64)
    field[idx] = L_ts
    field = field.reshape(height, width, 3)
    if not covered.all():
        field, _ = pad_texels(field, covered, None, renormalise=True, background=(0.0, 0.0, 1.0), inplace=True)
    encoded = encode_light_vectors(field.reshape(-1, 3)).astype(np.float32).reshape(height, width, 3)
    stats = {"texels_covered": int(covered.sum()), **{k: v for k, v in stats.items() if k != "vertices"}}
    return encoded, covered, stats


# ---------------------------------------------------------------------------------------------------
# The file-to-file bake
# ---------------------------------------------------------------------------------------------------


