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

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from . import conventions as conv
from .conventions import CUBE_FACES, cube_face_direction, direction_to_cube_face
from .errors import InputError, OptionError
from .progress import report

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
# Sampling a cube map (Table 8.19), as GL does
# ---------------------------------------------------------------------------------------------------


def _check_faces(faces: np.ndarray) -> np.ndarray:
    faces = np.asarray(faces, dtype=np.float32)
    if faces.ndim == 3:
        faces = faces[..., None]
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2] or faces.shape[1] < 1:
        raise InputError(f"a cube map is (6, N, N, C) square faces, not {faces.shape}")
    return faces


def _extended_texel(face: np.ndarray, i: np.ndarray, j: np.ndarray, n: int) -> tuple:
    """Texel (face, i, j) with i or j up to a few texels outside the face, moved onto the face that holds it.

    The centre of the extended texel, on the plane of ``face``, is projected back onto the cube (§4): this is
    how seamless filtering reaches across an edge. At a corner (both outside) the tap lands on whichever of
    the two other faces the projected direction selects.
    """
    outside = (i < 0) | (i >= n) | (j < 0) | (j >= n)
    if not np.any(outside):
        return face, i, j
    face = face.copy()
    i = i.copy()
    j = j.copy()
    fo, io, jo = face[outside], i[outside], j[outside]
    sc = (io + 0.5) / n * 2.0 - 1.0
    tc = (jo + 0.5) / n * 2.0 - 1.0
    d = np.empty(sc.shape + (3,))
    for k, f in enumerate(CUBE_FACES):
        m = fo == k
        if np.any(m):
            d[m] = cube_face_direction(k, sc[m], tc[m])
    # a tap on the extended plane beyond the edge projects just inside the neighbour face
    f2, s2, t2 = direction_to_cube_face(d)
    face[outside] = f2
    i[outside] = np.clip(np.floor(s2 * n), 0, n - 1).astype(i.dtype)
    j[outside] = np.clip(np.floor(t2 * n), 0, n - 1).astype(j.dtype)
    return face, i, j


def _fetch_cube(flat: np.ndarray, n: int, face, i, j, seamless: bool) -> np.ndarray:
    """Texels ``(M, C)`` at (face, column i, row j); off the face: clamped to its edge, or (``seamless``)
    taken from the neighbour face, and at a corner the mean of the three texels that meet there."""
    if not seamless:
        i = np.clip(i, 0, n - 1)
        j = np.clip(j, 0, n - 1)
        return np.take(flat, (face.astype(np.int64) * n + j) * n + i, axis=0)
    ic = np.clip(i, 0, n - 1)
    jc = np.clip(j, 0, n - 1)
    corner = (i != ic) & (j != jc)
    f1, i1, j1 = _extended_texel(face, np.where(corner, ic, i), j, n)  # off in j only (or on the face)
    out = np.take(flat, (f1.astype(np.int64) * n + j1) * n + i1, axis=0)
    if np.any(corner):
        m = np.flatnonzero(corner)
        f2, i2, j2 = _extended_texel(face[m], i[m], jc[m], n)  # off in i only
        own = np.take(flat, (face[m].astype(np.int64) * n + jc[m]) * n + ic[m], axis=0)
        other = np.take(flat, (f2.astype(np.int64) * n + j2) * n + i2, axis=0)
        out[m] = (out[m] + own + other) * np.float32(1.0 / 3.0)
    return out


def _keys_weights(f: np.ndarray) -> np.ndarray:
    """Keys' cubic convolution (a = -1/2, Catmull-Rom) weights of the taps at -1, 0, 1, 2; ``(..., 4)``."""
    f2, f3 = f * f, f * f * f
    return np.stack([(-f3 + 2 * f2 - f) * 0.5, (3 * f3 - 5 * f2 + 2) * 0.5,
                     (-3 * f3 + 4 * f2 + f) * 0.5, (f3 - f2) * 0.5], axis=-1)


def _lerp2(top, right, bottom, corner, fx, fy):
    """Bilinear blend of four fetched taps ``(N, C) float32`` with weights ``fx, fy (N, 1)``, in place:
    ``top + fx (right - top)`` along each row, then ``fy`` between the rows. Returns the first array."""
    right -= top
    right *= fx
    top += right
    corner -= bottom
    corner *= fx
    bottom += corner
    bottom -= top
    bottom *= fy
    top += bottom
    return top


