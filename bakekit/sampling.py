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
``seamless=True``, reach across face edges by the cube's texel topology as GL_TEXTURE_CUBE_MAP_SEAMLESS
does, for bicubic's two-texel reach too (the rules at corners: the comment above :func:`check_faces`).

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

import functools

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
#
# Seamless taps. A filter tap (face f, column i, row j) may lie up to two texels off its face (bicubic's
# outer taps). Off one edge only, it is the texel of the face across that edge that the cube's surface puts
# there: unfold the two faces flat about their shared edge, and the tap k texels past the edge, at texel
# m along it, is the neighbour's texel k - 1 in from the edge, at the same place along it (the edge's own
# texel grid, as GL_TEXTURE_CUBE_MAP_SEAMLESS does for bilinear's one-texel reach; Table 8.19 says which
# edge of the neighbour it is and which way it runs: :func:`cube_edge_table`). This is exact texel
# topology, not a projection of the tap's direction, so the 4 x 4 neighbourhood of a point on an edge is
# the same set of texels seen from either face, and both faces give one value there.
#
# Corners. Off two edges at once (the quadrant past a cube corner) there is no texel: three faces meet at
# a cube vertex, not four. The rules:
#
#   bilinear: the quadrant's one tap is the mean of the three texels that meet at the vertex (GL's rule for
#             GL_TEXTURE_CUBE_MAP_SEAMLESS, what Mesa does, checked against it in test_gl_cubemap).
#   bicubic:  the quadrant's first tap (one past both edges) likewise; its three deeper taps are filled by
#             turning one neighbour's strip through 90 degrees about the vertex, the way the cube's surface
#             continues past the *edge the sample is near*:
#
#                      H-strip | quadrant            tap (a, b): a texels past the s edge (to face G),
#                      --------+---------                        b texels past the t edge (to face H)
#                         F    | G-strip             via H: F's H-strip tap b - 1 in from the s edge,
#                                                           a past the t edge (the quadrant as G's H-strip)
#                                                    via G: F's G-strip tap a - 1 in from the t edge,
#                                                           b past the s edge (the quadrant as H's G-strip)
#
#             value = lam (via H) + (1 - lam) (via G), lam = q / (p + q), p and q the sample's distances
#             (texels) to the s edge and to the t edge (lam = 1/2 at the vertex itself). On the F|G edge
#             (p = 0) the quadrant is exactly G's H-strip, as G itself sees it, so F and G agree there; on
#             the F|H edge likewise with H. The lookup is continuous on every face and across every edge;
#             only at the eight vertex points do the three faces' values differ, through the deeper taps'
#             weights alone (at most 2 x 9/256 + 1/256 of the local texel spread).
#   nearest:  never leaves its face (GL: seamless filtering changes linear filters only).

# sides of a face, by where a tap lies: column i < 0, i >= N, row j < 0, j >= N
_SIDE_S0, _SIDE_S1, _SIDE_T0, _SIDE_T1 = range(4)


def check_faces(faces: np.ndarray) -> np.ndarray:
    """``faces`` as ``(6, N, N, C) float32`` (a ``(6, N, N)`` array gains C = 1); else InputError."""
    faces = np.asarray(faces, dtype=np.float32)
    if faces.ndim == 3:
        faces = faces[..., None]
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2] or faces.shape[1] < 1:
        raise InputError(f"a cube map is (6, N, N, C) square faces, not {faces.shape}")
    return faces


