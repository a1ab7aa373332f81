"""Prefiltered image-based lighting: the GGX specular chain and the irradiance cube (CONVENTIONS.md §4, §8).

Every output texel is a normalised zonal convolution of the environment L about its direction R:

    P(R) = integral L(l) w(R.l) dl / integral w(R.l) dl

with ``w(t) = D(h) t+`` for the split-sum specular (GGX, alpha = r^2, N = V = R, so (n.h)^2 = (1 + t)/2)
and ``w(t) = t+`` for the irradiance E(n)/pi. Normalising by the same quadrature of the weights keeps a
constant environment exactly constant and cancels the first-order error of the weights' discretisation.

**Deterministic quadrature, no random samples.** The integrals are sums over cube texels weighted by their
exact solid angles (the ``atan2`` area element at the corners), never Monte Carlo: a sun 500 times the sky
adds no noise, and no value is clamped (energy is kept). Two methods:

* ``reference``: the brute-force sum over every texel of the *source* (the panorama's or the faces' own
  texels, with their exact solid angles), float64. Slow; for validation.
* ``auto``: a multi-resolution sum over an area-averaged pyramid of the level-0 cube. Each pyramid texel
  holds the exact sums of (solid angle x radiance) and solid angle of the finest texels it covers, so any
  partition of the sphere into pyramid texels integrates the same energy. For a tile of output texels the
  partition is refined from the coarsest level down: a texel of angular size h at distance d from the tile
  is kept when h <= kappa * s(d), with s(d) the kernel's length scale there (GGX: alpha near the centre,
  about d/4 in its d^-4 tail; at most 0.25 rad, for the cosine's kink at the horizon), stretched by
  (w(0)/w(d))^(1/4) where the weight w has fallen off, else replaced by its four children; the finest level is
  always kept. Near the lobe this is the direct convolution over fine texels; far away the (smooth, small)
  tail is summed over coarse texels; nothing is truncated. Each texel's radiance sits at its radiance
  centroid (its weights at its solid-angle centroid), so the sum is exact to first order even where the
  light inside a texel is concentrated (a sun in one corner); what remains is the kernel's curvature across
  a texel, of order kappa^2 / 24 relative. The bench measures the result against ``reference``: 0.1-0.4 %
  relative RMSE of luminance on a 500x sun environment with kappa = 1.

Seams: each face texel is computed from the exact direction of its own centre, so P is one continuous
function of direction sampled on six grids; with ``GL_TEXTURE_CUBE_MAP_SEAMLESS`` the faces join without a
step. For consumers without seamless filtering, ``edge_fixup="warp"`` places the texel centres of every face
on an edge-inclusive grid (sc = 2i/(N-1) - 1, cmgen's and CubeMapGen's "warp" fixup): the edge texels of
adjacent faces then sit on the shared edge itself and hold identical values, so GL_CLAMP_TO_EDGE lookups are
continuous across faces (at the cost of a 1/(N-1) stretch of each face).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .conventions import cube_face_direction

ROUGHNESS_MAPS = ("gltf", "filament")
METHODS = ("auto", "reference")
EDGE_FIXUPS = ("none", "warp")
KAPPA = 1.0  # kept texel size / kernel length scale (auto): measured 0.1-0.3 % from brute force
MIN_SIZE_FAR = 4  # the coarsest pyramid level the far field uses (texels of 2/4 rad)
MAX_LENGTH_SCALE = 0.25  # radians: what the cosine's horizon kink allows (irradiance within 0.5 %)
FALLOFF_EXPONENT = 0.25  # kept texel size grows as (w(0)/w(d))^this where the kernel has fallen off


# Texels per matrix product. Small products keep the weights block in cache and stay below OpenBLAS's
# threading threshold (m n k <= 262144): its own threads, on top of bakekit's pool on a busy machine, made
# the same sums ten times slower (measured here).
_CHUNK = 1024


# ---------------------------------------------------------------------------------------------------
# Levels and roughness
# ---------------------------------------------------------------------------------------------------


def chain_sizes(size: int, min_size: int) -> list[int]:
    """Face sizes of the specular chain: ``size``, halved (floor) while the next stays >= ``min_size``."""
    if size < 1 or min_size < 1:
        raise ValueError(f"size and min_size must be at least 1, not {size} and {min_size}")
    if min_size > size:
        raise ValueError(f"min_size {min_size} is larger than size {size}")
    sizes = [int(size)]
    while sizes[-1] // 2 >= min_size:
        sizes.append(sizes[-1] // 2)
    return sizes


def level_roughness(levels: int, mapping: str = "gltf") -> np.ndarray:
    """Perceptual roughness ``(levels,) float64`` of each level (§8).

    ``gltf``: r = k / (levels - 1). ``filament`` (cmgen): lod = r (2 - r) = k / (levels - 1), so
    r = 1 - sqrt(1 - lod). A single level has r = 0.
    """
    if mapping not in ROUGHNESS_MAPS:
        raise ValueError(f"mapping: unknown roughness map {mapping!r}; valid: {', '.join(ROUGHNESS_MAPS)}")
    if levels < 1:
        raise ValueError(f"levels: must be at least 1, not {levels}")
    lod = np.arange(levels) / max(1, levels - 1)
    if mapping == "gltf":
        return lod
    return 1.0 - np.sqrt(np.maximum(0.0, 1.0 - lod))


# ---------------------------------------------------------------------------------------------------
# Cube texels: directions and exact solid angles
# ---------------------------------------------------------------------------------------------------


def _face_coords(size: int, edge_fixup: str = "none") -> np.ndarray:
    """sc (= tc) of the texel centres of a face: (i + 0.5)/N * 2 - 1, or 2i/(N - 1) - 1 with ``warp``."""
    if edge_fixup not in EDGE_FIXUPS:
        raise ValueError(f"edge_fixup: unknown {edge_fixup!r}; valid: {', '.join(EDGE_FIXUPS)}")
    if edge_fixup == "warp" and size > 1:
        return np.arange(size, dtype=np.float64) * (2.0 / (size - 1)) - 1.0
    return (np.arange(size, dtype=np.float64) + 0.5) / size * 2.0 - 1.0


def cube_directions(size: int, edge_fixup: str = "none") -> np.ndarray:
    """Unit directions ``(6, N, N, 3) float64`` of the texel centres of all six faces (Table 8.19, §4).

    ``[f, j, i]`` is face f, row j (t), column i (s); ``edge_fixup="warp"``: the edge-inclusive grid.
    """
    st = _face_coords(size, edge_fixup)
    d = np.stack([cube_face_direction(f, st[None, :], st[:, None]) for f in range(6)])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def cube_solid_angles(size: int) -> np.ndarray:
    """Exact solid angle ``(N, N) float64`` of each texel of an N x N face (the same on all six faces).

    The area element's integral over [x0, x1] x [y0, y1] of the face plane at distance 1 is
    F(x1, y1) - F(x0, y1) - F(x1, y0) + F(x0, y0) with F(x, y) = atan2(x y, sqrt(x^2 + y^2 + 1)) (§8);
    the 6 N^2 texels sum to 4 pi.
    """
    edges = np.linspace(-1.0, 1.0, size + 1)
    x, y = edges[None, :], edges[:, None]
    F = np.arctan2(x * y, np.sqrt(x * x + y * y + 1.0))
    return F[1:, 1:] - F[1:, :-1] - F[:-1, 1:] + F[:-1, :-1]


def latlong_solid_angles(height: int, width: int) -> np.ndarray:
    """Solid angle ``(H,) float64`` of one texel of each row of a lat-long panorama (§8).

    Row r spans latitudes pi (0.5 - r/H) to pi (0.5 - (r + 1)/H): (sin(top) - sin(bottom)) * 2 pi / W.
    """
    top = np.pi * (0.5 - np.arange(height) / height)
    bottom = np.pi * (0.5 - (np.arange(height) + 1) / height)
    return (np.sin(top) - np.sin(bottom)) * (2.0 * np.pi / width)


# ---------------------------------------------------------------------------------------------------
# Kernels: w(t) of the cosine t = R.l, and their length scales for the multi-resolution sum
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Kernel:
    """A zonal kernel ``w(t) = max(t, 0) / (a + b t)^2`` (``a=1, b=0``: the clamped cosine)."""

    a: float
    b: float
    alpha: float  # the GGX alpha; 1 for the cosine (its length scale is 1 rad)

    def weights(self, t: np.ndarray) -> np.ndarray:
        """w(t), in place over ``t`` (float32 blocks of cosines)."""
        q = t * np.float32(self.b)
        q += np.float32(self.a)
        np.square(q, out=q)
        np.maximum(t, 0.0, out=t)
        t /= q
        return t

    def weights64(self, t: np.ndarray) -> np.ndarray:
        return np.maximum(t, 0.0) / (self.a + self.b * t) ** 2

    def length_scale(self, d: np.ndarray) -> np.ndarray:
        """A lower bound of w / |dw/dtheta| at angle ``d`` (radians) from the lobe's axis."""
        if self.b == 0.0:
            return np.full_like(d, MAX_LENGTH_SCALE)
        return np.minimum(np.maximum(self.alpha, d * 0.25), MAX_LENGTH_SCALE)


