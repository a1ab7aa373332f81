"""Cube maps for ``GL_TEXTURE_CUBE_MAP``: face tables, layouts, resampling (CONVENTIONS.md §4-§6; files: io.envmaps).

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

import functools
import math
import threading
from dataclasses import dataclass

import numpy as np

from . import conventions as conv
from .conventions import CUBE_FACES, cube_face_direction
from .errors import InputError, OptionError
from .parallel import map_blocks, row_blocks
from .progress import report
from .sampling import (bilinear_latlong, bilinear_latlong_grid, check_faces,  # noqa: F401
                       latlong_cap_face_coordinates, latlong_column_taps, latlong_row_taps,
                       latlong_side_face_coordinates, pad_panorama, sample_cube, sample_latlong, sample_latlong_frac,
                       spread_channels)

_CACHE_LOCK = threading.Lock()  # an Environment's lazily made tables, shared by the pool's threads
_BLOCK = 32_768  # samples per block of a resampling loop: small temporaries, reused, no page faults
FILTERS = ("nearest", "bilinear", "bicubic", "area")
SOURCE_KINDS = ("latlong", "hcross", "vcross", "hstrip", "vstrip", "faces", "exr-cube")
TARGET_KINDS = ("faces", "hcross", "vcross", "hstrip", "vstrip", "latlong", "sphere", "exr-cube")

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
    st = conv.texel_centres(size) * 2.0 - 1.0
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

    def side_face_rows(self, n: int):
        """The row half of the bilinear lookups of the four side faces (±X, ±Z) at ``n`` per side, which they
        share (a side face's latitude depends on its row and on |s| only, alike on all four): ``(y_frac (n, n)
        float32, then y0, fy spread over the channels, polar``: :func:`~bakekit.sampling.latlong_row_taps`;
        then the rows' offsets ``y0 W`` and ``min(y0 + 1, H - 1) W``). Made once per size, whichever thread
        asks first."""
        with _CACHE_LOCK:
            cache = self.__dict__.setdefault("_side_rows", {})
            if n not in cache:
                y_frac = side_face_latitudes(n, self.convention)
                h, w = self.pixels.shape[:2]
                y0, fy, polar = latlong_row_taps(h, y_frac)
                cache[n] = (y_frac, y0, spread_channels(fy, self.channels), polar, y0 * w,
                            np.minimum(y0 + 1, h - 1) * w)
            return cache[n]

    def side_face_columns(self, face: int, n: int):
        """The column half of side face ``face``'s bilinear lookups at ``n`` per side, made once:
        ``(x_frac (n,) float32, (x0, x1, fx))`` (:func:`~bakekit.sampling.latlong_column_taps`)."""
        with _CACHE_LOCK:
            cache = self.__dict__.setdefault("_side_columns", {})
            if (face, n) not in cache:
                x_frac = side_face_longitudes(face, n, self.convention)
                cache[face, n] = (x_frac, latlong_column_taps(self.pixels.shape[1], x_frac, self.channels))
            return cache[face, n]

    def cap_face_coordinates(self, face: int, n: int):
        """Panorama coordinates ``(x_frac, y_frac)``, each ``(n, n) float32``, of cap face ``face`` (±Y) at ``n``
        per side: :func:`cap_face_coordinates`."""
        return cap_face_coordinates(face, n, self.convention)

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
            lat = np.pi * (0.5 - conv.texel_centres(h))
            wr = np.cos(lat).astype(np.float32)[:, None, None]
            pairs = (px * wr).reshape(h // 2, 2, w // 2, 2, -1).sum(axis=(1, 3))
            norm = (wr[:, 0, 0].reshape(h // 2, 2).sum(axis=1) * 2)[:, None, None]
            half = (pairs / norm).astype(np.float32)
        else:
            n = px.shape[1]
            if n % 2 or n < 2:
                return None
            st = conv.texel_centres(n) * 2 - 1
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
        d = np.asarray(directions)
        if self.yaw_deg:
            d = np.asarray(d, dtype=np.float64) @ yaw_matrix(self.yaw_deg)  # out(d) = src(R^-1 d) = R^T d: d @ R
        # else the lookups convert d themselves (float32 directions -> float32 coordinates: no round trip)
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


# The panorama coordinates of a face's texel grid depend on the face, its size and the panorama convention
# only, not on the panorama: made once each (read-only, shared by threads). (Making them on the other core
# while the panorama is decoded was tried: no gain measured here, more page-fault time; not kept.)


def _read_only(*arrays):
    for a in arrays:
        a.setflags(write=False)
    return arrays if len(arrays) > 1 else arrays[0]


@functools.lru_cache(maxsize=16)
def side_face_latitudes(n: int, convention: str) -> np.ndarray:
    """``y/H`` of the side faces' texels at ``n`` per side, ``(n, n) float32``, alike on all four
    (:func:`~bakekit.sampling.latlong_side_face_coordinates`)."""
    f = CUBE_FACES[0]
    sc = conv.texel_centres(n) * 2.0 - 1.0
    _, y_frac = latlong_side_face_coordinates(f.major_axis, f.major_sign, f.sc_axis, (f.sc_sign * sc).astype(np.float32),
                                              (f.tc_sign * sc).astype(np.float32), convention)
    return _read_only(y_frac)


@functools.lru_cache(maxsize=64)
def side_face_longitudes(face: int, n: int, convention: str) -> np.ndarray:
    """``x/W`` of side face ``face``'s texel columns at ``n`` per side, ``(n,) float32``."""
    f = CUBE_FACES[face]
    sc = conv.texel_centres(n) * 2.0 - 1.0
    x_frac, _ = latlong_side_face_coordinates(f.major_axis, f.major_sign, f.sc_axis, (f.sc_sign * sc).astype(np.float32),
                                              (f.tc_sign * sc[:1]).astype(np.float32), convention)
    return _read_only(x_frac)


@functools.lru_cache(maxsize=16)
def cap_face_coordinates(face: int, n: int, convention: str) -> tuple[np.ndarray, np.ndarray]:
    """``(x/W, y/H)`` of cap face ``face``'s (±Y) texels at ``n`` per side, each ``(n, n) float32``:
    :func:`~bakekit.sampling.latlong_cap_face_coordinates` on the whole face (its mirror symmetries need
    all of it)."""
    f = CUBE_FACES[face]
    sc = conv.texel_centres(n) * 2.0 - 1.0
    return _read_only(*latlong_cap_face_coordinates(f.major_sign, (f.sc_sign * sc).astype(np.float32),
                                                    (f.tc_sign * sc).astype(np.float32), convention))


class FaceGrid:
    """The output grid of cube face ``face`` at ``size`` per side: ``grid(rows, offsets)`` is
    :func:`_face_grid`; ``side_face`` (the face, or None for the caps ±Y) lets a resampling take the
    per-column path (:func:`_side_face_bilinear`) where it gives the same values, ``cap_face`` (±Y, else
    None) the mirrored-half path (:func:`_cap_face_bilinear`)."""

    def __init__(self, face: int, size: int):
        self.face, self.size = int(face), int(size)
        self.side_face = None if CUBE_FACES[self.face].major_axis == 1 else self.face
        self.cap_face = self.face if CUBE_FACES[self.face].major_axis == 1 else None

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
    a = conv.texel_centres(k)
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
    texel), with the longitude and ``hypot`` computed once per column instead of once per texel, and the
    rows' half of the lookup once for all four side faces (:meth:`Environment.side_face_rows`)."""
    x_frac, column_taps = env.side_face_columns(face, n)
    y_frac, y0, fy, polar, row0, row1 = env.side_face_rows(n)
    return bilinear_latlong_grid(env.pixels, x_frac, y_frac[rows],
                                 (y0[rows], fy[rows], polar[rows], row0[rows], row1[rows]), column_taps)


