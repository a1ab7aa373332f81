"""Every image lookup in bakekit, one copy each: images (2D textures), lat-long panoramas and cube maps.

Texel-space coordinates. An image ``(H, W)`` or ``(H, W, C)`` is sampled at continuous ``(x, y)`` in
texels: column ``c``, row ``r`` has its centre at ``(c + 0.5, r + 0.5)`` (so ``x = u W``; which way ``v``
runs is the caller's, CONVENTIONS.md §1). Filters (:data:`FILTERS`):

- ``nearest``: the texel containing ``(x, y)``: ``(floor(x), floor(y))``;
- ``bilinear``: the four texels around ``(x - 0.5, y - 0.5)`` (GL_LINEAR);
- ``bicubic``: Keys' cubic convolution (a = -1/2, Catmull-Rom) over the 4 x 4 texels around it. It
  reproduces quadratics exactly. ``clamp_to_taps=True`` clamps each result to the range of its 16 taps (no
  overshoot: environment resampling uses it so no negative radiance rings round a bright sun).

Addressing of taps off the image (:data:`ADDRESS_MODES`), per axis: ``clamp`` (GL_CLAMP_TO_EDGE), ``wrap``
(GL_REPEAT) and ``mirror`` (GL_MIRRORED_REPEAT: ..., 1, 0, 0, 1, ..., n-1, n-1, n-2, ...).

Panoramas (:func:`sample_latlong`, CONVENTIONS.md §6) wrap their columns and continue across a pole at the
opposite longitude; cube maps (:func:`sample_cube`, §4, Table 8.19) select faces as GL does and, with
``seamless=True``, reach across face edges as GL_TEXTURE_CUBE_MAP_SEAMLESS does.

The precision rule (one, for every lookup):

1. **Coordinates in float64**, with one stated exception: a panorama's ``(x/W, y/H)`` along a *direction*
   is computed in float32, as GL computes texture coordinates (the resampling hot path, and what the
   committed references hold). Cube face selection and ``(s, t)`` are float64, so GL's tie rule on edges
   is decided exactly.
2. **Weights and blends in the image's float type**: the fractions are cast to it and every blend runs in
   it (float32 for images, float64 for a float64 array such as bump heights); integer images are read as
   float32.
3. **One blend**: bilinear is ``a + f (b - a)`` along a row, then the same between rows (GL's lerp). It
   is exact at ``f = 0`` and wherever ``a = b``, so clamped taps give the edge texel exactly. Bicubic sums
   each row of four taps with its weights, then the four rows.

So one panorama gives one answer whoever asks (a cube-map resampling or a scene's background).
"""
from __future__ import annotations

import numpy as np

from . import conventions as conv
from .conventions import CUBE_FACES, cube_face_direction, direction_to_cube_face
from .errors import InputError, OptionError

FILTERS = ("nearest", "bilinear", "bicubic")
ADDRESS_MODES = ("clamp", "wrap", "mirror")


def _check_filter(filter: str) -> str:
    filter = {"linear": "bilinear"}.get(filter, filter)  # GL's name for it
    if filter not in FILTERS:
        raise OptionError(f"unknown lookup filter {filter!r}; valid: {', '.join(FILTERS)}", "filter")
    return filter


# ---------------------------------------------------------------------------------------------------
# Weights and blends, shared by every lookup
# ---------------------------------------------------------------------------------------------------


def keys_weights(f: np.ndarray) -> np.ndarray:
    """Keys' cubic convolution (a = -1/2, Catmull-Rom) weights of the taps at -1, 0, 1, 2; ``(..., 4)``,
    in the dtype of ``f`` (``f`` in [0, 1), the fraction past tap 0). They sum to 1."""
    f2, f3 = f * f, f * f * f
    return np.stack([(-f3 + 2 * f2 - f) * 0.5, (3 * f3 - 5 * f2 + 2) * 0.5,
                     (-3 * f3 + 4 * f2 + f) * 0.5, (f3 - f2) * 0.5], axis=-1)


def lerp2(top, right, bottom, corner, fx, fy, fx_bottom=None):
    """Bilinear blend of four fetched taps ``(N, C)`` with weights ``fx, fy (N, 1)``, in place:
    ``top + fx (right - top)`` along each row, then ``fy`` between the rows. Returns the first array.
    ``fx_bottom``: the bottom row's own fraction when it differs (a row across a panorama's pole)."""
    right -= top
    right *= fx
    top += right
    corner -= bottom
    corner *= fx if fx_bottom is None else fx_bottom
    bottom += corner
    bottom -= top
    bottom *= fy
    top += bottom
    return top