def ggx_kernel(alpha: float) -> Kernel:
    """``D(h) (R.l)+`` up to a constant, with (n.h)^2 = (1 + t)/2: D is proportional to 1 / (alpha^2 +
    (1 - alpha^2)(1 - t)/2)^2; scaled by alpha^4 so that w(1) = 1 (no overflow at small alpha)."""
    if not alpha > 0.0:
        raise ValueError(f"alpha: must be positive for a GGX lobe, not {alpha}")
    a2 = alpha * alpha
    k = (1.0 - a2) / (2.0 * a2)
    return Kernel(a=1.0 + k, b=-k, alpha=float(alpha))


COSINE = Kernel(a=1.0, b=0.0, alpha=1.0)


# ---------------------------------------------------------------------------------------------------
# The pyramid of exact sums
# ---------------------------------------------------------------------------------------------------


@dataclass
class _PyramidLevel:
    size: int
    directions: np.ndarray  # (6 M^2, 3) float32: solid-angle centroid of each texel (the weights' quadrature)
    centroids: np.ndarray  # (6 M^2, 3) float32: radiance (luminance) centroid (the radiance's quadrature)
    sums: np.ndarray  # (6 M^2, C + 1) float32: [solid angle x radiance, solid angle]
    children: np.ndarray | None = None  # (6 M^2, 4) int64: flat indices of the four texels at size 2M

    @property
    def texel_angle(self) -> float:
        return 2.0 / self.size  # the largest texel's angular size (at the face centre)


