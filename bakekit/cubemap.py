"""Cube maps for ``GL_TEXTURE_CUBE_MAP``: face tables, layouts, resampling, files (CONVENTIONS.md §4-§6).

In memory a cube map is ``faces``: ``(6, N, N, C) float32`` in the order +X, -X, +Y, -Y, +Z, -Z, each face
laid out exactly as OpenGL's Table 8.19 wants it uploaded: ``faces[f, j, i]`` is column i, row j, at
``s = (i + 0.5)/N``, ``t = (j + 0.5)/N``; row 0 is t = 0 and is uploaded first (no flip, §4). Every reader
turns its layout into that array and every writer turns that array into its layout, so the orientation of
a cross, a strip, an OpenEXR cube or a panorama is decided in one table each, below.

Environments are radiance: linear light. Integer (8/16-bit) colour images are sRGB-encoded, so they are
decoded on read and encoded on write unless ``linear=True`` (``--linear``) says the values are data.

Value policy (HDR): NaN becomes 0, +inf and values above 65504 become 65504 (the largest half, so a half
EXR stays finite), negative values and -inf become 0 (negative radiance is not light); the summary counts
each kind. Bicubic results are clamped to the range of their 16 taps, so resampling creates no new
extremes (no ringing below 0 next to a bright sun).
"""
from __future__ import annotations

import json
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import conventions as conv
from .conventions import CUBE_FACES, CUBE_FACE_NAMES, cube_face_direction
from .encode import linear_to_srgb, srgb_to_linear  # noqa: F401 (re-exported for callers of cubemap)
from .errors import BakeError, InputError, OptionError
from .parallel import map_blocks, row_blocks
from .progress import report
from .sampling import (bilinear_latlong_grid, check_faces, latlong_side_face_coordinates,  # noqa: F401
                       pad_panorama, sample_cube, sample_latlong, sample_latlong_frac)
from .summary import BakeSummary

HALF_MAX = 65504.0
_BLOCK = 32_768  # samples per block of a resampling loop: small temporaries, reused, no page faults
FILTERS = ("nearest", "bilinear", "bicubic", "area")
SOURCE_KINDS = ("latlong", "hcross", "vcross", "hstrip", "vstrip", "faces", "exr-cube")
TARGET_KINDS = ("faces", "hcross", "vcross", "hstrip", "vstrip", "latlong", "sphere", "exr-cube")
FACE_FORMATS = ("exr", "png", "hdr")
FACE_EXTENSIONS = {"exr": ".exr", "png": ".png", "hdr": ".hdr"}
READ_EXTENSIONS = (".exr", ".png", ".hdr", ".tif", ".tiff", ".tga", ".jpg", ".jpeg")
MANIFEST = "cubemap.json"

# File stems of the six faces, in the GL order +X, -X, +Y, -Y, +Z, -Z (``--names``).
NAME_SCHEMES: dict[str, tuple[str, ...]] = {
    "posx": CUBE_FACE_NAMES,  # posx negx posy negy posz negz (bakekit's default)
    "px": ("px", "nx", "py", "ny", "pz", "nz"),  # three.js examples
    "right": ("right", "left", "top", "bottom", "front", "back"),  # skybox tutorials: front = +Z
}

# ---------------------------------------------------------------------------------------------------
# Layouts: crosses and strips, as data. Each cell is (face, column, row, turn) on a grid of N x N cells;
# turn 2 means the face is stored rotated by 180 degrees. Faces are stored in their GL orientation
# (row 0 = t = 0 at the top of the cell), so every shared edge of the cross is continuous:
#
#   hcross (4 x 3)              vcross (3 x 4)         hstrip (6 x 1)              vstrip (1 x 6)
#   .    +Y   .    .            .    +Y   .            +X -X +Y -Y +Z -Z           +X
#   -X   +Z   +X   -Z           -X   +Z   +X                                       -X
#   .    -Y   .    .            .    -Y   .                                        +Y
#                               .    -Z*  .            * -Z turned 180 degrees     -Y
#                                                        so -Y/-Z share an edge    +Z
#                                                                                  -Z
# (the cmft / CubeMapGen crosses; empty cells are written as 0).
# ---------------------------------------------------------------------------------------------------
PX, NX, PY, NY, PZ, NZ = range(6)


@dataclass(frozen=True)
class Layout:
    columns: int
    rows: int
    cells: tuple[tuple[int, int, int, int], ...]  # (face, column, row, turn)


LAYOUTS: dict[str, Layout] = {
    "hcross": Layout(4, 3, ((PY, 1, 0, 0), (NX, 0, 1, 0), (PZ, 1, 1, 0), (PX, 2, 1, 0), (NZ, 3, 1, 0), (NY, 1, 2, 0))),
    "vcross": Layout(3, 4, ((PY, 1, 0, 0), (NX, 0, 1, 0), (PZ, 1, 1, 0), (PX, 2, 1, 0), (NY, 1, 2, 0), (NZ, 1, 3, 2))),
    "hstrip": Layout(6, 1, tuple((f, f, 0, 0) for f in range(6))),
    "vstrip": Layout(1, 6, tuple((f, 0, f, 0) for f in range(6))),
}

# OpenEXR's single-file cube (``envmap = cube``): six N x N faces stacked vertically, +X first, each in
# OpenEXR's own orientation (ImfEnvmap.cpp, CubeMap::pixelPosition and CubeMap::direction). Worked out
# from that source: a texel at (row r, column c) of OpenEXR's +X face looks along (1, -T_r, S_c), where
# S_c = 2(c + .5)/N - 1 and T_r = 2(r + .5)/N - 1, while GL's +X texel (i, j) looks along (1, -T_j, -S_i).
# So the four side faces are GL's faces mirrored left-right and the two caps are GL's mirrored top-bottom:
#
#   face   OpenEXR texel (r, c) looks along   as GL's face
#   +X     (1, -T_r,  S_c)                    columns reversed
#   -X     (-1, -T_r, -S_c)                   columns reversed
#   +Y     (S_c, 1, -T_r)                     rows reversed
#   -Y     (S_c, -1, T_r)                     rows reversed
#   +Z     (-S_c, -T_r, 1)                    columns reversed
#   -Z     (S_c, -T_r, -1)                    columns reversed
EXR_CUBE_FLIP = ("columns", "columns", "rows", "rows", "columns", "columns")


def _exr_face_from_gl(face: np.ndarray, index: int) -> np.ndarray:
    return face[:, ::-1] if EXR_CUBE_FLIP[index] == "columns" else face[::-1, :]