def keys_sum(fetch, wx: np.ndarray, wy: np.ndarray, c: int, clamp_to_taps: bool = True,
             dtype=np.float32) -> np.ndarray:
    """Bicubic (Keys) lookup ``(M, C)`` from its 4 x 4 taps.

    ``fetch(da, db)`` gives the taps ``(M, C)`` at column offset ``da`` and row offset ``db`` (each in
    -1..2) from the texel before the sample; ``wx``, ``wy``: ``(M, 4)`` :func:`keys_weights` along a row and
    down a column. Each row is summed with ``wx``, then the rows with ``wy``. ``clamp_to_taps`` keeps
    Catmull-Rom's overshoot inside the taps' range, per channel.
    """
    m = wx.shape[0]
    out = np.zeros((m, c), dtype=dtype)
    if clamp_to_taps:
        lo = np.full((m, c), np.inf, dtype=dtype)
        hi = np.full((m, c), -np.inf, dtype=dtype)
    for b in range(4):
        row = np.zeros((m, c), dtype=dtype)
        for a in range(4):
            p = fetch(a - 1, b - 1)
            row += p * wx[:, a, None]
            if clamp_to_taps:
                np.minimum(lo, p, out=lo)
                np.maximum(hi, p, out=hi)
        out += row * wy[:, b, None]
    if clamp_to_taps:
        np.clip(out, lo, hi, out=out)
    return out


# ---------------------------------------------------------------------------------------------------
# Images (2D textures)
# ---------------------------------------------------------------------------------------------------


def address_index(index: np.ndarray, n: int, mode: str) -> np.ndarray:
    """Integer texel ``index`` (any shape) moved onto ``[0, n)`` by an addressing ``mode``
    (:data:`ADDRESS_MODES`)."""
    if mode == "clamp":
        return np.clip(index, 0, n - 1)
    if mode == "wrap":
        return np.mod(index, n)
    if mode == "mirror":
        k = np.mod(index, 2 * n)
        return np.where(k < n, k, 2 * n - 1 - k)
    raise OptionError(f"unknown addressing mode {mode!r}; valid: {', '.join(ADDRESS_MODES)}", "address")


def _image_float(image) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.float64:
        img = img.astype(np.float32, copy=False)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3 or img.shape[0] < 1 or img.shape[1] < 1:
        raise InputError(f"image: an image to sample is (H, W) or (H, W, C), not shape {np.shape(image)}")
    return img


def bilinear_taps(x: np.ndarray, y: np.ndarray, width: int, height: int, address_x: str = "clamp",
                  address_y: str = "clamp"):
    """The four taps and fractions of a bilinear lookup at texel coordinates ``x, y`` (``(M,) float64``).

    Returns ``(i0, i1, j0, j1, fx, fy)``: columns ``i0, i1`` and rows ``j0, j1`` (addressed, ``(M,)``
    int64) and the float64 fractions past ``i0, j0`` in [0, 1). Used by :func:`sample_image` and by callers
    that blend in their own arithmetic (preview's 8-bit GL filtering).
    """
    xs = np.asarray(x, dtype=np.float64) - 0.5
    ys = np.asarray(y, dtype=np.float64) - 0.5
    x0 = np.floor(xs)
    y0 = np.floor(ys)
    fx = xs - x0
    fy = ys - y0
    i0 = x0.astype(np.int64)
    j0 = y0.astype(np.int64)
    return (address_index(i0, width, address_x), address_index(i0 + 1, width, address_x),
            address_index(j0, height, address_y), address_index(j0 + 1, height, address_y), fx, fy)