@functools.lru_cache(maxsize=32)
def cube_edge_table(n: int) -> tuple[np.ndarray, ...]:
    """Where each face's edges lead on an ``n x n`` cube (§4, Table 8.19): arrays indexed ``[face, side]``
    (sides: column < 0, column >= n, row < 0, row >= n), plus ``along`` ``[face, side, m]``.

    Returns ``(neighbour (6, 4), across_is_column (6, 4) bool, from_far_edge (6, 4) bool, along (6, 4, n))``
    int64/bool: a tap ``k >= 1`` texels past side ``side`` of ``face``, at texel ``m`` along that side, is
    the neighbour's texel ``k - 1`` in from the shared edge (counted from column/row ``n - 1`` when
    ``from_far_edge``), in its column (``across_is_column``) or row, and at ``along[face, side, m]`` along it.
    Derived from the table itself: the centre of edge texel m, on the edge, is looked up on the neighbour.
    """
    neighbour = np.empty((6, 4), dtype=np.int64)
    across_is_column = np.empty((6, 4), dtype=bool)
    from_far_edge = np.empty((6, 4), dtype=bool)
    along = np.empty((6, 4, n), dtype=np.int64)
    centre = (np.arange(n) + 0.5) / n * 2.0 - 1.0  # texel centres: floor(coordinate * n) gives m back
    for f in range(6):
        for side in range(4):
            edge = np.full(n, -1.0 if side in (_SIDE_S0, _SIDE_T0) else 1.0)
            sc, tc = (edge, centre) if side in (_SIDE_S0, _SIDE_S1) else (centre, edge)
            d = cube_face_direction(f, sc, tc)  # (n, 3): on the edge, two components of magnitude 1
            own = CUBE_FACES[f].major_axis
            axis = next(a for a in range(3) if a != own and abs(abs(d[0, a]) - 1.0) < 1e-12
                        and np.all(np.abs(np.abs(d[:, a]) - 1.0) < 1e-12))
            g = 2 * axis + int(d[0, axis] < 0)
            cg = CUBE_FACES[g]
            s = (cg.sc_sign * d[:, cg.sc_axis] + 1.0) * 0.5
            t = (cg.tc_sign * d[:, cg.tc_axis] + 1.0) * 0.5
            s_on_edge = bool(np.all((s == 0.0) | (s == 1.0)))
            neighbour[f, side] = g
            across_is_column[f, side] = s_on_edge
            from_far_edge[f, side] = bool((s if s_on_edge else t)[0] == 1.0)
            other = t if s_on_edge else s
            along[f, side] = np.clip(np.floor(other * n), 0, n - 1).astype(np.int64)
    for a in (neighbour, across_is_column, from_far_edge, along):
        a.setflags(write=False)
    return neighbour, across_is_column, from_far_edge, along