_exr_face_to_gl = _exr_face_from_gl  # each flip is its own inverse


def exr_cube_face_direction(face: int, size: int) -> np.ndarray:
    """OpenEXR's direction through texel centres of its cube face ``face``: ``(N, N, 3) float64``, unnormalised.

    From ImfEnvmap.cpp (``CubeMap::direction`` with ``pixelPosition``'s placement), with texel centres at
    (i + 0.5)/N rather than OpenEXR's edge-inclusive i/(N-1). Used by tests to check :data:`EXR_CUBE_FLIP`.
    """
    st = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    S = np.broadcast_to(st[None, :], (size, size))
    T = np.broadcast_to(st[:, None], (size, size))
    one = np.ones((size, size))
    table = {
        PX: (one, -T, S), NX: (-one, -T, -S), PY: (S, one, -T),
        NY: (S, -one, T), PZ: (-S, -T, one), NZ: (S, -T, -one),
    }
    return np.stack(table[face], axis=-1)


# ---------------------------------------------------------------------------------------------------
# Colour: which channels the sRGB transfer (bakekit.encode) applies to
# ---------------------------------------------------------------------------------------------------


def _colour_channels(nchannels: int) -> slice:
    """Which channels carry colour (the rest, an alpha, stay linear): RGB of RGB(A), Y of Y(A)."""
    return slice(0, 1) if nchannels <= 2 else slice(0, 3)


def _apply_transfer(pixels: np.ndarray, fn) -> np.ndarray:
    out = np.array(pixels, dtype=np.float32, copy=True)
    sl = _colour_channels(out.shape[-1])
    out[..., sl] = fn(out[..., sl])
    return out


def sanitise_radiance(pixels: np.ndarray) -> tuple[np.ndarray, dict]:
    """Apply the module's value policy; return ``(pixels float32, counts)``.

    NaN -> 0, +inf and values > 65504 -> 65504, negatives and -inf -> 0. ``counts`` has the number of
    values changed per kind (``nan``, ``inf``, ``over_half``, ``negative``); all zero for clean input.
    """
    px = np.asarray(pixels, dtype=np.float32)
    counts = {"nan": 0, "inf": 0, "over_half": 0, "negative": 0}
    lo, hi = (px.min(), px.max()) if px.size else (0.0, 0.0)
    if lo >= 0.0 and hi <= HALF_MAX:  # NaN fails both comparisons: clean input costs two passes
        return np.ascontiguousarray(px), counts
    nan = np.isnan(px)
    posinf = np.isposinf(px)
    counts = {"nan": int(nan.sum()), "inf": int(posinf.sum() + np.isneginf(px).sum()),
              "over_half": int(((px > HALF_MAX) & ~posinf).sum()), "negative": int((px < 0).sum())}
    px = np.nan_to_num(px, nan=0.0, posinf=HALF_MAX, neginf=0.0)
    np.clip(px, 0.0, HALF_MAX, out=px)
    return np.ascontiguousarray(px), counts


# ---------------------------------------------------------------------------------------------------
# Lookups live in bakekit.sampling (one copy each); the names below stay importable from here
# ---------------------------------------------------------------------------------------------------
_check_faces = check_faces


def yaw_matrix(yaw_deg: float) -> np.ndarray:
    """Rotation by ``yaw_deg`` about +Y (right-handed: +Z turns towards +X), ``(3, 3) float64``."""
    a = math.radians(yaw_deg)
    ca, sa = math.cos(a), math.sin(a)
    return np.array([[ca, 0.0, sa], [0.0, 1.0, 0.0], [-sa, 0.0, ca]])


# ---------------------------------------------------------------------------------------------------
# Environments: a source that can be sampled along directions
# ---------------------------------------------------------------------------------------------------


