"""A CPU renderer of what an OpenGL consumer shows: DOT3 bump mapping and reflection mapping.

Visibility is ray casting through Embree (``embreex``), one ray through the centre of every pixel; the
barycentric coordinates of the hit are recomputed in float64 from the ray and the triangle, which is
exactly GL's perspective-correct interpolation at the pixel centre. No Python loop runs per pixel.

Camera (GL's ``gluLookAt`` and ``gluPerspective``): ``eye``, ``target``, ``up``, vertical field of view
``fov`` in degrees, ``width x height`` pixels. Pixel (column i, row j) of the output, row 0 the top row as
an image viewer shows it, is the ray through normalised device coordinates
``x = (i + 0.5) / W * 2 - 1``, ``y = 1 - (j + 0.5) / H * 2``. GL's framebuffer has row 0 at the bottom;
the GL consumer in ``samples/`` flips on read-back.

Textures follow CONVENTIONS.md §1: UVs have v up; GL uploads the file's bottom row first, so t = v and
texel (row r, column c) has its centre at ``u = (c + .5)/W``, ``v = 1 - (r + .5)/H``. Filters
(:data:`FILTERS`): ``nearest`` (texel ``floor(u W), floor(v H)``) and ``linear`` (bilinear between the four
nearest texel centres), both with ``GL_REPEAT`` wrapping and no mipmaps, as the consumer is set up.

Shading (:data:`SHADINGS`): ``dot3`` (the seed's texture stages or its Cg program, :mod:`bakekit.lightvec`),
``envmap`` (a mirror: ``r = u - 2 (n.u) n``, CONVENTIONS.md §5, looked up in a cube map) and ``normals``
(the interpolated normal encoded ``0.5 n + 0.5``, for checking geometry).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import lightvec
from .conventions import texel_centres
from .encode import normalise_vectors
from .errors import InputError, MeshError, OptionError
from .raycast import interpolate
from .sampling import bilinear_taps, sample_cube, sample_image

FILTERS = ("nearest", "linear")
SHADINGS = ("dot3", "envmap", "normals")
LIGHT_VECTOR_MODES = ("vertex", "pixel")
ENVMAP_SPACES = ("world", "eye")
REFLECT_MODES = ("pixel", "vertex")


# ---------------------------------------------------------------------------------------------------
# Camera
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Camera:
    """A pinhole camera as ``gluLookAt(eye, target, up)`` with ``gluPerspective(fov, W/H, near, far)``."""

    eye: tuple[float, float, float] = (0.0, 0.0, 5.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov: float = 45.0
    width: int = 512
    height: int = 512

    def __post_init__(self):
        if not (0.0 < self.fov < 180.0):
            raise OptionError(f"field of view must be between 0 and 180 degrees, not {self.fov}", "fov")
        if self.width < 1 or self.height < 1:
            raise OptionError(f"image size must be positive, not {self.width}x{self.height}", "size")
        forward = np.subtract(self.target, self.eye, dtype=np.float64)
        if not np.linalg.norm(forward) > 0:
            raise OptionError("eye and target are the same point", "target")
        if np.linalg.norm(np.cross(forward, np.asarray(self.up, dtype=np.float64))) <= 1e-12 * np.linalg.norm(forward):
            raise OptionError("the up vector is parallel to the viewing direction", "up")

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eye-space axes in world coordinates: ``right (x), up (y), back (z)`` (GL's eye looks down -z)."""
        forward = normalise_vectors(np.subtract(self.target, self.eye, dtype=np.float64))
        right = normalise_vectors(np.cross(forward, np.asarray(self.up, dtype=np.float64)))
        up = np.cross(right, forward)
        return right, up, -forward

    def view_matrix(self) -> np.ndarray:
        """``gluLookAt`` as a ``(4, 4) float64`` matrix (world to eye; column vectors)."""
        right, up, back = self.basis()
        rot = np.stack([right, up, back])
        m = np.eye(4)
        m[:3, :3] = rot
        m[:3, 3] = -rot @ np.asarray(self.eye, dtype=np.float64)
        return m

    def projection_matrix(self, near: float, far: float) -> np.ndarray:
        """``gluPerspective(fov, W/H, near, far)`` as a ``(4, 4) float64`` matrix."""
        f = 1.0 / np.tan(np.radians(self.fov) / 2.0)
        aspect = self.width / self.height
        m = np.zeros((4, 4))
        m[0, 0] = f / aspect
        m[1, 1] = f
        m[2, 2] = (far + near) / (near - far)
        m[2, 3] = 2.0 * far * near / (near - far)
        m[3, 2] = -1.0
        return m

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit ray directions through every pixel centre, ``(H * W, 3) float64``, row 0 (top) first.

        Returns ``(origin (3,), directions)``; every ray starts at the eye.
        """
        right, up, back = self.basis()
        tan_half = np.tan(np.radians(self.fov) / 2.0)
        aspect = self.width / self.height
        x = (texel_centres(self.width) * 2.0 - 1.0) * tan_half * aspect
        y = (1.0 - texel_centres(self.height) * 2.0) * tan_half
        d = (x[None, :, None] * right + y[:, None, None] * up - back).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.asarray(self.eye, dtype=np.float64), d


# ---------------------------------------------------------------------------------------------------
# Ray casting
# ---------------------------------------------------------------------------------------------------


@dataclass
class Hits:
    """First hits of a batch of rays: ``face (N,) int64`` (-1 for a miss), ``bary (N, 3) float64``
    (weights of the face's corners 0, 1, 2), ``distance (N,) float64`` (inf for a miss)."""

    face: np.ndarray
    bary: np.ndarray
    distance: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.face >= 0


class RayCaster:
    """Embree's first-hit queries over a triangle mesh ``positions (V, 3)``, ``faces (F, 3)``.

    Built on :class:`bakekit.raycast.RayScene`: geometry is shifted to its bounding-box centre before it goes
    to Embree in float32, which keeps precision for meshes far from the origin; hits are refined in float64
    (Moller-Trumbore, :func:`bakekit.raycast.refine_hits`), so the barycentric coordinates are those of the
    exact ray-triangle intersection.
    """

    def __init__(self, positions: np.ndarray, faces: np.ndarray):
        from .raycast import RayScene

        self.rays = RayScene(positions, faces)
        self.positions, self.faces, self.centre = self.rays.positions, self.rays.faces, self.rays.centre

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """First hit of every ray ``origins (N, 3)`` (or one ``(3,)``) along ``directions (N, 3)``."""
        r = self.rays.cast(origins, directions, refine=True)
        return Hits(r.triangle, r.bary, np.where(r.hit, r.t, np.inf))


# ---------------------------------------------------------------------------------------------------
# Textures as GL samples them
# ---------------------------------------------------------------------------------------------------


def is_unorm8(image: np.ndarray) -> bool:
    """Whether every value of ``image`` is ``k / 255`` (an 8-bit texture as read from a PNG)."""
    img = np.asarray(image, dtype=np.float32)
    scaled = img * np.float32(255.0)
    return bool(np.all(np.abs(scaled - np.round(scaled)) < 1e-3))


def sample_texture(image: np.ndarray, uv: np.ndarray, filter: str = "linear", unorm8: bool | None = None) -> np.ndarray:
    """Sample ``image (H, W, C)`` (row 0 the file's top row) at ``uv (N, 2)`` as GL does, ``(N, C) float32``.

    The file is uploaded bottom row first (CONVENTIONS.md §1), wrap ``GL_REPEAT``, no mipmaps.
    ``nearest``: texel ``(floor(u W), floor(v H))``; ``linear``: weights from ``u W - 0.5``, ``v H - 0.5``.

    ``unorm8`` (default: detected, see :func:`is_unorm8`): filter an 8-bit texture the way GPUs and Mesa's
    llvmpipe do, with weights rounded to 8 bits (``w = round(256 f)``) and each lerp done in integers,
    ``v0 + (((v1 - v0) w + 128) >> 8)``, so the result is again ``k / 255``. Measured against llvmpipe this is
    bit-exact; plain float bilinear differs by 1/255 on about half the pixels. Non-finite UVs sample
    texel (0, 0) of the upload.
    """
    if filter not in FILTERS:
        raise OptionError(f"unknown filter {filter!r}; valid: {', '.join(FILTERS)}", "filter")
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = img[:, :, None]
    h, w = img.shape[:2]
    uploaded = img[::-1]  # row k of `uploaded` is t-row k: the file's bottom row is t = 0
    uv = np.nan_to_num(np.asarray(uv, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    x = uv[:, 0] * w
    y = uv[:, 1] * h
    if filter == "nearest":
        return sample_image(uploaded, x, y, "nearest", "wrap")
    if unorm8 is None:
        unorm8 = is_unorm8(img)
    if not unorm8:
        return sample_image(uploaded, x, y, "bilinear", "wrap")
    i0, i1, j0, j1, fx, fy = bilinear_taps(x, y, w, h, "wrap", "wrap")
    q = np.round(uploaded * 255.0).astype(np.int32)
    a = np.round(fx * 256.0).astype(np.int32)[:, None]
    b = np.round(fy * 256.0).astype(np.int32)[:, None]

    def lerp(v0, v1, weight):
        return v0 + (((v1 - v0) * weight + 128) >> 8)

    top = lerp(q[j0, i0], q[j0, i1], a)
    bottom = lerp(q[j1, i0], q[j1, i1], a)
    return (lerp(top, bottom, b).astype(np.float32) / np.float32(255.0))


# ---------------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------------


@dataclass
class Render:
    """A rendered picture: ``image (H, W, 3) float32`` in [0, 1] (row 0 top), ``coverage (H, W) bool``
    (pixels a surface covers), ``stats`` (counts of the singular places met)."""

    image: np.ndarray
    coverage: np.ndarray
    stats: dict


def _get(mesh, name):
    if isinstance(mesh, dict):
        return mesh.get(name)
    return getattr(mesh, name, None)


def render(
    mesh,
    camera: Camera,
    *,
    shading: str = "dot3",
    normal_map: np.ndarray | None = None,
    color_map: np.ndarray | None = None,
    light=None,
    directional: bool = False,
    light_vectors: str = "vertex",
    texenv: str = "modulate",
    program: str = "fixed",
    ambient=(0.0, 0.0, 0.0),
    filter: str = "linear",
    background=(0.0, 0.0, 0.0),
    envmap=None,
    envmap_space: str = "world",
    envmap_filter: str = "bilinear",
    reflect: str = "pixel",
    light_texture: np.ndarray | None = None,
    raycaster: RayCaster | None = None,
) -> Render:
    """Render ``mesh`` (a dict or object with ``positions (V,3)``, ``faces (F,3)`` and optionally ``normals``,
    ``uvs (V,2)`` v-up, ``tangents (V,4)``, ``colors (V,3|4)``) as the GL consumer shows it.

    ``dot3``: the normal-map texel (or the flat normal (0.5, 0.5, 1) without one) and the light colour go
    through the seed's stages (``program="fixed"``: clamped DOT3 then ``texenv``, then ``+ ambient``) or its
    Cg program (``program="cg"``). The light colour is, per vertex, ``0.5 L_ts + 0.5`` computed from
    ``light`` or, without ``light``, the mesh's vertex colours (a baked file), interpolated linearly and not
    renormalised, as fixed-function GL does; ``light_vectors="pixel"`` computes the exact unit L_ts at each
    pixel instead, and ``light_texture`` (``(H, W, 3)``, as ``bakekit lightvec --texture`` bakes it) samples
    per-texel vectors at the UVs with the same filter as the other textures. ``color_map`` defaults to white.

    ``envmap``: six cube faces ``(6, N, N, C)`` for ``shading="envmap"``; the reflected direction is taken in
    world space, or in eye space as ``GL_REFLECTION_MAP`` does with an identity texture matrix
    (``envmap_space="eye"``). ``reflect="pixel"`` reflects the view ray about the interpolated, renormalised
    normal at each pixel (a GLSL consumer); ``"vertex"`` computes r at the vertices and interpolates it
    unnormalised, as the seed's fixed-function texgen does (the zero vector, possible only in a pathological
    triangle, looks up +X).
    """
    if shading not in SHADINGS:
        raise OptionError(f"unknown shading {shading!r}; valid: {', '.join(SHADINGS)}", "shading")
    if light_vectors not in LIGHT_VECTOR_MODES:
        raise OptionError(f"unknown light-vector mode {light_vectors!r}; valid: {', '.join(LIGHT_VECTOR_MODES)}",
                          "light_vectors")
    if program not in lightvec.PROGRAMS:
        raise OptionError(f"unknown program {program!r}; valid: {', '.join(lightvec.PROGRAMS)}", "program")
    if texenv not in lightvec.TEXENV_MODES:
        raise OptionError(f"unknown texture environment {texenv!r}; valid: {', '.join(lightvec.TEXENV_MODES)}",
                          "texenv")
    if envmap_space not in ENVMAP_SPACES:
        raise OptionError(f"unknown environment space {envmap_space!r}; valid: {', '.join(ENVMAP_SPACES)}",
                          "envmap_space")
    if filter not in FILTERS:
        raise OptionError(f"unknown filter {filter!r}; valid: {', '.join(FILTERS)}", "filter")
    if reflect not in REFLECT_MODES:
        raise OptionError(f"unknown reflection mode {reflect!r}; valid: {', '.join(REFLECT_MODES)}", "reflect")

    positions = np.asarray(_get(mesh, "positions"), dtype=np.float64)
    faces = np.asarray(_get(mesh, "faces"), dtype=np.int64)
    normals = _get(mesh, "normals")
    uvs = _get(mesh, "uvs")
    tangents = _get(mesh, "tangents")
    colors = _get(mesh, "colors")
    if normals is None:
        from .geometry import smooth_normals

        normals = smooth_normals(positions, faces, fallback=None)  # welded across UV seams
    normals = np.asarray(normals, dtype=np.float64)
    stats: dict = {}

    needs_uv = shading == "dot3" and (normal_map is not None or color_map is not None or light_texture is not None)
    if needs_uv and uvs is None:
        raise MeshError("mesh has no UVs, so `normal_map`, `color` and `light_texture` cannot be applied")

    caster = raycaster or RayCaster(positions, faces)
    eye, directions = camera.rays()
    hits = caster.first_hits(eye, directions)
    hit = np.nonzero(hits.hit)[0]
    face, bary = hits.face[hit], hits.bary[hit]
    stats["covered_pixels"] = int(len(hit))

    out = np.empty((camera.height * camera.width, 3), dtype=np.float32)
    out[:] = np.asarray(background, dtype=np.float32)
    if len(hit):
        if shading == "dot3":
            out[hit] = _shade_dot3(
                positions, faces, normals, uvs, tangents, colors, face, bary, stats,
                normal_map=normal_map, color_map=color_map, light=light, directional=directional,
                light_vectors=light_vectors, texenv_mode=texenv, program=program, ambient=ambient, filter=filter,
                light_texture=light_texture,
            )
        elif shading == "normals":
            n = normalise_vectors(interpolate(normals, faces, face, bary))
            out[hit] = (0.5 * n + 0.5).astype(np.float32)
        else:
            if envmap is None:
                raise OptionError("shading envmap needs a cube map", "envmap")
            from .conventions import reflect as reflect_about

            if reflect == "pixel":
                n = normalise_vectors(interpolate(normals, faces, face, bary), fallback=(0.0, 0.0, 1.0))
                r = reflect_about(directions[hit], n)  # directions: unit, from the eye towards the point
            else:
                u_vertex = normalise_vectors(positions - np.asarray(camera.eye, dtype=np.float64), fallback=(0.0, 0.0, -1.0))
                n_vertex = normalise_vectors(normals, fallback=(0.0, 0.0, 1.0))
                r = interpolate(reflect_about(u_vertex, n_vertex), faces, face, bary)
            if envmap_space == "eye":
                right, up, back = camera.basis()
                r = r @ np.stack([right, up, back]).T
            out[hit] = _sample_envmap(envmap, r, envmap_filter)[:, :3]
    image = out.reshape(camera.height, camera.width, 3)
    coverage = hits.hit.reshape(camera.height, camera.width)
    return Render(image, coverage, stats)


def _sample_envmap(envmap, directions, envmap_filter):
    values = np.asarray(sample_cube(envmap, directions, filter=envmap_filter), dtype=np.float32)
    if values.ndim == 1:
        values = values[:, None]
    if values.shape[1] < 3:
        values = np.repeat(values[:, :1], 3, axis=1)
    return np.clip(values, 0.0, 1.0)


def _shade_dot3(positions, faces, normals, uvs, tangents, colors, face, bary, stats, *, normal_map, color_map,
                light, directional, light_vectors, texenv_mode, program, ambient, filter, light_texture=None):
    k = len(face)
    uv = interpolate(np.asarray(uvs, dtype=np.float64), faces, face, bary) if uvs is not None else None
    if normal_map is not None:
        n_texel = sample_texture(normal_map, uv, filter)[:, :3]
    else:
        n_texel = np.broadcast_to(np.array([0.5, 0.5, 1.0], dtype=np.float32), (k, 3))
    if color_map is not None:
        colour = sample_texture(color_map, uv, filter)
        if colour.shape[1] == 1:
            colour = np.repeat(colour, 3, axis=1)
        colour = colour[:, :3]
    else:
        colour = np.ones((k, 3), dtype=np.float32)

    if light_texture is not None:
        light_colour = sample_texture(light_texture, uv, filter)[:, :3]
        lstats = {}
    elif light_vectors == "pixel":
        if light is None:
            raise OptionError("per-pixel light vectors need `light`", "light_vectors")
        p = interpolate(positions, faces, face, bary)
        n = interpolate(normals, faces, face, bary)
        t = interpolate(np.asarray(tangents, dtype=np.float64), faces, face, bary) if tangents is not None else None
        if t is not None:
            # w is per vertex; interpolation between mirrored corners is meaningless, so take its sign
            t[:, 3] = np.where(t[:, 3] < 0, -1.0, 1.0)
        L_ts, lstats = lightvec.tangent_light_vectors(p, n, t, light, directional)
        light_colour = lightvec.encode_light_vectors(L_ts)
    else:
        if light is not None:
            L_ts, lstats = lightvec.tangent_light_vectors(positions, normals, tangents, light, directional, faces)
            vertex_colour = lightvec.encode_light_vectors(L_ts)
        elif colors is not None:
            vertex_colour = np.asarray(colors, dtype=np.float32)[:, :3]
            lstats = {}
        else:
            raise OptionError("give `light`, or a mesh whose vertex colours carry baked light vectors", "light")
        light_colour = interpolate(vertex_colour.astype(np.float64), faces, face, bary).astype(np.float32)
    stats.update({f"light_{key}": value for key, value in lstats.items() if key != "vertices"})

    if program == "cg":
        return lightvec.cg_program(n_texel, light_colour, colour, ambient)
    return lightvec.fixed_function_dot3(n_texel, light_colour, colour, texenv_mode, ambient)


# ---------------------------------------------------------------------------------------------------
# The file-to-file preview
# ---------------------------------------------------------------------------------------------------


def framing_camera(positions: np.ndarray, fov: float, width: int, height: int, eye=None, target=None, up=None) -> Camera:
    """A camera that shows the whole mesh: ``target`` its bounding-box centre, ``eye`` up, right and in front
    (+z) of it at a distance where the bounding sphere fits the field of view. Given values are kept."""
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-9)
    if target is None:
        target = tuple(centre)
    if eye is None:
        half = np.radians(fov) / 2.0 * min(1.0, width / height)
        direction = np.array([0.35, 0.45, 1.0]) / np.linalg.norm([0.35, 0.45, 1.0])
        eye = tuple(np.asarray(target) + direction * 0.8 * radius / np.sin(half))
    return Camera(eye=tuple(map(float, eye)), target=tuple(map(float, target)),
                  up=tuple(map(float, up or (0.0, 1.0, 0.0))), fov=float(fov), width=int(width), height=int(height))