def edge_texel(n: int, face: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple:
    """Taps ``(face, i, j)`` that lie off their face across one side only (and within it along that side),
    moved onto the face across it (:func:`cube_edge_table`); ``(M,)`` int64 each."""
    neighbour, across_is_column, from_far_edge, along = cube_edge_table(n)
    side = np.where(i < 0, _SIDE_S0, np.where(i >= n, _SIDE_S1, np.where(j < 0, _SIDE_T0, _SIDE_T1)))
    depth = np.where(i < 0, -i, np.where(i >= n, i - n + 1, np.where(j < 0, -j, j - n + 1)))
    m = np.where(side <= _SIDE_S1, j, i)
    inward = np.minimum(depth - 1, n - 1)  # faces under 2 texels: a tap two deep stops at the far side
    inward = np.where(from_far_edge[face, side], n - 1 - inward, inward)
    m2 = along[face, side, m]
    col = across_is_column[face, side]
    return neighbour[face, side], np.where(col, inward, m2), np.where(col, m2, inward)


def _cube_index(n: int, face, i, j) -> np.ndarray:
    return (face.astype(np.int64) * n + j) * n + i


def _fetch_cube(flat: np.ndarray, n: int, face, i, j, seamless: bool, corner_st=None) -> np.ndarray:
    """Texels ``(M, C)`` at (face, column i, row j), ``(M,)`` int64 each, i and j at most 2 off the face.

    Off the face: clamped to its edge, or (``seamless``) the neighbour's texel across the edge; in the
    quadrant past a corner the rule of the section comment above: the mean of the three texels that meet
    there for the first tap, and (bicubic, ``corner_st`` given) the blend of the two turned strips for the
    deeper ones, weighted by where the sample lies: ``corner_st = (s N, t N)``, its ``(M,)`` float64 coordinates in texels from the s = 0
    and t = 0 edges.
    """
    if not seamless:
        return np.take(flat, _cube_index(n, face, np.clip(i, 0, n - 1), np.clip(j, 0, n - 1)), axis=0)
    off_i = (i < 0) | (i >= n)
    off_j = (j < 0) | (j >= n)
    out = np.empty((len(face), flat.shape[1]), dtype=flat.dtype)
    inside = ~(off_i | off_j)
    out[inside] = np.take(flat, _cube_index(n, face[inside], i[inside], j[inside]), axis=0)
    edge = off_i ^ off_j
    if np.any(edge):
        g, gi, gj = edge_texel(n, face[edge], i[edge], j[edge])
        out[edge] = np.take(flat, _cube_index(n, g, gi, gj), axis=0)
    corner = off_i & off_j
    if np.any(corner):
        fc, ic, jc = face[corner], i[corner], j[corner]
        a = np.where(ic < 0, -ic, ic - n + 1)  # texels past the s edge, >= 1
        b = np.where(jc < 0, -jc, jc - n + 1)  # texels past the t edge, >= 1
        s_edge = np.where(ic < 0, 0, n - 1)  # the face's last column before the s edge
        t_edge = np.where(jc < 0, 0, n - 1)
        s_out = np.where(ic < 0, -1, 1)  # outward along i and along j
        t_out = np.where(jc < 0, -1, 1)
        # the quadrant's first tap (a = b = 1): the mean of the three texels that meet at the vertex
        own = np.take(flat, _cube_index(n, fc, s_edge, t_edge), axis=0)
        g, gi, gj = edge_texel(n, fc, s_edge + s_out, t_edge)
        h, hi, hj = edge_texel(n, fc, s_edge, t_edge + t_out)
        vals = np.take(flat, _cube_index(n, h, hi, hj), axis=0)
        vals += own
        vals += np.take(flat, _cube_index(n, g, gi, gj), axis=0)
        vals *= np.float32(1.0 / 3.0)
        deeper = (a > 1) | (b > 1)  # bicubic's outer quadrant taps
        if corner_st is not None and np.any(deeper):
            a, b, fd = a[deeper], b[deeper], fc[deeper]
            s_edge, t_edge, s_out, t_out = s_edge[deeper], t_edge[deeper], s_out[deeper], t_out[deeper]
            # via H: the H-strip tap (b - 1) in from the s edge, a past the t edge; via G: the G-strip tap
            # (a - 1) in from the t edge, b past the s edge (the quadrant turned onto each strip)
            h, hi, hj = edge_texel(n, fd, np.clip(s_edge - s_out * (b - 1), 0, n - 1), t_edge + t_out * a)
            g, gi, gj = edge_texel(n, fd, s_edge + s_out * b, np.clip(t_edge - t_out * (a - 1), 0, n - 1))
            sn, tn = corner_st[0][corner][deeper], corner_st[1][corner][deeper]
            p = np.where(s_out < 0, sn, n - sn)  # the sample's distance to the s edge, texels
            q = np.where(t_out < 0, tn, n - tn)
            total = p + q
            lam = np.where(total > 0, q / np.where(total > 0, total, 1.0), 0.5).astype(flat.dtype)[:, None]
            via_g = np.take(flat, _cube_index(n, g, gi, gj), axis=0)
            blend = np.take(flat, _cube_index(n, h, hi, hj), axis=0)
            blend -= via_g
            blend *= lam
            blend += via_g
            vals[deeper] = blend
        out[corner] = vals
    return out


def sample_cube(faces: np.ndarray, directions: np.ndarray, filter: str = "bilinear",
                seamless: bool = False) -> np.ndarray:
    """Look up a cube map along ``directions`` as OpenGL does (§4, Table 8.19).

    ``faces``: ``(6, N, N, C)``; ``directions``: ``(..., 3)``, any non-zero length. Returns ``(..., C) float32``.
    ``filter``: ``nearest`` (the texel containing (s, t)), ``bilinear`` (GL_LINEAR: the four texels around
    ``(s N - 0.5, t N - 0.5)``) or ``bicubic`` (Keys, clamped to its taps). Without ``seamless`` taps beyond
    a face's edge clamp to that edge (GL_CLAMP_TO_EDGE, GL's default); with ``seamless=True`` they are the
    adjacent face's texels by the cube's texel topology, as GL_TEXTURE_CUBE_MAP_SEAMLESS takes them, so
    bilinear and bicubic lookups agree on both sides of every edge; past a corner, bilinear averages the three
    texels that meet there (GL, Mesa) and bicubic follows the rule in the comment above :func:`check_faces`.
    Seamless bicubic needs faces of at least 2 x 2 (its taps reach two texels across an edge); 1 x 1 faces
    are looked up bilinearly. Ties on edges and corners pick z, then y, then x, as Mesa does (§4).
    """
    faces = check_faces(faces)
    filter = _check_filter(filter)
    n, c = faces.shape[1], faces.shape[3]
    if filter == "bicubic" and seamless and n < 2:
        filter = "bilinear"  # a 1 x 1 face has no two texels to cross into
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
    st = (s * n, t * n)
    out = keys_sum(lambda da, db: _fetch_cube(flat, n, face, i0 + da, j0 + db, seamless, st),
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



def spread_channels(fraction: np.ndarray, channels: int) -> np.ndarray:
    """A per-texel weight ``(..., 1)`` repeated over ``channels`` into a contiguous ``(..., C)`` array, so a
    blend's multiplications run over whole rows: numpy's loop over a broadcast last axis of length 3 costs
    about three times the contiguous one (measured here: a bilinear blend of 32k RGB texels 0.45 ms against
    0.15 ms), and the values are the same. (One strided copy per channel: half the time of ``np.repeat``.)"""
    if channels == 1:
        return fraction
    out = np.empty(fraction.shape[:-1] + (channels,), dtype=fraction.dtype)
    for k in range(channels):
        out[..., k] = fraction[..., 0]
    return out


def _wrapped_bilinear(flat: np.ndarray, w: int, h: int, x0: np.ndarray, y0: np.ndarray, fx: np.ndarray,
                      fy: np.ndarray, rows=None, x1: np.ndarray | None = None) -> np.ndarray:
    """The bilinear blend of a panorama's taps at integer corners ``(x0, y0)``: longitude wraps (column
    ``w`` is column 0), latitude clamps at the last row; ``flat`` is the ``(H * W, C)`` image, ``fx, fy``
    the fractions, broadcast against the taps (best spread over the channels: :func:`spread_channels`).
    ``rows``: the taps' row offsets ``(y0 W, min(y0 + 1, H - 1) W)`` and ``x1`` the wrapped next column,
    when the caller has them."""
    if x1 is None:
        x1 = x0 + 1
        x1[x1 == w] = 0
    if rows is None:
        row0 = y0 * w
        row1 = np.minimum(y0 + 1, h - 1) * w
    else:
        row0, row1 = rows
    return lerp2(np.take(flat, row0 + x0, axis=0), np.take(flat, row0 + x1, axis=0),
                 np.take(flat, row1 + x0, axis=0), np.take(flat, row1 + x1, axis=0), fx, fy)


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
    fx = spread_channels((x - x0).astype(np.float32)[:, None], c)
    fy = spread_channels((y - y0).astype(np.float32)[:, None], c)
    top = _wrapped_bilinear(flat, w, h, x0, y0, fx, fy)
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


def latlong_row_taps(height: int, y_frac: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The row half of a bilinear panorama lookup at ``y/H`` fractions ``y_frac`` (any shape, float32), for a
    panorama of ``height`` rows: ``(y0 intp, fy float32 (..., 1), polar bool)``, the first row, the fraction
    towards the next and whether the taps cross a pole (those samples take the general path). The operations
    of :func:`bilinear_latlong`, so a caller may compute them once for several lookups that share rows."""
    y = y_frac * height
    y -= 0.5
    polar = (y < 0) | (y > height - 1)
    np.clip(y, 0, height - 1, out=y)
    y0 = y.astype(np.intp)
    fy = (y - y0).astype(np.float32)[..., None]
    return y0, fy, polar


def bilinear_latlong_grid(pano: np.ndarray, x_frac: np.ndarray, y_frac: np.ndarray, row_taps=None,
                          column_taps=None) -> np.ndarray:
    """:func:`bilinear_latlong` on a grid whose ``x/W`` depends on the column only: ``x_frac (W,)``, ``y_frac
    (R, W)`` float32; returns ``(R, W, C) float32``, the same values as :func:`bilinear_latlong` on the
    broadcast grid (every per-column quantity is computed once, by the same operations). The caller may
    pass what it has computed once for several lookups (the four side faces share their rows):
    ``row_taps`` ``(y0, fy (R, W, C), polar, row0, row1)`` (:func:`latlong_row_taps` spread over the
    channels, and the rows' offsets ``y0 W``, ``min(y0 + 1, H - 1) W``) and ``column_taps``
    ``(x0, x1, fx (1, W, C))`` (:func:`latlong_column_taps`)."""
    h, w, c = pano.shape
    flat = pano.reshape(-1, c)
    x0, x1, fx = latlong_column_taps(w, x_frac, c) if column_taps is None else column_taps
    if row_taps is None:
        y0, fy, polar = latlong_row_taps(h, y_frac)
        fy, rows = spread_channels(fy, c), None
    else:
        y0, fy, polar, row0, row1 = row_taps
        rows = (row0, row1)
    top = _wrapped_bilinear(flat, w, h, x0, y0, fx, fy, rows, x1)
    if np.any(polar):
        xb = np.broadcast_to(x_frac, y_frac.shape)
        top[polar] = sample_latlong_frac(pano, xb[polar].astype(np.float64), y_frac[polar].astype(np.float64),
                                         "bilinear")
    return top


def latlong_column_taps(width: int, x_frac: np.ndarray, channels: int):
    """The column half of a bilinear panorama lookup at ``x/W`` fractions ``x_frac (W,)`` float32 in [0, 1):
    ``(x0, x1, fx (1, W, C) float32)``: the first column, the next one (column ``W`` wraps to 0) and the
    fraction towards it, spread over ``channels``; the operations of :func:`bilinear_latlong`."""
    x = x_frac * width
    x -= 0.5
    x[x < 0] += width
    x[x >= width] -= width
    x0 = x.astype(np.intp)
    x1 = x0 + 1
    x1[x1 == width] = 0
    return x0, x1, spread_channels((x - x0).astype(np.float32)[None, :, None], channels)


def latlong_cap_face_coordinates(major_sign: int, s_values: np.ndarray, t_values: np.ndarray,
                                 convention: str = "openexr") -> tuple[np.ndarray, np.ndarray]:
    """Panorama coordinates of a cap face's texel grid (±Y: directions ``(s_values[c], major_sign, t_values[r])``,
    ``s_values (W,)``, ``t_values (R,)`` float32): ``(x_frac, y_frac)``, each ``(R, W) float32``.

    Bit for bit what :func:`~bakekit.conventions.direction_to_latlong` gives for the full grid in float32,
    with half the arctangents and hypotenuses when the columns are mirror images (``s[c] = -s[W-1-c]``
    exactly, true of texel centres whenever ``W`` divides evenly, as powers of two do): ``hypot`` is even
    and ``arctan2(-x, z) = -arctan2(x, z)`` in IEEE arithmetic, so the left half is the right half mirrored,
    its longitude negated, before the same final operations; when the rows are mirror images as well (a
    whole face) the latitude takes a quarter. Other conventions and grids: the general path.
    """
    s = np.asarray(s_values, dtype=np.float32)
    t = np.asarray(t_values, dtype=np.float32)
    w, half = len(s), len(s) // 2
    if convention not in ("openexr", "mirrored") or w % 2 or not np.array_equal(s[:half], -s[::-1][:half]) \
            or not np.all(s[half:] > 0):
        d = np.empty((len(t), w, 3), dtype=np.float32)
        d[..., 0], d[..., 1], d[..., 2] = s[None, :], major_sign, t[:, None]
        return conv.direction_to_latlong(d, convention, dtype=np.float32)
    dx = np.broadcast_to(s[None, half:], (len(t), w - half))
    dz = np.broadcast_to(t[:, None], dx.shape)
    r, mid = len(t), len(t) // 2
    if r % 2 == 0 and np.array_equal(t[:mid], -t[::-1][:mid]):
        # the rows are mirror images too (a whole face): the latitude of a quarter, mirrored
        quarter = np.arctan2(np.full((r - mid, w - half), major_sign, dtype=np.float32), np.hypot(dx[mid:], dz[mid:]))
        lat_half = np.concatenate([quarter[::-1], quarter])
    else:
        lat_half = np.arctan2(np.full(dx.shape, major_sign, dtype=np.float32), np.hypot(dx, dz))
    lon_half = np.arctan2(dx, dz)
    # the last operations of direction_to_latlong, each half from its own values: (-a) / b is -(a / b) and
    # 0.5 - (-q) is 0.5 + q exactly, so the left half needs no arctangent and no division of its own
    turn = lon_half / (2.0 * np.pi)
    x_frac = np.empty((len(t), w), dtype=np.float32)
    right, left = (np.subtract, np.add) if convention == "openexr" else (np.add, np.subtract)
    right(np.float32(0.5), turn, out=x_frac[:, half:])
    left(np.float32(0.5), turn[:, ::-1], out=x_frac[:, :half])
    # np.mod(x, 1.0) for these x (within a rounding of [0, 1]): x + 1 below 0, x - 1 from 1 up, else x itself
    x_frac[x_frac < 0.0] += np.float32(1.0)
    x_frac[x_frac >= 1.0] -= np.float32(1.0)
    x_frac[x_frac >= 1.0] = 0.0
    y_half = np.float32(0.5) - lat_half * np.float32(1.0 / np.pi)
    y_frac = np.empty((len(t), w), dtype=np.float32)
    y_frac[:, half:] = y_half
    y_frac[:, :half] = y_half[:, ::-1]
    return x_frac, y_frac