def _keys_sum_clamped(fetch, wx: np.ndarray, wy: np.ndarray, c: int) -> np.ndarray:
    """Bicubic (Keys) lookup ``(M, C) float32`` from its 4 x 4 taps, clamped to the taps' range per channel.

    ``fetch(da, db)`` gives the taps ``(M, C) float32`` at column offset ``da`` and row offset ``db`` (each in
    -1..2) from the texel before the sample; ``wx``, ``wy``: ``(M, 4)`` :func:`_keys_weights` along a row and
    down a column. Each row is summed with ``wx``, then the rows with ``wy``. The clamp keeps Catmull-Rom's
    overshoot inside the data (no negative radiance next to a bright texel).
    """
    m = wx.shape[0]
    out = np.zeros((m, c), dtype=np.float32)
    lo = np.full((m, c), np.inf, dtype=np.float32)
    hi = np.full((m, c), -np.inf, dtype=np.float32)
    for b in range(4):
        row = np.zeros((m, c), dtype=np.float32)
        for a in range(4):
            p = fetch(a - 1, b - 1)
            row += p * wx[:, a, None]
            np.minimum(lo, p, out=lo)
            np.maximum(hi, p, out=hi)
        out += row * wy[:, b, None]
    np.clip(out, lo, hi, out=out)
    return out


def sample_cube(faces: np.ndarray, directions: np.ndarray, filter: str = "bilinear",
                seamless: bool = False) -> np.ndarray:
    """Look up a cube map along ``directions`` as OpenGL does (§4, Table 8.19).

    ``faces``: ``(6, N, N, C)``; ``directions``: ``(..., 3)``, any non-zero length. Returns ``(..., C) float32``.
    ``filter``: ``nearest`` (the texel containing (s, t)), ``bilinear`` (GL_LINEAR: the four texels around
    ``(s N - 0.5, t N - 0.5)``) or ``bicubic`` (Keys, clamped to its taps). Without ``seamless`` taps beyond
    a face's edge clamp to that edge (GL_CLAMP_TO_EDGE, GL's default); with ``seamless=True`` they come from
    the adjacent face, corners averaging their three texels (as GL_TEXTURE_CUBE_MAP_SEAMLESS does in Mesa).
    Ties on edges and corners pick z, then y, then x, as Mesa does (§4).
    """
    faces = _check_faces(faces)
    filter = {"linear": "bilinear"}.get(filter, filter)  # GL's name for it
    if filter not in ("nearest", "bilinear", "bicubic"):
        raise OptionError(f"unknown cube lookup filter {filter!r}; valid: nearest, bilinear, bicubic", "--filter")
    n, c = faces.shape[1], faces.shape[3]
    d = np.asarray(directions, dtype=np.float64)
    shape = d.shape[:-1]
    d = d.reshape(-1, 3)
    flat = faces.reshape(-1, c)
    face, s, t = direction_to_cube_face(d)
    face = face.astype(np.int64)
    if filter == "nearest":
        i = np.clip(np.floor(s * n), 0, n - 1).astype(np.int64)
        j = np.clip(np.floor(t * n), 0, n - 1).astype(np.int64)
        out = np.take(flat, (face * n + j) * n + i, axis=0)
        return out.reshape(shape + (c,))
    u = s * n - 0.5
    v = t * n - 0.5
    i0 = np.floor(u).astype(np.int64)
    j0 = np.floor(v).astype(np.int64)
    fu = (u - i0).astype(np.float32)[:, None]
    fv = (v - j0).astype(np.float32)[:, None]
    if filter == "bilinear":
        p00 = _fetch_cube(flat, n, face, i0, j0, seamless)
        p10 = _fetch_cube(flat, n, face, i0 + 1, j0, seamless)
        p01 = _fetch_cube(flat, n, face, i0, j0 + 1, seamless)
        p11 = _fetch_cube(flat, n, face, i0 + 1, j0 + 1, seamless)
        top = p00 + (p10 - p00) * fu
        bottom = p01 + (p11 - p01) * fu
        out = top + (bottom - top) * fv
        return out.reshape(shape + (c,))
    out = _keys_sum_clamped(lambda da, db: _fetch_cube(flat, n, face, i0 + da, j0 + db, seamless),
                            _keys_weights(fu[:, 0]), _keys_weights(fv[:, 0]), c)
    return out.reshape(shape + (c,))