def sample_image(image: np.ndarray, x: np.ndarray, y: np.ndarray, filter: str = "bilinear",
                 address: str | tuple[str, str] = "clamp", clamp_to_taps: bool = False) -> np.ndarray:
    """Sample ``image`` ``(H, W)`` or ``(H, W, C)`` at texel coordinates ``x, y`` (broadcastable, any shape).

    Texel ``(row r, column c)`` has its centre at ``(x, y) = (c + 0.5, r + 0.5)``. ``address``: one mode for
    both axes or ``(address_x, address_y)``. Returns ``(..., C)`` in the image's float type (float64 stays
    float64, anything else is float32), by the module's precision rule. Non-finite coordinates are the
    caller's to handle (they index texel 0 after addressing, or fail for ``clamp``).
    """
    filter = _check_filter(filter)
    ax, ay = (address, address) if isinstance(address, str) else address
    img = _image_float(image)
    h, w, c = img.shape
    shape = np.broadcast_shapes(np.shape(x), np.shape(y))
    xs = np.broadcast_to(np.asarray(x, dtype=np.float64), shape).reshape(-1)
    ys = np.broadcast_to(np.asarray(y, dtype=np.float64), shape).reshape(-1)
    flat = img.reshape(-1, c)
    if filter == "nearest":
        i = address_index(np.floor(xs).astype(np.int64), w, ax)
        j = address_index(np.floor(ys).astype(np.int64), h, ay)
        return np.take(flat, j * w + i, axis=0).reshape(shape + (c,))
    if filter == "bilinear":
        i0, i1, j0, j1, fx, fy = bilinear_taps(xs, ys, w, h, ax, ay)
        fx = fx.astype(img.dtype)[:, None]
        fy = fy.astype(img.dtype)[:, None]
        out = lerp2(np.take(flat, j0 * w + i0, axis=0), np.take(flat, j0 * w + i1, axis=0),
                    np.take(flat, j1 * w + i0, axis=0), np.take(flat, j1 * w + i1, axis=0), fx, fy)
        return out.reshape(shape + (c,))
    xs = xs - 0.5
    ys = ys - 0.5
    x0 = np.floor(xs)
    y0 = np.floor(ys)
    wx = keys_weights((xs - x0).astype(img.dtype))
    wy = keys_weights((ys - y0).astype(img.dtype))
    i0 = x0.astype(np.int64)
    j0 = y0.astype(np.int64)
    cols = [address_index(i0 + da, w, ax) for da in (-1, 0, 1, 2)]
    rows = [address_index(j0 + db, h, ay) * w for db in (-1, 0, 1, 2)]
    out = keys_sum(lambda da, db: np.take(flat, rows[db + 1] + cols[da + 1], axis=0), wx, wy, c,
                   clamp_to_taps, img.dtype)
    return out.reshape(shape + (c,))


# ---------------------------------------------------------------------------------------------------
# Cube maps (Table 8.19), as GL samples them
# ---------------------------------------------------------------------------------------------------


def check_faces(faces: np.ndarray) -> np.ndarray:
    """``faces`` as ``(6, N, N, C) float32`` (a ``(6, N, N)`` array gains C = 1); else InputError."""
    faces = np.asarray(faces, dtype=np.float32)
    if faces.ndim == 3:
        faces = faces[..., None]
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2] or faces.shape[1] < 1:
        raise InputError(f"a cube map is (6, N, N, C) square faces, not {faces.shape}")
    return faces


def extended_texel(face: np.ndarray, i: np.ndarray, j: np.ndarray, n: int) -> tuple:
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
    f1, i1, j1 = extended_texel(face, np.where(corner, ic, i), j, n)  # off in j only (or on the face)
    out = np.take(flat, (f1.astype(np.int64) * n + j1) * n + i1, axis=0)
    if np.any(corner):
        m = np.flatnonzero(corner)
        f2, i2, j2 = extended_texel(face[m], i[m], jc[m], n)  # off in i only
        own = np.take(flat, (face[m].astype(np.int64) * n + jc[m]) * n + ic[m], axis=0)
        other = np.take(flat, (f2.astype(np.int64) * n + j2) * n + i2, axis=0)
        out[m] = (out[m] + own + other) * np.float32(1.0 / 3.0)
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
    faces = check_faces(faces)
    filter = _check_filter(filter)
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
        out = lerp2(_fetch_cube(flat, n, face, i0, j0, seamless), _fetch_cube(flat, n, face, i0 + 1, j0, seamless),
                    _fetch_cube(flat, n, face, i0, j0 + 1, seamless),
                    _fetch_cube(flat, n, face, i0 + 1, j0 + 1, seamless), fu, fv)
        return out.reshape(shape + (c,))
    out = keys_sum(lambda da, db: _fetch_cube(flat, n, face, i0 + da, j0 + db, seamless),
                   keys_weights(fu[:, 0]), keys_weights(fv[:, 0]), c)
    return out.reshape(shape + (c,))


