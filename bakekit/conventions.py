"""Every OpenGL convention bakekit follows, in one place (``shared/CONVENTIONS.md``).

A reader who wants to know which way is up, where a texel's centre is, which cube face a direction
selects or where +X sits in a panorama finds it here and nowhere else. Sections cited as "§N" are the
sections of CONVENTIONS.md.

Coordinates are float64 for geometry; callers cast images to float32 afterwards.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# ---------------------------------------------------------------------------------------------------
# §1 Images, rows and UVs
# ---------------------------------------------------------------------------------------------------
# Row 0 of an array is the first row of the file (the top row in a viewer). UVs are OpenGL/OBJ: u to the
# right, v *up* the image. Texel (r, c) of an H x W image has its centre at
#     u = (c + 0.5) / W,   v = 1 - (r + 0.5) / H.


def texel_centres(n: int) -> np.ndarray:
    """``(i + 0.5) / n`` for ``i = 0 .. n-1``: ``(n,) float64``, the centres of n equal cells of [0, 1].

    The one grid behind texel columns (u), rows (``1 - v``), cube-face s and t (§4), panorama fractions
    (§6) and the strata of a texel's sub-samples.
    """
    return (np.arange(n, dtype=np.float64) + 0.5) / n


def texel_centres_uv(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Texel-centre coordinates of an ``height x width`` texture (§1).

    Returns ``(u, v)``, each ``(H, W) float64``: u grows along a row, v grows towards row 0.
    """
    u, v = texel_centre_axes(height, width)
    return np.broadcast_to(u[None, :], (height, width)), np.broadcast_to(v[:, None], (height, width))