# ---------------------------------------------------------------------------------------------------
# Sampling a lat-long panorama (§6): wraps across the meridian, crosses the poles
# ---------------------------------------------------------------------------------------------------


def _row_taps(rows: np.ndarray, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Row index and half-turn flag of taps above row 0 or below row H-1: across a pole, row -1 is row 0
    seen from the opposite longitude (x + W/2), row -2 is row 1, and so on."""
    above = rows < 0
    below = rows >= h
    r = np.where(above, -1 - rows, np.where(below, 2 * h - 1 - rows, rows))
    return np.clip(r, 0, h - 1), above | below


def sample_latlong_frac(pano: np.ndarray, x_frac: np.ndarray, y_frac: np.ndarray,
                        filter: str = "bilinear") -> np.ndarray:
    """Sample a panorama ``(H, W, C)`` at continuous ``(x/W, y/H)`` (pixel centres at (i + 0.5)/W).

    Columns wrap (x/W and x/W + 1 are one place); rows beyond the first or last row centre continue over
    the pole at the opposite longitude, so the poles are filtered like any other point. Returns
    ``(..., C) float32``.
    """
    pano = np.asarray(pano, dtype=np.float32)
    h, w, c = pano.shape
    shape = np.broadcast(x_frac, y_frac).shape
    x = np.broadcast_to(np.asarray(x_frac, dtype=np.float64), shape).reshape(-1) * w
    y = np.broadcast_to(np.asarray(y_frac, dtype=np.float64), shape).reshape(-1) * h
    flat = pano.reshape(-1, c)
    if filter == "nearest":
        col = np.mod(np.floor(x), w).astype(np.int64)
        row = np.clip(np.floor(y), 0, h - 1).astype(np.int64)
        return np.take(flat, row * w + col, axis=0).reshape(shape + (c,))
    x -= 0.5
    y -= 0.5
    y0 = np.floor(y).astype(np.int64)
    fy = (y - y0).astype(np.float32)
    ntaps = 2 if filter == "bilinear" else 4
    first = 0 if ntaps == 2 else -1
    wy = np.stack([1 - fy, fy], axis=-1) if ntaps == 2 else _keys_weights(fy)
    out = np.zeros((x.shape[0], c), dtype=np.float32)
    lo = hi = None
    if ntaps == 4:
        lo = np.full((x.shape[0], c), np.inf, dtype=np.float32)
        hi = np.full((x.shape[0], c), -np.inf, dtype=np.float32)
    for b in range(ntaps):
        row, turned = _row_taps(y0 + first + b, h)
        xr = np.where(turned, x + 0.5 * w, x) if np.any(turned) else x
        x0 = np.floor(xr).astype(np.int64)
        fx = (xr - x0).astype(np.float32)
        wx = np.stack([1 - fx, fx], axis=-1) if ntaps == 2 else _keys_weights(fx)
        base = row * w
        acc = np.zeros((x.shape[0], c), dtype=np.float32)
        for a in range(ntaps):
            p = np.take(flat, base + np.mod(x0 + first + a, w), axis=0)
            acc += p * wx[:, a, None]
            if lo is not None:
                np.minimum(lo, p, out=lo)
                np.maximum(hi, p, out=hi)
        out += acc * wy[:, b, None]
    if lo is not None:
        np.clip(out, lo, hi, out=out)
    return out.reshape(shape + (c,))


def pad_panorama(pano: np.ndarray, pad: int) -> np.ndarray:
    """The panorama ``(H, W, C)`` with ``pad`` texels added on every side: ``(H + 2p, W + 2p, C) float32``.

    Columns wrap round the meridian; a row beyond a pole is the row as far on the other side of the pole,
    half a turn round (row -1 is row 0 at x + W/2). ``W`` must be even, so half a turn is whole columns.
    With this border every filter tap is an ordinary array index.
    """
    h, w, c = pano.shape
    half = w // 2
    out = np.empty((h + 2 * pad, w + 2 * pad, c), dtype=np.float32)
    core = out[:, pad:pad + w]
    core[pad:pad + h] = pano
    core[:pad] = np.roll(pano[:pad][::-1], half, axis=1)  # over the north pole
    core[pad + h:] = np.roll(pano[h - pad:][::-1], half, axis=1)  # over the south pole
    out[:, :pad] = out[:, w:w + pad]  # round the meridian
    out[:, pad + w:] = out[:, pad:2 * pad]
    return out


def _sample_padded(padded: np.ndarray, pad: int, x_frac: np.ndarray, y_frac: np.ndarray, filter: str) -> np.ndarray:
    """Bilinear or bicubic lookup ``(M, C) float32`` in a :func:`pad_panorama` border, at ``(M,)`` fractions."""
    hp, wp, c = padded.shape
    h, w = hp - 2 * pad, wp - 2 * pad
    flat = padded.reshape(-1, c)
    x = x_frac * w
    x += pad - 0.5  # >= pad - 0.5 > 0: truncation is floor; x_frac in [0, 1) keeps x0 + 1 inside the border
    y = np.clip(y_frac, 0.0, 1.0) * h
    y += pad - 0.5
    x0 = x.astype(np.intp)
    y0 = y.astype(np.intp)
    fx = (x - x0).astype(np.float32)[:, None]
    fy = (y - y0).astype(np.float32)[:, None]
    base = y0 * wp
    base += x0
    if filter == "bilinear":
        return _lerp2(np.take(flat, base, axis=0), np.take(flat, base + 1, axis=0),
                      np.take(flat, base + wp, axis=0), np.take(flat, base + wp + 1, axis=0), fx, fy)
    return _keys_sum_clamped(lambda da, db: np.take(flat, base + (db * wp + da), axis=0),
                             _keys_weights(fx[:, 0]), _keys_weights(fy[:, 0]), c)


def _bilinear_latlong(pano: np.ndarray, x_frac: np.ndarray, y_frac: np.ndarray) -> np.ndarray:
    """Bilinear lookup ``(M, C) float32`` in a panorama ``(H, W, C)`` at ``(M,)`` fractions, x/W in [0, 1).

    The same values as :func:`sample_latlong_frac`, without a padded copy of the panorama: columns wrap by
    index, and the few samples within half a texel of a pole (whose taps cross it) take the general path.
    """
    h, w, c = pano.shape
    flat = pano.reshape(-1, c)
    x = x_frac * w
    x -= 0.5
    x[x < 0] += w  # the half texel left of column 0's centre blends column W-1 with column 0
    x[x >= w] -= w  # (-tiny + W rounds to W in float32)
    y = y_frac * h
    y -= 0.5
    polar = (y < 0) | (y > h - 1)
    np.clip(y, 0, h - 1, out=y)
    x0 = x.astype(np.intp)
    y0 = y.astype(np.intp)
    fx = (x - x0).astype(np.float32)[:, None]
    fy = (y - y0).astype(np.float32)[:, None]
    x1 = x0 + 1
    x1[x1 == w] = 0
    row0 = y0 * w
    row1 = np.minimum(y0 + 1, h - 1) * w
    top = _lerp2(np.take(flat, row0 + x0, axis=0), np.take(flat, row0 + x1, axis=0),
                 np.take(flat, row1 + x0, axis=0), np.take(flat, row1 + x1, axis=0), fx, fy)
    if np.any(polar):
        top[polar] = sample_latlong_frac(pano, x_frac[polar].astype(np.float64), y_frac[polar].astype(np.float64),
                                         "bilinear")
    return top


def yaw_matrix(yaw_deg: float) -> np.ndarray:
    """Rotation by ``yaw_deg`` about +Y (right-handed: +Z turns towards +X), ``(3, 3) float64``."""
    a = math.radians(yaw_deg)
    ca, sa = math.cos(a), math.sin(a)
    return np.array([[ca, 0.0, sa], [0.0, 1.0, 0.0], [-sa, 0.0, ca]])


def sample_latlong(pano: np.ndarray, directions: np.ndarray, filter: str = "bilinear",
                   convention: str = "openexr") -> np.ndarray:
    """Sample a panorama ``(H, W, C)`` along ``directions`` ``(..., 3)`` by its ``convention`` (§6)."""
    x_frac, y_frac = conv.direction_to_latlong(directions, convention)
    return sample_latlong_frac(pano, x_frac, y_frac, filter)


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
        d = np.asarray(directions, dtype=np.float64)
        if self.yaw_deg:
            d = d @ yaw_matrix(self.yaw_deg)  # out(d) = src(R^-1 d): R^-1 d = R^T d, as rows d @ R
        f = "bilinear" if filter == "area" else filter
        if self.kind == "latlong" and f == "bilinear":
            # texture coordinates in float32, as GL computes them: the hot path of every resampling
            x_frac, y_frac = conv.direction_to_latlong(d, self.convention, dtype=np.float32)
            shape = x_frac.shape
            out = _bilinear_latlong(self.pixels, x_frac.reshape(-1), y_frac.reshape(-1))
            return out.reshape(shape + (self.channels,))
        if self.kind == "latlong":
            padded = self.padded() if f == "bicubic" else None
            if padded is None:
                return sample_latlong(self.pixels, d, f, self.convention)
            # texture coordinates in float32, as GL computes them: the hot path of every resampling
            x_frac, y_frac = conv.direction_to_latlong(d, self.convention, dtype=np.float32)
            shape = x_frac.shape
            out = _sample_padded(padded, 2, x_frac.reshape(-1), y_frac.reshape(-1), f)
            return out.reshape(shape + (self.channels,))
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


def _resample(env: Environment, grid, height: int, out_angle: float, filter: str, progress=None,
              progress_range=(0.0, 1.0), out: np.ndarray | None = None) -> np.ndarray:
    """Evaluate ``env`` on an output ``grid(rows, offsets) -> (dirs, weights)`` of ``height`` rows.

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
    offsets = _subsample_offsets(k)
    # rows per block: about _BLOCK samples at a time
    width_guess = max(1, height)
    block = max(1, int(_BLOCK // max(1, width_guess * k * k)))
    for start in range(0, height, block):
        stop = min(height, start + block)
        d, wgt = grid(slice(start, stop), offsets)
        vals = env.sample(d, filter)  # (R, W, K, C)
        if k == 1:
            block_out = vals.reshape(vals.shape[0], vals.shape[1], vals.shape[3])
        else:
            wgt = wgt.astype(np.float32)
            block_out = np.einsum("rwkc,rwk->rwc", vals, wgt) / wgt.sum(axis=-1)[..., None]
        if out is None:
            out = np.empty((height,) + block_out.shape[1:], dtype=np.float32)
        out[start:stop] = block_out
        lo, hi = progress_range
        report(progress, lo + (hi - lo) * stop / height)
    return out


def environment_to_faces(env: Environment, size: int, filter: str = "bilinear", progress=None,
                         threads: int = 2) -> np.ndarray:
    """Six ``size x size`` faces ``(6, N, N, C) float32`` of ``env`` (§4), the faces in parallel threads."""
    _check_filter(filter)
    angle = 2.0 / size

    faces = np.empty((6, size, size, env.channels), dtype=np.float32)
    done = [0]

    def one(face):
        _resample(env, lambda rows, off: _face_grid(face, size, rows, off), size, angle, filter, out=faces[face])
        done[0] += 1
        report(progress, done[0] / 6.0)

    if threads > 1:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(one, range(6)))
    else:
        for f in range(6):
            one(f)
    return faces


def environment_to_latlong(env: Environment, width: int, height: int, filter: str = "bilinear",
                           convention: str = "openexr", progress=None) -> np.ndarray:
    """A ``height x width`` panorama ``(H, W, C) float32`` of ``env`` in ``convention`` (§6)."""
    _check_filter(filter)
    return _resample(env, lambda rows, off: _latlong_grid(height, width, rows, off, convention), height,
                     2.0 * math.pi / width, filter, progress)


def environment_to_sphere(env: Environment, size: int, filter: str = "bilinear", progress=None) -> np.ndarray:
    """A ``size x size`` ``GL_SPHERE_MAP`` image ``(S, S, C) float32``; the eye looks along -Z (§5).

    Row 0 of the result is the top of the picture (t = 1); a consumer uploads it bottom row first, as any
    2D texture with v up (§1).
    """
    _check_filter(filter)
    return _resample(env, lambda rows, off: _sphere_grid(size, rows, off), size, 2.0 * math.pi / size, filter,
                     progress)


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
# Guessing a source's layout
# ---------------------------------------------------------------------------------------------------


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