# ---------------------------------------------------------------------------------------------------
# Lat-long panoramas (§6): wrap across the meridian, cross the poles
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
    the pole at the opposite longitude, so the poles are filtered like any other point. Bicubic is clamped
    to its taps. Returns ``(..., C) float32``. Any width (the general path; see :func:`pad_panorama`).
    """
    filter = _check_filter(filter)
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
    fy = (y - y0).astype(np.float32)[:, None]
    if filter == "bilinear":
        rows = []
        for b in range(2):
            row, turned = _row_taps(y0 + b, h)
            xr = np.where(turned, x + 0.5 * w, x) if np.any(turned) else x
            x0 = np.floor(xr).astype(np.int64)
            fx = (xr - x0).astype(np.float32)[:, None]
            base = row * w
            rows += [np.take(flat, base + np.mod(x0, w), axis=0), np.take(flat, base + np.mod(x0 + 1, w), axis=0),
                     fx]
        top, right, fx0, bottom, corner, fx1 = rows  # a row across a pole has its own fraction
        return lerp2(top, right, bottom, corner, fx0, fy, fx1).reshape(shape + (c,))
    wy = keys_weights(fy[:, 0])
    out = np.zeros((x.shape[0], c), dtype=np.float32)
    lo = np.full((x.shape[0], c), np.inf, dtype=np.float32)
    hi = np.full((x.shape[0], c), -np.inf, dtype=np.float32)
    for b in range(4):
        row, turned = _row_taps(y0 - 1 + b, h)
        xr = np.where(turned, x + 0.5 * w, x) if np.any(turned) else x
        x0 = np.floor(xr).astype(np.int64)
        wx = keys_weights((xr - x0).astype(np.float32))
        base = row * w
        acc = np.zeros((x.shape[0], c), dtype=np.float32)
        for a in range(4):
            p = np.take(flat, base + np.mod(x0 - 1 + a, w), axis=0)
            acc += p * wx[:, a, None]
            np.minimum(lo, p, out=lo)
            np.maximum(hi, p, out=hi)
        out += acc * wy[:, b, None]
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


def sample_padded_latlong(padded: np.ndarray, pad: int, x_frac: np.ndarray, y_frac: np.ndarray,
                          filter: str) -> np.ndarray:
    """Bilinear or bicubic lookup ``(M, C) float32`` in a :func:`pad_panorama` border, at ``(M,)`` fractions
    ``x/W`` in [0, 1) and ``y/H``; the same values as :func:`sample_latlong_frac` where the taps stay within
    the border (``pad`` >= 2 for bicubic)."""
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
        return lerp2(np.take(flat, base, axis=0), np.take(flat, base + 1, axis=0),
                     np.take(flat, base + wp, axis=0), np.take(flat, base + wp + 1, axis=0), fx, fy)
    return keys_sum(lambda da, db: np.take(flat, base + (db * wp + da), axis=0),
                    keys_weights(fx[:, 0]), keys_weights(fy[:, 0]), c)


def bilinear_latlong(pano: np.ndarray, x_frac: np.ndarray, y_frac: np.ndarray) -> np.ndarray:
    """Bilinear lookup ``(M, C) float32`` in a panorama ``(H, W, C)`` at ``(M,)`` fractions, x/W in [0, 1).

    The same values as :func:`sample_latlong_frac` up to rounding, without a padded copy of the panorama:
    columns wrap by index, and the few samples within half a texel of a pole (whose taps cross it) take the
    general path. ``x_frac`` and ``y_frac`` are modified in place when float32 (scratch arrays).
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
    top = lerp2(np.take(flat, row0 + x0, axis=0), np.take(flat, row0 + x1, axis=0),
                np.take(flat, row1 + x0, axis=0), np.take(flat, row1 + x1, axis=0), fx, fy)
    if np.any(polar):
        top[polar] = sample_latlong_frac(pano, x_frac[polar].astype(np.float64), y_frac[polar].astype(np.float64),
                                         "bilinear")
    return top