@dataclass
class Environment:
    """A source environment: a panorama (``kind="latlong"``) or a cube (``faces``), plus a yaw."""

    kind: str  # "latlong" or "cube"
    pixels: np.ndarray  # (H, W, C) panorama or (6, N, N, C) faces, linear float32
    convention: str = "openexr"
    yaw_deg: float = 0.0

    @property
    def channels(self) -> int:
        return self.pixels.shape[-1]

    @property
    def texel_angle(self) -> float:
        """Angle one source texel subtends where it is largest (equator / face centre), radians."""
        if self.kind == "latlong":
            return 2.0 * math.pi / self.pixels.shape[1]
        return 2.0 / self.pixels.shape[1]

    def default_face_size(self) -> int:
        """The face size the source supports: a quarter of a panorama's width (at most half its height),
        or the source's own face size."""
        if self.kind == "latlong":
            h, w = self.pixels.shape[:2]
            return max(1, int(round(min(w / 4.0, h / 2.0))))
        return self.pixels.shape[1]

    def padded(self) -> np.ndarray | None:
        """The panorama with a 2-texel wrap-and-pole border (:func:`pad_panorama`), made once; None for
        odd widths, which take the general path."""
        if self.kind != "latlong" or self.pixels.shape[1] % 2 or self.pixels.shape[0] < 2:
            return None
        if getattr(self, "_padded", None) is None:
            self._padded = pad_panorama(self.pixels, 2)
        return self._padded

    def coarser(self) -> Environment | None:
        """The environment at half the resolution, each texel the solid-angle-weighted mean of the 2 x 2 it
        covers (a panorama's rows weighted by cos(latitude), a face's texels by their solid angle); None
        when a side is odd or already 1. Made once; used by ``area`` when k would exceed 16."""
        if getattr(self, "_coarser", None) is not None:
            return self._coarser
        px = self.pixels
        if self.kind == "latlong":
            h, w = px.shape[:2]
            if h % 2 or w % 2 or h < 2 or w < 2:
                return None
            lat = np.pi * (0.5 - (np.arange(h) + 0.5) / h)
            wr = np.cos(lat).astype(np.float32)[:, None, None]
            pairs = (px * wr).reshape(h // 2, 2, w // 2, 2, -1).sum(axis=(1, 3))
            norm = (wr[:, 0, 0].reshape(h // 2, 2).sum(axis=1) * 2)[:, None, None]
            half = (pairs / norm).astype(np.float32)
        else:
            n = px.shape[1]
            if n % 2 or n < 2:
                return None
            st = (np.arange(n) + 0.5) / n * 2 - 1
            r2 = 1 + st[None, :] ** 2 + st[:, None] ** 2
            wt = (1 / (r2 * np.sqrt(r2))).astype(np.float32)[None, :, :, None]
            pairs = (px * wt).reshape(6, n // 2, 2, n // 2, 2, -1).sum(axis=(2, 4))
            norm = wt[0, :, :, 0].reshape(n // 2, 2, n // 2, 2).sum(axis=(1, 3))[None, :, :, None]
            half = (pairs / norm).astype(np.float32)
        self._coarser = Environment(self.kind, np.ascontiguousarray(half), self.convention, self.yaw_deg)
        return self._coarser

    def sample(self, directions: np.ndarray, filter: str) -> np.ndarray:
        """Radiance ``(..., C) float32`` along world ``directions`` ``(..., 3)``; ``area`` samples bilinearly
        (the caller supersamples)."""
        d = np.asarray(directions, dtype=np.float64)
        if self.yaw_deg:
            d = d @ yaw_matrix(self.yaw_deg)  # out(d) = src(R^-1 d): R^-1 d = R^T d, as rows d @ R
        f = "bilinear" if filter == "area" else filter
        if self.kind == "latlong":
            return sample_latlong(self.pixels, d, f, self.convention, self.padded() if f == "bicubic" else None)
        return sample_cube(self.pixels, d, f, seamless=True)


# ---------------------------------------------------------------------------------------------------
# Output grids: where each output texel looks, and its solid-angle weight
# ---------------------------------------------------------------------------------------------------


def _face_grid(face: int, n: int, rows: slice, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directions ``(R, N, K, 3)`` and weights ``(R, N, K)`` of sub-samples of face texels in ``rows``.

    With one sample per texel (K = 1) the directions are float32, built straight from Table 8.19: they are
    texture-lookup coordinates, the precision GL uses, and the resampling hot path.
    """
    j = np.arange(n)[rows].astype(np.float64)
    i = np.arange(n, dtype=np.float64)
    ox, oy = offsets[:, 0], offsets[:, 1]
    sc = (i[None, :, None] + ox[None, None, :]) / n * 2.0 - 1.0
    tc = (j[:, None, None] + oy[None, None, :]) / n * 2.0 - 1.0
    if offsets.shape[0] == 1:
        f = CUBE_FACES[face]
        d = np.empty((len(j), n, 1, 3), dtype=np.float32)
        d[..., f.major_axis] = f.major_sign
        d[..., f.sc_axis] = (f.sc_sign * sc).astype(np.float32)
        d[..., f.tc_axis] = (f.tc_sign * tc).astype(np.float32)
        return d, None
    sc, tc = np.broadcast_arrays(sc, tc)
    d = cube_face_direction(face, sc, tc)
    r2 = 1.0 + sc * sc + tc * tc
    weight = 1.0 / (r2 * np.sqrt(r2))  # d(solid angle) / d(sc) d(tc)
    return d, weight


class FaceGrid:
    """The output grid of cube face ``face`` at ``size`` per side: ``grid(rows, offsets)`` is
    :func:`_face_grid`; ``side_face`` (the face, or None for the caps ±Y) lets a resampling take the
    per-column path (:func:`_side_face_bilinear`) where it gives the same values."""

    def __init__(self, face: int, size: int):
        self.face, self.size = int(face), int(size)
        self.side_face = None if CUBE_FACES[self.face].major_axis == 1 else self.face

    def __call__(self, rows: slice, offsets: np.ndarray):
        return _face_grid(self.face, self.size, rows, offsets)


def _latlong_grid(height: int, width: int, rows: slice, offsets: np.ndarray, convention: str):
    j = np.arange(height)[rows].astype(np.float64)
    i = np.arange(width, dtype=np.float64)
    xf = (i[None, :, None] + offsets[None, None, :, 0]) / width
    yf = (j[:, None, None] + offsets[None, None, :, 1]) / height
    xf, yf = np.broadcast_arrays(xf, yf)
    d = conv.latlong_to_direction(xf, yf, convention)
    if offsets.shape[0] == 1:
        return d, None
    return d, np.cos(np.pi * (yf - 0.5))


def sphere_map_direction(s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The eye-space reflection vector a ``GL_SPHERE_MAP`` texel (s, t) stands for, ``(..., 3) float64``.

    The inverse of :func:`bakekit.conventions.sphere_map_st` (§5): with ``x = 2s - 1``, ``y = 2t - 1`` and
    ``n = (x, y, sqrt(1 - x^2 - y^2))`` the mirror-sphere normal, ``r = (2 n_z x, 2 n_z y, 2 n_z^2 - 1)``.
    Outside the unit disc the texel takes the rim's direction (0, 0, -1), so filtering at the rim is right.
    """
    x = 2.0 * np.asarray(s, dtype=np.float64) - 1.0
    y = 2.0 * np.asarray(t, dtype=np.float64) - 1.0
    rho2 = x * x + y * y
    nz = np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))
    d = np.stack([2 * nz * x, 2 * nz * y, 2 * nz * nz - 1.0], axis=-1)
    return np.where((rho2 <= 1.0)[..., None], d, np.array([0.0, 0.0, -1.0]))


def _sphere_grid(size: int, rows: slice, offsets: np.ndarray):
    # A sphere map is a 2D texture: row 0 of the file is the top, t = 1 (CONVENTIONS.md §1, v up).
    j = np.arange(size)[rows].astype(np.float64)
    i = np.arange(size, dtype=np.float64)
    s = (i[None, :, None] + offsets[None, None, :, 0]) / size
    t = 1.0 - (j[:, None, None] + offsets[None, None, :, 1]) / size
    s, t = np.broadcast_arrays(s, t)
    return sphere_map_direction(s, t), (None if offsets.shape[0] == 1 else np.ones(s.shape))


def _subsample_offsets(k: int) -> np.ndarray:
    a = (np.arange(k) + 0.5) / k
    ox, oy = np.meshgrid(a, a)
    return np.stack([ox.ravel(), oy.ravel()], axis=-1)


def _resample_plan(env: Environment, out_angle: float, filter: str) -> tuple[Environment, np.ndarray]:
    """The environment to read (a coarser level for ``area`` when needed) and the sub-sample offsets
    ``(K, 2)`` of each output texel. Builds the environment's cached levels here, in one thread, before
    row blocks on the pool share it.

    ``area`` supersamples each output texel k x k times, k = ceil(output texel angle / source texel angle)
    (at most 16), weighting by solid angle; the other filters take one sample at the texel centre.
    """
    k = 1
    if filter == "area":
        # at most 16 x 16 samples per output texel. Where an output texel spans more than 32 source texels,
        # first halve the source (a mip level, each texel the solid-angle mean of four) until it spans at
        # most 32: the 16 samples then lie at most 2 source texels apart and their bilinear taps see every
        # texel. (Halving sooner blurs across output texel edges; measured on a ripple: 32 is the better
        # threshold, 0.002 against 0.017 for 16, and 0.12 without a mip.)
        while math.ceil(out_angle / env.texel_angle - 1e-9) > 32 and env.coarser() is not None:
            env = env.coarser()
        k = int(min(16, max(1, math.ceil(out_angle / env.texel_angle - 1e-9))))
    if filter == "bicubic":
        env.padded()
    return env, _subsample_offsets(k)


def _block_rows(height: int, k2: int) -> int:
    """Rows per block of a resampling: about :data:`_BLOCK` samples (rows of ``height`` texels, ``k2``
    sub-samples each)."""
    return max(1, int(_BLOCK // max(1, max(1, height) * k2)))


def _side_face_bilinear(env: Environment, face: int, n: int, rows: slice) -> np.ndarray:
    """The hot path of panorama -> faces: bilinear, one sample per texel, no yaw, a side face (±X, ±Z).
    The same values as ``env.sample`` on :func:`_face_grid`'s directions (the same float32 operations per
    texel), with the longitude and ``hypot`` computed once per column instead of once per texel."""
    f = CUBE_FACES[face]
    sc = (np.arange(n, dtype=np.float64) + 0.5) / n * 2.0 - 1.0
    tc = (np.arange(n)[rows].astype(np.float64) + 0.5) / n * 2.0 - 1.0
    x_frac, y_frac = latlong_side_face_coordinates(f.major_axis, f.major_sign, f.sc_axis,
                                                   (f.sc_sign * sc).astype(np.float32),
                                                   (f.tc_sign * tc).astype(np.float32), env.convention)
    return bilinear_latlong_grid(env.pixels, x_frac, y_frac)


def _resample_rows(env: Environment, grid, rows: slice, offsets: np.ndarray, filter: str) -> np.ndarray:
    """``env`` on output rows ``rows`` of ``grid(rows, offsets) -> (dirs, weights)``: ``(R, W, C) float32``."""
    face = getattr(grid, "side_face", None)
    if (face is not None and offsets.shape[0] == 1 and filter in ("bilinear", "area") and env.kind == "latlong"
            and not env.yaw_deg):
        return _side_face_bilinear(env, face, grid.size, rows)
    d, wgt = grid(rows, offsets)
    vals = env.sample(d, filter)  # (R, W, K, C)
    if offsets.shape[0] == 1:
        return vals.reshape(vals.shape[0], vals.shape[1], vals.shape[3])
    wgt = wgt.astype(np.float32)
    return np.einsum("rwkc,rwk->rwc", vals, wgt) / wgt.sum(axis=-1)[..., None]


def _resample(env: Environment, grid, height: int, out_angle: float, filter: str, progress=None,
              progress_range=(0.0, 1.0), out: np.ndarray | None = None) -> np.ndarray:
    """Evaluate ``env`` on an output ``grid(rows, offsets) -> (dirs, weights)`` of ``height`` rows, in this
    thread (a caller that runs one of these per thread: the pipelined face writer)."""
    env, offsets = _resample_plan(env, out_angle, filter)
    blocks = row_blocks(height, _block_rows(height, offsets.shape[0]))
    for r0, r1 in blocks:
        block_out = _resample_rows(env, grid, slice(r0, r1), offsets, filter)
        if out is None:
            out = np.empty((height,) + block_out.shape[1:], dtype=np.float32)
        out[r0:r1] = block_out
        lo, hi = progress_range
        report(progress, lo + (hi - lo) * r1 / height)
    return out


def _resample_pooled(env: Environment, grids, height: int, width: int, out_angle: float, filter: str,
                     progress=None, threads: int | None = None) -> np.ndarray:
    """Evaluate ``env`` on ``len(grids)`` output images of ``height x width`` texels, ``(G, H, W, C)
    float32``: ``grids[g](rows, offsets) -> (dirs, weights)``; row blocks of every image on the one pool
    (:func:`bakekit.parallel.map_blocks`). The blocks are those of :func:`_resample`, so are the values."""
    env, offsets = _resample_plan(env, out_angle, filter)
    out = np.empty((len(grids), height, width, env.channels), dtype=np.float32)
    step = _block_rows(height, offsets.shape[0])
    blocks = [(g, r0, r1) for g in range(len(grids)) for r0, r1 in row_blocks(height, step)]

    def block(g, r0, r1):
        out[g, r0:r1] = _resample_rows(env, grids[g], slice(r0, r1), offsets, filter)

    map_blocks(block, blocks, threads=threads, progress=progress)
    return out


def environment_to_faces(env: Environment, size: int, filter: str = "bilinear", progress=None,
                         threads: int | None = None) -> np.ndarray:
    """Six ``size x size`` faces ``(6, N, N, C) float32`` of ``env`` (§4): row blocks of all six faces on
    the one pool (``threads``: its size, default every available CPU)."""
    _check_filter(filter)
    grids = [FaceGrid(face, size) for face in range(6)]
    return _resample_pooled(env, grids, size, size, 2.0 / size, filter, progress, threads)


def environment_to_latlong(env: Environment, width: int, height: int, filter: str = "bilinear",
                           convention: str = "openexr", progress=None) -> np.ndarray:
    """A ``height x width`` panorama ``(H, W, C) float32`` of ``env`` in ``convention`` (§6)."""
    _check_filter(filter)
    grid = [lambda rows, off: _latlong_grid(height, width, rows, off, convention)]
    return _resample_pooled(env, grid, height, width, 2.0 * math.pi / width, filter, progress)[0]


def environment_to_sphere(env: Environment, size: int, filter: str = "bilinear", progress=None) -> np.ndarray:
    """A ``size x size`` ``GL_SPHERE_MAP`` image ``(S, S, C) float32``; the eye looks along -Z (§5).

    Row 0 of the result is the top of the picture (t = 1); a consumer uploads it bottom row first, as any
    2D texture with v up (§1).
    """
    _check_filter(filter)
    grid = [lambda rows, off: _sphere_grid(size, rows, off)]
    return _resample_pooled(env, grid, size, size, 2.0 * math.pi / size, filter, progress)[0]


def _check_filter(filter: str) -> None:
    if filter not in FILTERS:
        raise OptionError(f"unknown filter {filter!r}; valid: {', '.join(FILTERS)}", "--filter")


# ---------------------------------------------------------------------------------------------------
# Layouts <-> faces
# ---------------------------------------------------------------------------------------------------


def faces_to_layout(faces: np.ndarray, layout: str) -> np.ndarray:
    """Arrange ``faces (6, N, N, C)`` in a cross or strip (:data:`LAYOUTS`); empty cells are 0."""
    faces = _check_faces(faces)
    lay = LAYOUTS[layout]
    n, c = faces.shape[1], faces.shape[3]
    out = np.zeros((lay.rows * n, lay.columns * n, c), dtype=np.float32)
    for face, col, row, turn in lay.cells:
        img = faces[face][::-1, ::-1] if turn == 2 else faces[face]
        out[row * n:(row + 1) * n, col * n:(col + 1) * n] = img
    return out


def layout_to_faces(image: np.ndarray, layout: str, name: str = "image") -> np.ndarray:
    """Cut ``image (H, W, C)`` in layout ``layout`` into ``faces (6, N, N, C)``; its size must fit exactly."""
    lay = LAYOUTS[layout]
    h, w = image.shape[:2]
    if w % lay.columns or h % lay.rows or w // lay.columns != h // lay.rows:
        raise InputError(
            f"{name}: {w}x{h} is not a {layout} of square faces ({lay.columns}x{lay.rows} cells of N x N)"
        )
    n = w // lay.columns
    faces = np.empty((6, n, n, image.shape[2]), dtype=np.float32)
    for face, col, row, turn in lay.cells:
        cell = image[row * n:(row + 1) * n, col * n:(col + 1) * n]
        faces[face] = cell[::-1, ::-1] if turn == 2 else cell
    return faces


def faces_to_exr_cube(faces: np.ndarray) -> np.ndarray:
    """OpenEXR's single-file cube ``(6N, N, C)``: faces stacked +X first, each in OpenEXR's orientation."""
    faces = _check_faces(faces)
    return np.concatenate([_exr_face_from_gl(faces[k], k) for k in range(6)], axis=0)


def exr_cube_to_faces(image: np.ndarray, name: str = "image") -> np.ndarray:
    h, w = image.shape[:2]
    if h != 6 * w:
        raise InputError(f"{name}: an OpenEXR cube map is N wide and 6N tall, not {w}x{h}")
    return np.stack([_exr_face_to_gl(image[k * w:(k + 1) * w], k) for k in range(6)]).astype(np.float32)


# ---------------------------------------------------------------------------------------------------
# Reading sources
# ---------------------------------------------------------------------------------------------------


@dataclass
class Source:
    """What a reader found: the environment (linear), where it came from, and what was guessed."""

    env: Environment
    kind: str  # one of SOURCE_KINDS
    guessed: bool
    inputs: list[str]
    is_integer: bool  # all inputs 8/16-bit (then faces default to PNG)
    depth: str
    counts: dict


def guess_kind(width: int, height: int, attributes: dict | None = None) -> str | None:
    """The layout of a ``width x height`` image from its envmap attribute or aspect ratio, else None."""
    tf = str((attributes or {}).get("textureformat", ""))
    if tf.startswith("CubeFace"):
        return "exr-cube"
    if tf.startswith("LatLong"):
        return "latlong"
    ratios = {(2, 1): "latlong", (4, 3): "hcross", (3, 4): "vcross", (6, 1): "hstrip", (1, 6): "vstrip"}
    for (a, b), kind in ratios.items():
        if width * b == height * a:
            return kind
    return None


def _face_paths_in(folder: Path, names: str | None) -> tuple[list[Path], str]:
    manifest = folder / MANIFEST
    if manifest.is_file():
        try:
            data = json.loads(manifest.read_text())
            files = [folder / f["file"] for f in data["faces"]]
        except (ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{manifest}: not a bakekit cube-map manifest ({exc})") from None
        if len(files) != 6:
            raise InputError(f"{manifest}: lists {len(files)} faces, not 6")
        return files, "manifest"
    schemes = [names] if names else list(NAME_SCHEMES)
    for scheme in schemes:
        for ext in READ_EXTENSIONS:
            paths = [folder / f"{stem}{ext}" for stem in NAME_SCHEMES[scheme]]
            if all(p.is_file() for p in paths):
                return paths, scheme
        for ext in READ_EXTENSIONS:
            present = [p for p in (folder / f"{stem}{ext}" for stem in NAME_SCHEMES[scheme]) if p.is_file()]
            if present:
                missing = [p.name for p in (folder / f"{s}{ext}" for s in NAME_SCHEMES[scheme]) if not p.is_file()]
                raise InputError(f"{folder}: face files missing: {', '.join(missing)}")
    valid = "; ".join(" ".join(v) for v in NAME_SCHEMES.values())
    raise InputError(f"{folder}: no {MANIFEST} and no six face files named {valid}")


def load_source(path: str | os.PathLike, kind: str | None = None, names: str | None = None, linear: bool = False,
                convention: str = "openexr", yaw_deg: float = 0.0, max_pixels: int | None = None) -> Source:
    """Read a panorama, a cross or strip, an OpenEXR cube or a folder of six faces into a linear :class:`Source`.

    ``kind`` (``--from``) is guessed when None: a folder is ``faces``; a file by its envmap attribute, then
    its aspect ratio (2:1 latlong, 4:3 hcross, 3:4 vcross, 6:1 hstrip, 1:6 vstrip).
    """
    from .io.images import DEFAULT_MAX_PIXELS, read_image

    max_pixels = max_pixels or DEFAULT_MAX_PIXELS
    if kind is not None and kind not in SOURCE_KINDS:
        raise OptionError(f"unknown source layout {kind!r}; valid: {', '.join(SOURCE_KINDS)}", "--from")
    if names is not None and names not in NAME_SCHEMES:
        raise OptionError(f"unknown face naming {names!r}; valid: {', '.join(NAME_SCHEMES)}", "--names")
    conv._check_convention(convention)
    p = Path(path)
    if p.name == MANIFEST and p.is_file():  # the manifest stands for its folder
        p = p.parent
    guessed = False
    if p.is_dir() or kind == "faces":
        if kind not in (None, "faces"):
            raise OptionError(f"{p}: is a folder, which holds faces, not a {kind}", "--from")
        if not p.is_dir():
            raise InputError(f"{p}: --from faces takes a folder of six face files")
        guessed = kind is None
        kind = "faces"
        paths, how = _face_paths_in(p, names)
        images = [read_image(q, max_pixels=max_pixels) for q in paths]
        first = images[0]
        for q, im in zip(paths, images):
            if im.width != im.height:
                raise InputError(f"{q}: a cube face must be square, not {im.width}x{im.height}")
            if (im.width, im.pixels.shape[2]) != (first.width, first.pixels.shape[2]):
                raise InputError(
                    f"{q}: is {im.width}x{im.height} with {im.pixels.shape[2]} channels, but {paths[0].name} is "
                    f"{first.width}x{first.height} with {first.pixels.shape[2]}: faces must match"
                )
        pixels = np.stack([im.pixels for im in images])
        is_integer = all(im.is_integer for im in images)
        depth = first.depth
        inputs = [str(q) for q in paths] + ([str(p / MANIFEST)] if how == "manifest" else [])
    else:
        image = read_image(p, max_pixels=max_pixels)
        if kind is None:
            kind = guess_kind(image.width, image.height, image.attributes)
            if kind is None:
                raise OptionError(
                    f"{p}: cannot tell the layout of a {image.width}x{image.height} image from its shape; "
                    f"say --from latlong|hcross|vcross|hstrip|vstrip|exr-cube", "--from"
                )
            # a layout the file declares (OpenEXR's envmap attribute) is read, not guessed
            guessed = not str(image.attributes.get("textureformat", "")).startswith(("CubeFace", "LatLong"))
        px = image.pixels
        if kind == "latlong":
            pixels = px
        elif kind == "exr-cube":
            pixels = exr_cube_to_faces(px, str(p))
        else:
            pixels = layout_to_faces(px, kind, str(p))
        is_integer = image.is_integer
        depth = image.depth
        inputs = [str(p)]
    if is_integer and not linear:
        pixels = _apply_transfer(pixels, srgb_to_linear)
    pixels, counts = sanitise_radiance(pixels)
    env = Environment("latlong" if kind == "latlong" else "cube", pixels, convention, yaw_deg)
    return Source(env, kind, guessed, inputs, is_integer, depth, counts)


def cube_source_files(path: str | os.PathLike, names: str | None = None) -> list[Path]:
    """The files :func:`read_cube` reads for ``path``: a folder's six faces (and its manifest), else the file."""
    p = Path(path)
    if p.name == MANIFEST and p.is_file():
        p = p.parent
    if not p.is_dir():
        return [p]
    paths, how = _face_paths_in(p, names)
    return list(paths) + ([p / MANIFEST] if how == "manifest" else [])


def read_cube(path: str | os.PathLike, kind: str | None = None, names: str | None = None, linear: bool = True,
              max_pixels: int | None = None) -> np.ndarray:
    """A cube map from files, as ``(6, N, N, C) float32`` faces in GL order and orientation (§4).

    ``path``: a folder of faces (with or without ``cubemap.json``), a cross, a strip or an OpenEXR cube.
    Values are as stored (``linear=True``: no sRGB decoding; integers scaled to [0, 1]); pass
    ``linear=False`` to decode 8/16-bit colour files to linear light. A panorama is not a cube:
    :class:`InputError`.
    """
    src = load_source(path, kind=kind, names=names, linear=linear, max_pixels=max_pixels)
    if src.env.kind != "cube":
        raise InputError(f"{path}: is a lat-long panorama, not a cube map (convert it with bakekit cubemap)")
    return src.env.pixels


# ---------------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------------


def _encode_for(pixels: np.ndarray, fmt: str, depth: str, linear: bool) -> tuple[np.ndarray, str]:
    """Pixels ready for ``write_image`` and their colour space: sRGB-encoded for integer files unless linear."""
    if depth in ("8", "16"):
        if linear:
            return np.clip(pixels, 0.0, 1.0), "linear"
        return _apply_transfer(pixels, linear_to_srgb), "srgb"
    if depth == "half" and pixels.size and (pixels.max() > HALF_MAX or pixels.min() < 0):
        return np.clip(pixels, 0.0, HALF_MAX), "linear"  # half has no room above 65504: clamp, never inf
    return pixels, "linear"


def write_exr_envmap(path: str | os.PathLike, pixels: np.ndarray, envmap: str, depth: str = "half",
                     compression: str = "zip") -> dict:
    """Write an OpenEXR environment map (``envmap`` = ``latlong`` or ``cube``) through the OpenEXR module.

    OpenImageIO writes no file at all when asked for ``textureformat`` on a scanline EXR (seen here), so
    this writer sets OpenEXR's own ``envmap`` attribute. Atomic, no time stamp.
    """
    import OpenEXR

    from .io.paths import atomic_path

    px = np.asarray(pixels, dtype=np.float32)
    h, w, c = px.shape
    dtype = np.float16 if depth == "half" else np.float32
    comp = {"none": "NO_COMPRESSION", "rle": "RLE_COMPRESSION", "zips": "ZIPS_COMPRESSION", "zip": "ZIP_COMPRESSION",
            "piz": "PIZ_COMPRESSION", "pxr24": "PXR24_COMPRESSION", "b44": "B44_COMPRESSION",
            "b44a": "B44A_COMPRESSION", "dwaa": "DWAA_COMPRESSION", "dwab": "DWAB_COMPRESSION"}[compression]
    header = {"compression": getattr(OpenEXR, comp), "type": OpenEXR.scanlineimage,
              "envmap": OpenEXR.ENVMAP_CUBE if envmap == "cube" else OpenEXR.ENVMAP_LATLONG}
    names = {1: "Y", 2: "YA", 3: "RGB", 4: "RGBA"}.get(c)
    if names is None:
        raise BakeError(f"{path}: cannot write {c} channels as an OpenEXR environment map")
    data = np.ascontiguousarray(px.astype(dtype))
    channels = {"RGB" if c == 3 else "RGBA": data} if c in (3, 4) else {n: np.ascontiguousarray(data[..., k])
                                                                        for k, n in enumerate(names)}
    with atomic_path(path) as tmp:
        try:
            with OpenEXR.File(header, channels) as f:
                f.write(str(tmp))
        except Exception as exc:  # noqa: BLE001 - the OpenEXR module raises plain exceptions
            raise BakeError(f"{path}: cannot write OpenEXR: {exc}") from None
        size = tmp.stat().st_size
    return {"path": str(path), "width": w, "height": h, "channels": c, "depth": depth, "bytes": size,
            "envmap": envmap}


def manifest_dict(files: list[str], size: int, depth: str, choices: dict) -> dict:
    """The ``cubemap.json`` manifest: each face's file and GL target, and the conventions used (§4)."""
    faces = []
    for f, file in zip(CUBE_FACES, files):
        axis = "xyz"
        faces.append({
            "file": file,
            "target": f.target,
            "gl_enum": f.gl_enum,
            "major_axis": f"{'+' if f.major_sign > 0 else '-'}r{axis[f.major_axis]}",
            "sc": f"{'+' if f.sc_sign > 0 else '-'}r{axis[f.sc_axis]}",
            "tc": f"{'+' if f.tc_sign > 0 else '-'}r{axis[f.tc_axis]}",
        })
    return {
        "format": "bakekit-cubemap",
        "version": 1,
        "size": size,
        "depth": depth,
        "faces": faces,
        "conventions": {
            "table": "OpenGL 4.6 core, section 8.13, Table 8.19; face order +X -X +Y -Y +Z -Z",
            "texel_centres": "s = (i + 0.5)/N, t = (j + 0.5)/N",
            "rows": "row 0 of each file is t = 0: upload it first, no flip",
            "world": "y up, right-handed",
            **choices,
        },
    }


def _clamp_half_warning(pixels: np.ndarray) -> bool:
    return bool(np.any(pixels > HALF_MAX))


def bake_cubemap(
    source: str | os.PathLike | None,
    output: str | os.PathLike,
    *,
    source_kind: str | None = None,
    to: str = "faces",
    size: int | tuple[int, int] | None = None,
    filter: str = "bilinear",
    face_format: str | None = None,
    depth: str | None = None,
    compression: str | None = None,
    names: str = "posx",
    pano_convention: str = "openexr",
    yaw_deg: float = 0.0,
    linear: bool = False,
    scene: str | os.PathLike | None = None,
    at: tuple[float, float, float] = (0.0, 0.0, 0.0),
    samples: int = 1,
    max_pixels: int | None = None,
    threads: int = 2,
    progress=None,
) -> BakeSummary:
    """Read ``source`` (or capture ``scene`` from ``at``), build the cube map, write ``output``.

    ``to``: ``faces`` (a folder ``output`` of six files plus ``cubemap.json``), ``hcross`` ``vcross`` ``hstrip``
    ``vstrip`` (one image), ``latlong`` (a panorama; EXR carries ``envmap = latlong``), ``sphere`` (a
    GL_SPHERE_MAP image) or ``exr-cube`` (OpenEXR's cube, ``envmap = cube``). ``size``: face size N (for
    ``latlong`` the width, or ``(W, H)``; for ``sphere`` the side); default from the source. Returns a
    :class:`BakeSummary`; raises :class:`OptionError` for bad options before any work is done.
    """
    from .io.images import resolve_output_format, write_image
    from .io.paths import check_outputs

    summary = BakeSummary("cubemap")
    if to not in TARGET_KINDS:
        raise OptionError(f"unknown output layout {to!r}; valid: {', '.join(TARGET_KINDS)}", "--to")
    _check_filter(filter)
    conv._check_convention(pano_convention)
    if names not in NAME_SCHEMES:
        raise OptionError(f"unknown face naming {names!r}; valid: {', '.join(NAME_SCHEMES)}", "--names")
    if face_format is not None and face_format not in FACE_FORMATS:
        raise OptionError(f"unknown face format {face_format!r}; valid: {', '.join(FACE_FORMATS)}", "--format")
    if face_format is not None and to != "faces":
        raise OptionError("--format chooses the face files of --to faces; other outputs take the format of "
                          "their file's extension", "--format")
    if (source is None) == (scene is None):
        raise OptionError("give either a SOURCE image or --scene, not both" if source is not None
                          else "give a SOURCE image or folder, or --scene FILE", "--scene")
    if not (math.isfinite(yaw_deg)):
        raise OptionError(f"{yaw_deg!r} is not finite", "--yaw")
    if samples < 1:
        raise OptionError(f"{samples} must be at least 1", "--samples")
    out = Path(output)

    # Fail fast on the output side: format, depth and compression, before reading anything.
    if to == "faces":
        if out.exists() and not out.is_dir():
            raise OptionError(f"{out}: exists and is not a folder; --to faces writes a folder of six faces", "-o")
        if out.suffix.lower() in READ_EXTENSIONS:
            raise OptionError(f"{out}: --to faces writes a folder; name a folder, or say --to hcross/latlong/...",
                              "--to")
    else:
        fmt, _, _ = resolve_output_format(out, depth, compression)
        if to == "exr-cube" and fmt != "exr":
            raise OptionError(f"{out.name}: --to exr-cube writes an OpenEXR file (.exr)", "-o")

    # --- the source ---------------------------------------------------------------------------------
    with summary.timer("read"):
        if scene is not None:
            from .scene import load_scene

            sc = load_scene(scene, max_pixels=max_pixels)
            for q in sc.inputs:
                summary.add_input(q)
            src = None
            is_integer, src_depth, counts = False, "float", {}
            kind_label = "scene"
        else:
            src = load_source(source, kind=source_kind, names=None, linear=linear, convention=pano_convention,
                              yaw_deg=yaw_deg, max_pixels=max_pixels)
            for q in src.inputs:
                summary.add_input(q)
            is_integer, src_depth, counts = src.is_integer, src.depth, src.counts
            kind_label = src.kind
            if src.guessed and src.kind != "faces":  # a folder can only be faces: nothing to say
                summary.note(f"{source}: read as {src.kind}, guessed from its shape (say --from to choose)")
    for what, count in counts.items():
        if count:
            label = {"nan": "NaN values set to 0", "inf": "infinite values set to 65504 (+inf) or 0 (-inf)",
                     "over_half": "values above 65504 (the largest half) set to 65504",
                     "negative": "negative values set to 0"}[what]
            summary.warn(f"{source}: {count} {label}")
    summary.stats["source_fixes"] = counts

    # --- sizes --------------------------------------------------------------------------------------
    if scene is not None:
        default_n = 256
    else:
        default_n = src.env.default_face_size()
    if to in ("faces", "hcross", "vcross", "hstrip", "vstrip", "exr-cube"):
        n = _single_size(size, default_n, "face size")
        if scene is None and n > default_n:
            summary.warn(f"faces of {n} upsample a source that supports about {default_n} (--size)")
        out_w = out_h = n
    elif to == "latlong":
        if size is None:
            out_w, out_h = 4 * default_n, 2 * default_n
        elif isinstance(size, tuple):
            out_w, out_h = int(size[0]), int(size[1])
        else:
            out_w, out_h = int(size), max(1, int(size) // 2)
        if scene is None and out_w > 4 * default_n:
            summary.warn(f"a {out_w}-wide panorama upsamples a source that supports about {4 * default_n} (--size)")
        n = out_w
    else:  # sphere
        n = _single_size(size, 2 * default_n, "sphere-map size")
        out_w = out_h = n
    summary.choices.update({"from": kind_label, "to": to, "filter": filter, "pano_convention": pano_convention,
                            "yaw_deg": yaw_deg})

    # --- output format ------------------------------------------------------------------------------
    if to == "faces":
        ff = face_format or ("png" if is_integer else "exr")
        if ff == "png":
            d = depth or (src_depth if src_depth in ("8", "16") else "8")
        elif ff == "exr":
            d = depth or "half"
        else:
            d = depth or "float"
        ext = FACE_EXTENSIONS[ff]
        files = [f"{stem}{ext}" for stem in NAME_SCHEMES[names]]
        paths = [out / f for f in files]
        _, d, comp = resolve_output_format(paths[0], d, compression)
        if ff == "hdr" and scene is None and src.env.channels != 3:
            raise OptionError(f"Radiance HDR faces store 3 channels; the source has {src.env.channels}", "--format")
        outputs = paths + [out / MANIFEST]
    else:
        ff, d, comp = resolve_output_format(out, depth if depth is not None else (
            (src_depth if src_depth in ("8", "16") else "8") if out.suffix.lower() == ".png" and is_integer else None),
            compression)
        outputs = [out]
    summary.choices["depth"] = d
    summary.choices["transfer"] = "srgb" if d in ("8", "16") and not linear else "linear"
    check_outputs([o for o in outputs] if to != "faces" else [], summary.inputs)
    if to == "faces":
        if not out.exists():
            parent = out.parent if str(out.parent) else Path(".")
            if not parent.is_dir():
                raise BakeError(f"{out}: folder {parent} does not exist")
        input_keys = {os.path.realpath(i) for i in summary.inputs}
        for o in outputs:
            if os.path.realpath(o) in input_keys:
                raise OptionError(f"{o}: output would overwrite the input {o}")

    # --- compute ------------------------------------------------------------------------------------
    with summary.timer("compute"):
        if scene is not None:
            from .scene import capture_faces

            capture_n = {"latlong": max(1, out_w // 4), "sphere": max(1, n // 2)}.get(to, n)
            faces = capture_faces(sc, at, capture_n, samples=samples, yaw_deg=yaw_deg, progress=progress)
            env = Environment("cube", faces, pano_convention, 0.0)
            summary.stats.update(sc.stats)
        else:
            env = src.env
        exact_copy = (scene is None and env.kind == "cube" and env.yaw_deg == 0.0
                      and to in ("faces", "hcross", "vcross", "hstrip", "vstrip", "exr-cube")
                      and n == env.pixels.shape[1])
        # faces resampled from a source: each face is computed and written by one task, so the writing of
        # one face overlaps the computing of the next (done in the write step below)
        pipelined = scene is None and to == "faces" and not exact_copy
        if pipelined:
            result = None
            if env.kind == "latlong" and filter == "bicubic":
                env.padded()  # made once, before the threads share it
        elif scene is not None and to in ("faces", "hcross", "vcross", "hstrip", "vstrip", "exr-cube"):
            result = env.pixels
        elif exact_copy:
            result = env.pixels
            summary.choices["filter"] = "none (same size: faces copied exactly)"
        elif to == "latlong":
            result = environment_to_latlong(env, out_w, out_h, filter, pano_convention, progress)
        elif to == "sphere":
            result = environment_to_sphere(env, n, filter, progress)
        else:
            result = environment_to_faces(env, n, filter, progress, threads=threads)
    summary.stats["size"] = n if to != "latlong" else [out_w, out_h]
    summary.stats["channels"] = int(env.channels if result is None else result.shape[-1])
    if result is not None and d == "half" and _clamp_half_warning(result):
        summary.warn("values above 65504 clamped to the largest half")

    # --- write --------------------------------------------------------------------------------------
    with summary.timer("write"):
        if to == "faces":
            out.mkdir(exist_ok=True)
            face_seconds = [0.0] * 6
            done = [0]

            def write_one(k):
                if result is None:
                    start = time.perf_counter()
                    face = np.empty((n, n, env.channels), dtype=np.float32)
                    _resample(env, lambda rows, off: _face_grid(k, n, rows, off), n, 2.0 / n, filter, out=face)
                    face_seconds[k] = time.perf_counter() - start
                else:
                    face = result[k]
                px, cs = _encode_for(face, ff, d, linear)
                written = write_image(paths[k], px, depth=d, compression=comp, colorspace=cs)
                done[0] += 1
                report(progress, done[0] / 6.0)
                return written

            with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
                written = list(pool.map(write_one, range(6)))
            summary.outputs.extend(written)
            if result is None:
                # thread-seconds spent resampling, inside the (overlapped) write step
                summary.timings["compute_in_write"] = round(sum(face_seconds), 6)
            choices = {"source": kind_label, "filter": summary.choices["filter"], "pano_convention": pano_convention,
                       "yaw_deg": yaw_deg, "transfer": summary.choices["transfer"], "names": names}
            from .io.paths import write_bytes_atomic

            manifest = manifest_dict(files, n, d, choices)
            data = (json.dumps(manifest, indent=2) + "\n").encode()
            write_bytes_atomic(out / MANIFEST, data)
            summary.outputs.append({"path": str(out / MANIFEST), "bytes": len(data)})
        elif to == "exr-cube":
            px, _ = _encode_for(faces_to_exr_cube(result), "exr", d, linear)
            summary.outputs.append(write_exr_envmap(out, px, "cube", d, comp))
        else:
            if to == "latlong" or to == "sphere":
                img = result
            else:
                img = faces_to_layout(result, to)
            if to == "latlong" and ff == "exr":
                px, _ = _encode_for(img, ff, d, linear)
                summary.outputs.append(write_exr_envmap(out, px, "latlong", d, comp))
            else:
                px, cs = _encode_for(img, ff, d, linear)
                summary.outputs.append(write_image(out, px, depth=d, compression=comp, colorspace=cs))
    return summary


def _single_size(size, default: int, what: str) -> int:
    if size is None:
        return default
    if isinstance(size, tuple):
        if size[0] != size[1]:
            raise OptionError(f"a {what} is one number N (square), not {size[0]}x{size[1]}", "--size")
        return int(size[0])
    n = int(size)
    if n < 1:
        raise OptionError(f"a {what} must be at least 1, not {n}", "--size")
    return n