def _cap_face_bilinear(env: Environment, face: int, n: int, rows: slice) -> np.ndarray:
    """The caps (±Y) of panorama -> faces, bilinear, one sample per texel, no yaw: the same values as
    ``env.sample`` on :func:`_face_grid`'s directions, with the coordinates of :meth:`Environment.cap_face_coordinates`
    (a quarter of the latitudes and half the longitudes, by the mirror symmetries of a face)."""
    x_frac, y_frac = env.cap_face_coordinates(face, n)
    r = len(range(*rows.indices(n)))
    return bilinear_latlong(env.pixels, x_frac[rows].reshape(-1), y_frac[rows].reshape(-1)).reshape(r, n, env.channels)


def _resample_rows(env: Environment, grid, rows: slice, offsets: np.ndarray, filter: str) -> np.ndarray:
    """``env`` on output rows ``rows`` of ``grid(rows, offsets) -> (dirs, weights)``: ``(R, W, C) float32``."""
    face = getattr(grid, "side_face", None)
    plain = offsets.shape[0] == 1 and filter in ("bilinear", "area") and env.kind == "latlong" and not env.yaw_deg
    if plain and face is not None:
        return _side_face_bilinear(env, face, grid.size, rows)
    cap = getattr(grid, "cap_face", None)
    if plain and cap is not None:
        return _cap_face_bilinear(env, cap, grid.size, rows)
    d, wgt = grid(rows, offsets)
    vals = env.sample(d, filter)  # (R, W, K, C)
    if offsets.shape[0] == 1:
        return vals.reshape(vals.shape[0], vals.shape[1], vals.shape[3])
    wgt = wgt.astype(np.float32)
    return np.einsum("rwkc,rwk->rwc", vals, wgt) / wgt.sum(axis=-1)[..., None]