def texel_centre_axes(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The two axes of :func:`texel_centres_uv` (§1): ``u (W,) float64`` along a row, ``u = (c + 0.5) / W``,
    and ``v (H,) float64`` down the rows, ``v = 1 - (r + 0.5) / H`` (growing towards row 0).

    For code that broadcasts a ``(1, W)`` row against an ``(H, 1)`` column: ``u[None, :]``, ``v[:, None]``.
    """
    u = texel_centres(width)
    v = 1.0 - texel_centres(height)
    return u, v


def uv_to_pixel(u: np.ndarray, v: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous pixel coordinates ``(x, y)`` of texture coordinates (§1).

    ``x = u * W`` and ``y = (1 - v) * H`` in the pixel grid whose texel centres sit at integer + 0.5.
    """
    return np.asarray(u) * width, (1.0 - np.asarray(v)) * height


def gltf_uv_to_gl(uv: np.ndarray) -> np.ndarray:
    """glTF stores v growing *down* (§1): ``v_gl = 1 - v_gltf``. ``(N, 2)`` in, ``(N, 2)`` out."""
    uv = np.array(uv, dtype=np.float64, copy=True)
    uv[..., 1] = 1.0 - uv[..., 1]
    return uv


gl_uv_to_gltf = gltf_uv_to_gl  # the conversion is its own inverse


# ---------------------------------------------------------------------------------------------------
# §2 Tangent-space normal maps
# ---------------------------------------------------------------------------------------------------
# x along T (increasing u), y along B (increasing v, towards row 0), z along N. OpenGL, "Y+", green up.
# DirectX ("Y-") negates y. For a height map: n = normalize(-S dh/dx, -S dh/dy, 1) with x to the right and
# y towards row 0, so a hill has a bright green upper flank and a bright red right flank.

Y_CONVENTIONS = ("y-up", "y-down")


def apply_y_convention(normals: np.ndarray, y_down: bool) -> np.ndarray:
    """Return normals in the requested green convention: ``y_down`` negates y (DirectX), in place."""
    if y_down:
        normals[..., 1] *= -1.0
    return normals


# ---------------------------------------------------------------------------------------------------
# §4 Cube maps: OpenGL 4.6 core, section 8.13, Table 8.19
# ---------------------------------------------------------------------------------------------------
#
#                 major   sc     tc          face texel (i, j): s = (i+.5)/N, t = (j+.5)/N
#   +X  POSITIVE_X  +rx   -rz    -ry         sc = 2s-1, tc = 2t-1; row j = 0 is t = 0, no flip.
#   -X  NEGATIVE_X  -rx   +rz    -ry         On the side faces row 0 looks towards +Y; row 0 of +Y
#   +Y  POSITIVE_Y  +ry   +rx    +rz         looks towards -Z, row 0 of -Y towards +Z.
#   -Y  NEGATIVE_Y  -ry   +rx    -rz
#   +Z  POSITIVE_Z  +rz   +rx    -ry         s = (sc/|ma| + 1)/2,  t = (tc/|ma| + 1)/2
#   -Z  NEGATIVE_Z  -rz   -rx    -ry


@dataclass(frozen=True)
class CubeFace:
    """One row of Table 8.19. Axes are 0, 1, 2 for x, y, z; signs are +1 or -1."""

    name: str  # bakekit's file stem
    target: str  # the OpenGL target name
    gl_enum: int  # its value
    major_axis: int
    major_sign: int
    sc_axis: int
    sc_sign: int
    tc_axis: int
    tc_sign: int


CUBE_FACES: tuple[CubeFace, ...] = (
    CubeFace("posx", "GL_TEXTURE_CUBE_MAP_POSITIVE_X", 0x8515, 0, +1, 2, -1, 1, -1),
    CubeFace("negx", "GL_TEXTURE_CUBE_MAP_NEGATIVE_X", 0x8516, 0, -1, 2, +1, 1, -1),
    CubeFace("posy", "GL_TEXTURE_CUBE_MAP_POSITIVE_Y", 0x8517, 1, +1, 0, +1, 2, +1),
    CubeFace("negy", "GL_TEXTURE_CUBE_MAP_NEGATIVE_Y", 0x8518, 1, -1, 0, +1, 2, -1),
    CubeFace("posz", "GL_TEXTURE_CUBE_MAP_POSITIVE_Z", 0x8519, 2, +1, 0, +1, 1, -1),
    CubeFace("negz", "GL_TEXTURE_CUBE_MAP_NEGATIVE_Z", 0x851A, 2, -1, 0, -1, 1, -1),
)
"""Face order +X, -X, +Y, -Y, +Z, -Z: the order of the GL targets and of bakekit's face lists."""

CUBE_FACE_NAMES: tuple[str, ...] = tuple(f.name for f in CUBE_FACES)


def cube_face_direction(face: int, sc: np.ndarray, tc: np.ndarray) -> np.ndarray:
    """Unnormalised direction of face coordinates ``sc, tc`` in [-1, 1] on face index ``face`` (§4).

    ``sc``, ``tc``: arrays of one shape ``S``. Returns ``S + (3,) float64`` with ``|major| = 1``; for
    +X that is ``(1, -tc, -sc)``.
    """
    f = CUBE_FACES[face]
    sc = np.asarray(sc, dtype=np.float64)
    tc = np.asarray(tc, dtype=np.float64)
    d = np.empty(np.broadcast(sc, tc).shape + (3,), dtype=np.float64)
    d[..., f.major_axis] = f.major_sign
    d[..., f.sc_axis] = f.sc_sign * sc
    d[..., f.tc_axis] = f.tc_sign * tc
    return d


def face_directions(face: int, size: int, normalise: bool = True) -> np.ndarray:
    """Directions through the texel centres of an ``size x size`` face (§4).

    Returns ``(size, size, 3) float64``; element ``[j, i]`` is texel column i, row j, at
    ``s = (i + 0.5)/N``, ``t = (j + 0.5)/N``. Row 0 is t = 0 (uploaded first, no flip).
    """
    st = texel_centres(size) * 2.0 - 1.0
    d = cube_face_direction(face, st[None, :], st[:, None])
    if normalise:
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d


def direction_to_cube_face(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Face index and ``(s, t)`` in [0, 1] for each direction (§4), as GL selects them.

    ``directions``: ``(..., 3)``, any non-zero length. Ties of the major axis (directions exactly on an edge
    or corner) go to z, then y, then x: what Mesa's llvmpipe does (measured in real GL on all 98 edge and
    corner directions with components in {-1, -1/2, 0, 1/2, 1}; the GL spec leaves ties to the
    implementation). The zero vector maps to +Z, s = t = 0.5. Returns
    ``(face (...) int8, s (...) float64, t (...) float64)``.
    """
    d = np.asarray(directions, dtype=np.float64)
    ax, ay, az = np.abs(d[..., 0]), np.abs(d[..., 1]), np.abs(d[..., 2])
    is_z = (az >= ax) & (az >= ay)
    is_y = ~is_z & (ay >= ax)
    major = np.where(is_z, 2, np.where(is_y, 1, 0))
    positive = np.take_along_axis(d, major[..., None], axis=-1)[..., 0] >= 0
    face = (2 * major + np.where(positive, 0, 1)).astype(np.int8)
    s = np.empty(d.shape[:-1])
    t = np.empty(d.shape[:-1])
    for k, f in enumerate(CUBE_FACES):
        m = face == k
        if not np.any(m):
            continue
        dm = d[m]
        ma = np.abs(dm[:, f.major_axis])
        ma = np.where(ma > 0, ma, 1.0)
        s[m] = (f.sc_sign * dm[:, f.sc_axis] / ma + 1.0) * 0.5
        t[m] = (f.tc_sign * dm[:, f.tc_axis] / ma + 1.0) * 0.5
    return face, s, t


# ---------------------------------------------------------------------------------------------------
# §5 Environment-map lookups
# ---------------------------------------------------------------------------------------------------


def reflect(incident: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``GL_REFLECTION_MAP``: ``r = u - 2 (n . u) n`` (§5). ``(..., 3)`` unit vectors in, ``(..., 3)`` out."""
    return incident - 2.0 * np.sum(normal * incident, axis=-1, keepdims=True) * normal


def sphere_map_st(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``GL_SPHERE_MAP`` coordinates of eye-space reflection vectors ``r`` ``(..., 3)`` (§5).

    ``m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2)``, ``s = rx/m + 0.5``, ``t = ry/m + 0.5``. At r = (0, 0, -1) m is 0;
    that single direction maps to the rim point (0.5, 1.0) rather than NaN.
    """
    r = np.asarray(r, dtype=np.float64)
    m = 2.0 * np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2 + (r[..., 2] + 1.0) ** 2)
    safe = np.where(m > 0, m, 1.0)
    s = np.where(m > 0, r[..., 0] / safe + 0.5, 0.5)
    t = np.where(m > 0, r[..., 1] / safe + 0.5, 1.0)
    return s, t


# ---------------------------------------------------------------------------------------------------
# §6 Lat-long panoramas
# ---------------------------------------------------------------------------------------------------
# A panorama convention maps continuous pixel coordinates (x/W, y/H) in [0, 1]^2 (top-left origin, pixel
# centres at (i + 0.5)/W) to directions in bakekit's y-up world. The default is OpenEXR's ImfEnvmap:
#     longitude = -2 pi (x/W - 0.5),  latitude = -pi (y/H - 0.5),
#     direction = (sin(lon) cos(lat), sin(lat), cos(lon) cos(lat))
# centre -> +Z, +X a quarter of the width left of the centre, top row -> +Y.
#
#   convention   centre of image   a quarter right of centre   up (top row)   used by
#   openexr      +Z                -X                          +Y             OpenEXR ImfEnvmap (default)
#   mirrored     +Z                +X                          +Y             cmft, py360convert
#   x-centre     +X                +Z                          +Y             three.js equirectUv, glTF viewers
#   z-up         +X (Blender's)    -Y (Blender's)              +Z (Blender's) Blender/Cycles environment
#
# Checked against the sources (read through the search tool, 2026-12):
#   OpenEXR ImfEnvmap.cpp  LatLongMap::direction: lon = -2 pi (x/W' - 0.5), lat = -pi (y/H' - 0.5),
#                          dir = (sin lon cos lat, sin lat, cos lon cos lat), W' = W - 1 (edge-inclusive).
#   py360convert           u = ((x + 0.5)/w - 0.5) 2 pi, v = -((y + 0.5)/h - 0.5) pi,
#                          dir = (cos v sin u, sin v, cos v cos u): +X right of centre (mirrored).
#   cmft latLongFromVec    u = (pi + atan2(x, z)) / 2 pi, v = acos(y) / pi: the same mirrored map (sampled
#                          at i/(N-1), a half-texel shift, and clamped at the meridian).
#   three.js equirectUv    u = atan2(z, x) / 2 pi + 0.5, v = asin(y) / pi + 0.5 (v up, flipY): +X centre.
#   Cycles projection.h    u = 0.5 - atan2(y_b, x_b) / 2 pi, v_up = 1 - acos(z_b) / pi in Blender's z-up
#                          world: +X_b at the centre, -Y_b a quarter right, +Z_b on the top row. (Earlier
#                          notes said "-X at the centre"; the Cycles source says +X.)
# Blender's world maps to bakekit's y-up world as Blender's glTF exporter maps it:
# (x, y, z)_blender -> (x, z, -y). Through that map "z-up" is the same panorama as "x-centre" (a test
# checks it); the name exists so a user holding a Blender HDRI can say what they have.

PANORAMA_CONVENTIONS = ("openexr", "mirrored", "x-centre", "z-up")
DEFAULT_PANORAMA_CONVENTION = "openexr"


def _check_convention(convention: str) -> None:
    if convention not in PANORAMA_CONVENTIONS:
        from .errors import OptionError

        raise OptionError(
            f"unknown panorama convention {convention!r}; valid: {', '.join(PANORAMA_CONVENTIONS)}",
            "pano_convention",
        )


def latlong_to_direction(x_frac: np.ndarray, y_frac: np.ndarray, convention: str = "openexr") -> np.ndarray:
    """Directions ``(..., 3) float64`` (unit, y-up world) for panorama coordinates ``x/W, y/H`` in [0, 1] (§6)."""
    _check_convention(convention)
    x_frac = np.asarray(x_frac, dtype=np.float64)
    y_frac = np.asarray(y_frac, dtype=np.float64)
    lat = -np.pi * (y_frac - 0.5)
    cl, sl = np.cos(lat), np.sin(lat)
    shape = np.broadcast(x_frac, y_frac).shape
    d = np.empty(shape + (3,), dtype=np.float64)
    if convention == "openexr":
        lon = -2.0 * np.pi * (x_frac - 0.5)
        d[..., 0], d[..., 1], d[..., 2] = np.sin(lon) * cl, sl, np.cos(lon) * cl
    elif convention == "mirrored":
        lon = 2.0 * np.pi * (x_frac - 0.5)
        d[..., 0], d[..., 1], d[..., 2] = np.sin(lon) * cl, sl, np.cos(lon) * cl
    elif convention == "x-centre":
        phi = 2.0 * np.pi * (x_frac - 0.5)
        d[..., 0], d[..., 1], d[..., 2] = np.cos(phi) * cl, sl, np.sin(phi) * cl
    else:  # z-up: Cycles' equirectangular_to_direction, phi = pi - 2 pi u, theta = pi (1 - v_up)
        phi = np.pi - 2.0 * np.pi * x_frac
        bx, by, bz = np.cos(phi) * cl, np.sin(phi) * cl, sl  # Blender's z-up world
        d[..., 0], d[..., 1], d[..., 2] = bx, bz, -by  # (x, y, z)_blender -> (x, z, -y)
    return d


def direction_to_latlong(directions: np.ndarray, convention: str = "openexr",
                         dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Panorama coordinates ``(x/W, y/H)``, each ``(...)`` in [0, 1], of directions ``(..., 3)`` (§6).

    The inverse of :func:`latlong_to_direction`; x/W wraps into [0, 1). ``directions`` need not be unit
    length. The poles (no horizontal component) take longitude 0 (atan2(0, 0) = 0), so they stay finite;
    the zero vector maps to the centre (0.5, 0.5). ``dtype=np.float32`` computes in single precision, as a
    GPU does a texture lookup (2.5 times faster; x/W off by at most ~1e-7, a 4096-wide panorama's
    texel / 2000), for the resampling hot path only.
    """
    _check_convention(convention)
    d = np.asarray(directions, dtype=dtype)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    # latitude as atan2(up, horizontal length): needs no normalisation and stays accurate at the poles
    if convention == "z-up":
        bx, by, bz = dx, -dz, dy  # bakekit's (x, y, z) -> Blender's (x, -z, y)
        lat = np.arctan2(bz, np.hypot(bx, by))
        x_frac = 0.5 - np.arctan2(by, bx) / (2.0 * np.pi)
    else:
        lat = np.arctan2(dy, np.hypot(dx, dz))
        if convention == "openexr":
            x_frac = 0.5 - np.arctan2(dx, dz) / (2.0 * np.pi)
        elif convention == "mirrored":
            x_frac = 0.5 + np.arctan2(dx, dz) / (2.0 * np.pi)
        else:  # x-centre
            x_frac = 0.5 + np.arctan2(dz, dx) / (2.0 * np.pi)
    y_frac = 0.5 - lat * (1.0 / np.pi)
    x_frac = np.mod(x_frac, 1.0)
    if dtype == np.float32:  # x_frac just below 1 may round up to 1.0 in float32: wrap it to 0
        x_frac[x_frac >= 1.0] = 0.0
    return x_frac, y_frac