def _children_table(size: int) -> np.ndarray:
    """Flat indices at size 2M of the four children of every texel at size M (face-major, row, column)."""
    index = np.arange(6 * size * size, dtype=np.int64)
    f, rest = np.divmod(index, size * size)
    j, i = np.divmod(rest, size)
    m2 = 2 * size
    base = f * (m2 * m2) + (2 * j) * m2 + 2 * i
    return base[:, None] + np.array([0, 1, m2, m2 + 1], dtype=np.int64)[None, :]


def build_pyramid(faces: np.ndarray) -> list[_PyramidLevel]:
    """Levels finest first: ``faces`` ``(6, N, N, C)``, then 2 x 2 sums while the size stays even.

    Each texel carries exact sums (solid angle x radiance, solid angle) and two directions: where its solid
    angle is (for the weights' sum) and where its radiance is (the luminance-weighted first moment). Placing
    a coarse texel's radiance at its radiance centroid makes the quadrature exact to first order even when
    the light inside the texel is concentrated (a sun in one corner): only the kernel's curvature across
    the texel remains.
    """
    f = np.asarray(faces, dtype=np.float64)
    n, c = f.shape[1], f.shape[-1]
    omega = cube_solid_angles(n)[None, :, :, None]
    sums = np.concatenate([f * omega, np.broadcast_to(omega, (6, n, n, 1))], axis=-1)  # (6, n, n, c+1)
    d = cube_directions(n)
    geometric = d * omega  # first moments of solid angle and of luminance
    radiant = d * (np.maximum(luminance(f), 0.0)[..., None] * omega)
    levels = []
    while True:
        m = sums.shape[1]

        def unit(v, fallback):
            length = np.linalg.norm(v, axis=-1, keepdims=True)
            return np.where(length > 1e-30, v / np.maximum(length, 1e-300), fallback)

        dirs = unit(geometric, cube_directions(m))
        levels.append(_PyramidLevel(m, dirs.reshape(-1, 3).astype(np.float32),
                                    unit(radiant, dirs).reshape(-1, 3).astype(np.float32),
                                    np.ascontiguousarray(sums.reshape(-1, c + 1), dtype=np.float32),
                                    None if m == n else _children_table(m)))
        if m % 2 or m == 1:
            break
        sums = sums.reshape(6, m // 2, 2, m // 2, 2, c + 1).sum(axis=(2, 4))
        geometric = geometric.reshape(6, m // 2, 2, m // 2, 2, 3).sum(axis=(2, 4))
        radiant = radiant.reshape(6, m // 2, 2, m // 2, 2, 3).sum(axis=(2, 4))
    return levels


def acceptance_distances(pyramid: list[_PyramidLevel], kernel: Kernel, kappa: float = KAPPA) -> np.ndarray:
    """Per pyramid level, the distance (radians) from the lobe's axis beyond which its texels are kept.

    A texel of size h at distance d is kept when ``h <= kappa * s(d) * (w(0)/w(d))^(1/4)``: the kernel's
    length scale s, stretched where the weight w has fallen off (a texel's error is of order w h / s, so a
    small w allows a larger h). The condition only gets easier with d, so it is one threshold per level;
    the finest level is kept everywhere (0).
    """
    d = np.linspace(0.0, np.pi, 4097)
    w = kernel.weights64(np.cos(d))
    with np.errstate(divide="ignore"):
        stretch = np.where(w > 0, np.minimum(w, 1.0) ** -FALLOFF_EXPONENT, np.inf)
    allowed = kappa * kernel.length_scale(d) * stretch
    out = np.zeros(len(pyramid))
    for k, lev in enumerate(pyramid):
        if k == 0:
            continue
        bad = np.nonzero(lev.texel_angle > allowed)[0]
        out[k] = 0.0 if bad.size == 0 else (d[bad[-1]] + (d[1] - d[0]) if bad[-1] + 1 < d.size else np.inf)
    return out


def _select(pyramid: list[_PyramidLevel], centre: np.ndarray, radius: float,
            accept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The partition of the sphere used for one tile of outputs: ``(directions, centroids (n, 3), sums (n, C + 1))``.

    From the coarsest level down, a texel is kept when every output of the tile (within ``radius`` of
    ``centre``) is at least ``accept[level]`` from every point of it, else it gives way to its children.
    """
    coarsest = len(pyramid) - 1
    while coarsest > 0 and pyramid[coarsest].size < MIN_SIZE_FAR:
        coarsest -= 1
    level = coarsest
    index = np.arange(6 * pyramid[level].size ** 2, dtype=np.int64)
    centre32 = centre.astype(np.float32)
    dirs, cents, sums = [], [], []
    while True:
        lev = pyramid[level]
        dl = lev.directions[index]
        if level == 0 or accept[level] == 0.0:  # the finest level, or texels fine enough even at the axis
            keep = None
        else:
            limit = accept[level] + radius + 0.75 * lev.texel_angle
            keep = (dl @ centre32) <= (math.cos(limit) if limit < math.pi else -2.0)
        if keep is None or keep.all():
            dirs.append(dl)
            cents.append(lev.centroids[index])
            sums.append(lev.sums[index])
            break
        dirs.append(dl[keep])
        cents.append(lev.centroids[index[keep]])
        sums.append(lev.sums[index[keep]])
        index = lev.children[index[~keep]].reshape(-1)
        level -= 1
    return np.concatenate(dirs), np.concatenate(cents), np.concatenate(sums)


def average_shared_edges(faces: np.ndarray) -> np.ndarray:
    """With the warp grid, the edge texels of adjacent faces (three at a corner) are the same direction: give
    each group their mean, in place, so they are equal bit for bit (each was computed with its own tile's
    partition, which differ by the quadrature error only). Returns ``faces``."""
    n = faces.shape[1]
    if n < 2:
        return faces
    edge = np.zeros((n, n), dtype=bool)
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = True
    d = cube_directions(n, "warp")[:, edge].reshape(-1, 3)
    key = np.round(d * (4 * n)).astype(np.int64)  # edge directions are distinct at this resolution
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = group.reshape(-1)
    values = faces[:, edge].reshape(d.shape[0], -1).astype(np.float64)
    total = np.zeros((group.max() + 1, values.shape[1]))
    np.add.at(total, group, values)
    count = np.bincount(group).astype(np.float64)[:, None]
    faces[:, edge] = (total / count)[group].reshape(6, -1, values.shape[1]).astype(faces.dtype)
    return faces


def _tiles(size: int, tile: int):
    for f in range(6):
        for j0 in range(0, size, tile):
            for i0 in range(0, size, tile):
                yield f, slice(j0, min(size, j0 + tile)), slice(i0, min(size, i0 + tile))


def convolve_cube(pyramid: list[_PyramidLevel], size: int, kernel: Kernel, edge_fixup: str = "none",
                  kappa: float = KAPPA, tile: int = 8, threads: int | None = None) -> np.ndarray:
    """The normalised convolution ``(6, size, size, C) float32`` of the pyramid's environment (``auto``)."""
    from .parallel import map_blocks

    out_dirs = cube_directions(size, edge_fixup)
    c = pyramid[0].sums.shape[1] - 1
    out = np.empty((6, size, size, c), dtype=np.float32)
    accept = acceptance_distances(pyramid, kernel, kappa)

    def one(job):
        f, rows, cols = job
        r = out_dirs[f, rows, cols].reshape(-1, 3)
        centre = r.sum(axis=0)
        centre /= np.linalg.norm(centre)
        radius = float(np.arccos(np.clip(r @ centre, -1.0, 1.0)).max())
        dirs, cents, sums = _select(pyramid, centre, radius, accept)
        r32 = r.astype(np.float32)
        acc = np.zeros((r.shape[0], c + 1), dtype=np.float32)
        for s0 in range(0, dirs.shape[0], _CHUNK):
            sl = slice(s0, s0 + _CHUNK)
            t = r32 @ dirs[sl].T
            acc[:, c] += kernel.weights(t) @ sums[sl, c]
            t = r32 @ cents[sl].T
            acc[:, :c] += kernel.weights(t) @ sums[sl, :c]
        block = acc[:, :c] / acc[:, c:]
        out[f, rows, cols] = block.reshape(out[f, rows, cols].shape)

    map_blocks(lambda *job: one(job), list(_tiles(size, tile)), threads=threads)
    return average_shared_edges(out) if edge_fixup == "warp" else out


def convolve_reference(directions: np.ndarray, solid_angles: np.ndarray, radiance: np.ndarray, size: int,
                       kernel: Kernel, edge_fixup: str = "none", threads: int | None = None) -> np.ndarray:
    """The brute-force sum over every given texel, float64: ``(6, size, size, C) float32``.

    ``directions`` ``(n, 3)`` unit, ``solid_angles`` ``(n,)``, ``radiance`` ``(n, C)``: the source's own
    texels (see :func:`source_texels`).
    """
    from .parallel import map_blocks

    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    sums = np.concatenate([np.asarray(radiance, dtype=np.float64).reshape(d.shape[0], -1)
                           * np.asarray(solid_angles, dtype=np.float64).reshape(-1, 1),
                           np.asarray(solid_angles, dtype=np.float64).reshape(-1, 1)], axis=1)
    c = sums.shape[1] - 1
    out_dirs = cube_directions(size, edge_fixup).reshape(-1, 3)
    out = np.empty((out_dirs.shape[0], c), dtype=np.float64)
    rows = 64

    def one(start):
        r = out_dirs[start:start + rows]
        acc = np.zeros((r.shape[0], c + 1))
        for s0 in range(0, d.shape[0], _CHUNK):
            acc += kernel.weights64(r @ d[s0:s0 + _CHUNK].T) @ sums[s0:s0 + _CHUNK]
        out[start:start + rows] = acc[:, :c] / acc[:, c:]

    map_blocks(lambda start: one(start), [(start,) for start in range(0, out_dirs.shape[0], rows)], threads=threads)
    faces = out.reshape(6, size, size, c).astype(np.float32)
    return average_shared_edges(faces) if edge_fixup == "warp" else faces


def source_texels(env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every texel of a :class:`bakekit.cubemap.Environment`: world directions ``(n, 3) float64`` (its yaw
    applied), exact solid angles ``(n,) float64`` and radiance ``(n, C) float32``."""
    from . import conventions as conv
    from .cubemap import yaw_matrix

    px = env.pixels
    if env.kind == "latlong":
        h, w = px.shape[:2]
        xf = (np.arange(w) + 0.5) / w
        yf = (np.arange(h) + 0.5) / h
        d = conv.latlong_to_direction(xf[None, :], yf[:, None], env.convention).reshape(-1, 3)
        omega = np.repeat(latlong_solid_angles(h, w), w)
    else:
        n = px.shape[1]
        d = cube_directions(n).reshape(-1, 3)
        omega = np.tile(cube_solid_angles(n).reshape(-1), 6)
    if env.yaw_deg:
        d = d @ yaw_matrix(env.yaw_deg).T  # the lookup is src(Y^T d): a source texel s sits at d = Y s
    return d, omega, px.reshape(-1, px.shape[-1])


# ---------------------------------------------------------------------------------------------------
# The whole prefiltered set
# ---------------------------------------------------------------------------------------------------


@dataclass
class SpecularLevel:
    size: int
    roughness: float
    alpha: float
    faces: np.ndarray  # (6, N, N, C) float32
    method: str  # how it was computed: "environment", "multiresolution" or "reference"


def prefilter_specular(level0: np.ndarray, sizes: list[int], roughness: np.ndarray, *, method: str = "auto",
                       source=None, edge_fixup: str = "none", pyramid=None, kappa: float = KAPPA,
                       threads: int | None = None, progress=None) -> list[SpecularLevel]:
    """The GGX chain: level k of ``sizes[k]`` at perceptual ``roughness[k]`` (alpha = r^2).

    ``level0``: the environment as faces ``(6, N0, N0, C)`` (level 0 itself, and the pyramid ``auto`` sums
    over). ``method="reference"`` needs ``source`` (``(directions, solid_angles, radiance)`` of
    :func:`source_texels`). A level with r = 0 is the environment (``level0`` when its size matches).
    """
    if method not in METHODS:
        raise ValueError(f"method: unknown {method!r}; valid: {', '.join(METHODS)}")
    if len(sizes) != len(roughness):
        raise ValueError(f"sizes and roughness differ in length: {len(sizes)} and {len(roughness)}")
    if method == "reference" and source is None:
        raise ValueError("source: the reference method sums over the source's texels; pass source_texels(env)")
    if method == "auto" and pyramid is None:
        pyramid = build_pyramid(level0)
    levels = []
    for k, (n, r) in enumerate(zip(sizes, roughness)):
        alpha = float(r) ** 2
        if alpha < 1e-6:
            if n == level0.shape[1] and edge_fixup == "none":
                faces, how = np.asarray(level0, dtype=np.float32), "environment"
            else:
                raise ValueError("a roughness-0 level must be level 0 (the environment itself)")
        elif method == "reference":
            faces, how = convolve_reference(*source, n, ggx_kernel(alpha), edge_fixup, threads), "reference"
        else:
            faces, how = convolve_cube(pyramid, n, ggx_kernel(alpha), edge_fixup, kappa, threads=threads), \
                "multiresolution"
        levels.append(SpecularLevel(n, float(r), alpha, faces, how))
        if progress is not None:
            progress((k + 1) / len(sizes))
    return levels


def irradiance_cube(level0: np.ndarray, size: int, *, method: str = "auto", source=None, edge_fixup: str = "none",
                    pyramid=None, kappa: float = KAPPA, threads: int | None = None) -> np.ndarray:
    """E(n)/pi ``(6, size, size, C) float32``: what a white Lambert surface reflects (a constant L gives L)."""
    if method not in METHODS:
        raise ValueError(f"method: unknown {method!r}; valid: {', '.join(METHODS)}")
    if method == "reference":
        if source is None:
            raise ValueError("source: the reference method sums over the source's texels")
        return convolve_reference(*source, size, COSINE, edge_fixup, threads)
    if pyramid is None:
        pyramid = build_pyramid(level0)
    return convolve_cube(pyramid, size, COSINE, edge_fixup, kappa, threads=threads)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of ``(..., C)`` (C >= 3); a 1- or 2-channel image's first channel."""
    rgb = np.asarray(rgb, dtype=np.float64)
    if rgb.shape[-1] < 3:
        return rgb[..., 0]
    return 0.2126 * rgb[..., 0] + 0.7152 * rgb[..., 1] + 0.0722 * rgb[..., 2]


def relative_rmse(values: np.ndarray, reference: np.ndarray) -> float:
    """sqrt(mean((Y - Y_ref)^2)) / sqrt(mean(Y_ref^2)) of the luminances Y: the bench's and tests' measure."""
    y, yr = luminance(values), luminance(reference)
    return float(math.sqrt(np.mean((y - yr) ** 2)) / max(1e-300, math.sqrt(np.mean(yr ** 2))))