def sample_latlong(pano: np.ndarray, directions: np.ndarray, filter: str = "bilinear",
                   convention: str = "openexr", padded: np.ndarray | None = None) -> np.ndarray:
    """Sample a panorama ``(H, W, C)`` along ``directions`` ``(..., 3)`` by its ``convention`` (§6).

    Returns ``(..., C) float32``. The one lookup of a panorama along directions (cube-map resampling and
    scene backgrounds both come here, so one panorama gives one answer). By the precision rule the texture
    coordinates are float32, as GL computes them, for every filter. ``padded``: a :func:`pad_panorama`
    border of 2 (even widths), which bicubic then reads instead of crossing the poles tap by tap.
    """
    filter = _check_filter(filter)
    pano = np.asarray(pano, dtype=np.float32)
    x_frac, y_frac = conv.direction_to_latlong(directions, convention, dtype=np.float32)
    shape = x_frac.shape
    x_frac, y_frac = x_frac.reshape(-1), y_frac.reshape(-1)
    if filter == "bilinear":
        out = bilinear_latlong(pano, x_frac, y_frac)
    elif filter == "bicubic" and padded is not None:
        out = sample_padded_latlong(padded, 2, x_frac, y_frac, filter)
    else:
        out = sample_latlong_frac(pano, x_frac, y_frac, filter)
    return out.reshape(shape + (pano.shape[-1],))


def latlong_side_face_coordinates(major_axis: int, major_sign: int, s_axis: int, s_values: np.ndarray,
                                  t_values: np.ndarray, convention: str = "openexr") -> tuple[np.ndarray, np.ndarray]:
    """Panorama coordinates of a cube face's texel grid whose ``y`` component varies by row only: the side
    faces ±X, ±Z (directions ``(R, W)`` with ``d[major_axis] = major_sign``, ``d[s_axis] = s_values (W,)``,
    ``d[1] = t_values (R,)``, all float32).

    Returns ``(x_frac (W,), y_frac (R, W))`` float32, bit for bit what :func:`~bakekit.conventions.direction_to_latlong`
    gives for the full grid in float32 (the same operations on the same values, element by element): the
    longitude of a side-face texel depends on its column only, so it is computed once per column, and the
    latitude ``atan2(y, hypot(x, z))`` reuses one ``hypot`` per column.
    """
    if major_axis == 1 or s_axis == 1:
        raise ValueError("latlong_side_face_coordinates: the caps ±Y vary in y across a row")
    row0 = np.zeros((len(s_values), 3), dtype=np.float32)
    row0[:, major_axis] = major_sign
    row0[:, s_axis] = s_values
    x_frac, _ = conv.direction_to_latlong(row0, convention, dtype=np.float32)
    horizontal = np.hypot(row0[:, 0], row0[:, 2])  # |hypot(x, -z)| for z-up is the same value
    lat = np.arctan2(np.asarray(t_values, dtype=np.float32)[:, None], horizontal[None, :])
    y_frac = 0.5 - lat * (1.0 / np.pi)
    return x_frac, y_frac


def bilinear_latlong_grid(pano: np.ndarray, x_frac: np.ndarray, y_frac: np.ndarray) -> np.ndarray:
    """:func:`bilinear_latlong` on a grid whose ``x/W`` depends on the column only: ``x_frac (W,)``, ``y_frac
    (R, W)`` float32; returns ``(R, W, C) float32``, the same values as :func:`bilinear_latlong` on the
    broadcast grid (every per-column quantity is computed once, by the same operations)."""
    h, w, c = pano.shape
    flat = pano.reshape(-1, c)
    x = x_frac * w
    x -= 0.5
    x[x < 0] += w
    x[x >= w] -= w
    y = y_frac * h
    y -= 0.5
    polar = (y < 0) | (y > h - 1)
    np.clip(y, 0, h - 1, out=y)
    x0 = x.astype(np.intp)
    y0 = y.astype(np.intp)
    fx = (x - x0).astype(np.float32)[None, :, None]
    fy = (y - y0).astype(np.float32)[..., None]
    x1 = x0 + 1
    x1[x1 == w] = 0
    row0 = y0 * w
    row1 = np.minimum(y0 + 1, h - 1) * w
    top = lerp2(np.take(flat, row0 + x0, axis=0), np.take(flat, row0 + x1, axis=0),
                np.take(flat, row1 + x0, axis=0), np.take(flat, row1 + x1, axis=0), fx, fy)
    if np.any(polar):
        xb = np.broadcast_to(x_frac, y_frac.shape)
        top[polar] = sample_latlong_frac(pano, xb[polar].astype(np.float64), y_frac[polar].astype(np.float64),
                                         "bilinear")
    return top