def round_to_half(values: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``values`` (float32, finite, >= 0) rounded to half into ``out`` (float16, the same shape): bit for
    bit ``values.astype(np.float16)`` (IEEE round to nearest even), at about half its cost here (numpy's
    cast is a scalar loop; this is a few integer passes over cache-sized blocks). Returns ``out``.

    On the float32 bits ``b``: a value of at least 2^-14 (a normal half) keeps 10 of its 23 mantissa bits,
    rounded by adding 0x0fff plus the lowest kept bit (ties to even) before the shift by 13, and its
    exponent rebased from 127 to 15 (minus 112 << 10); from 65520 up that gives infinity (0x7c00). Below
    2^-14 (a subnormal half, a multiple of 2^-24) the float32 sum ``value + 0.5`` rounds to that multiple,
    and its bits less those of 0.5 are the half's. Checked against numpy on every 7th float32 up to 65504.
    """
    f = np.ascontiguousarray(values, dtype=np.float32)
    b = f.view(np.uint32)
    h = b >> 13
    h &= 1  # the lowest mantissa bit kept: ties go to even
    h += b
    h += np.uint32(0x0FFF)
    h >>= 13
    h -= np.uint32(112 << 10)
    np.minimum(h, np.uint32(0x7C00), out=h)
    small = b < np.uint32(0x38800000)  # below 2^-14
    if small.any():
        h[small] = (f[small] + np.float32(0.5)).view(np.uint32) - np.uint32(0x3F000000)
    np.copyto(out.view(np.uint16), h, casting="unsafe")
    return out


def _resample(env: Environment, grid, height: int, out_angle: float, filter: str, progress=None,
              progress_range=(0.0, 1.0), out: np.ndarray | None = None) -> np.ndarray:
    """Evaluate ``env`` on an output ``grid(rows, offsets) -> (dirs, weights)`` of ``height`` rows, in this
    thread (a caller that runs one of these per thread: the pipelined face writer). ``out``: the array to
    fill, float32 or float16 (each row block then rounded to half as it is stored)."""
    env, offsets = _resample_plan(env, out_angle, filter)
    blocks = row_blocks(height, _block_rows(height, offsets.shape[0]))
    for r0, r1 in blocks:
        block_out = _resample_rows(env, grid, slice(r0, r1), offsets, filter)
        if out is None:
            out = np.empty((height,) + block_out.shape[1:], dtype=np.float32)
        if out.dtype == np.float16:
            round_to_half(block_out, out[r0:r1])
        else:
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
        raise OptionError(f"unknown filter {filter!r}; valid: {', '.join(FILTERS)}", "filter")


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
# Guessing a source's layout
# ---------------------------------------------------------------------------------------------------


def guess_kind(width: int, height: int, attributes: dict | None = None, envmap: str | None = None) -> str | None:
    """The layout of a ``width x height`` image from its envmap (``envmap`` "latlong"/"cube", or OpenImageIO's
    ``textureformat`` in ``attributes``) or its aspect ratio, else None."""
    tf = str((attributes or {}).get("textureformat", ""))
    if envmap == "cube" or tf.startswith("CubeFace"):
        return "exr-cube"
    if envmap == "latlong" or tf.startswith("LatLong"):
        return "latlong"
    ratios = {(2, 1): "latlong", (4, 3): "hcross", (3, 4): "vcross", (6, 1): "hstrip", (1, 6): "vstrip"}
    for (a, b), kind in ratios.items():
        if width * b == height * a:
            return kind
    return None
