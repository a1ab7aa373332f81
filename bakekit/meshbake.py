"""High-poly to low-poly normal bake: LOW's UVs rasterised, rays cast onto HIGH through Embree.

The pipeline (``bakekit mesh``), one concept per step:

1. **LOW's frame.** UVs from the file (OpenGL v-up, CONVENTIONS.md §1; glTF's converted on load) or from
   xatlas (``unwrap``); vertex normals from the file, else area-weighted and welded across UV seams
   (:func:`bakekit.geometry.smooth_normals`); MikkTSpace tangents per corner (§7,
   :mod:`bakekit.tangents`).
2. **Rasterise** LOW's triangles in UV space (:mod:`bakekit.raster`): per sample the triangle and the
   barycentric weights, S = 1, 4 or 16 stratified samples per texel; with S > 1 the missing samples of a
   partly covered texel are extrapolated on its covering triangle's plane, so every shaded texel is
   sampled symmetrically about its centre. UVs outside [0, 1] are not wrapped (they cover no texel).
3. **Rays.** At each sample, p and n are LOW's interpolated position and normalised interpolated normal.
   Without a cage the ray starts at ``p + front n`` and runs along ``-n`` for ``front + rear``; with a
   cage (a mesh of LOW's topology) it starts at the cage's interpolated point and runs through p and
   ``rear`` beyond it. The **first hit along the ray wins** (Embree's closest hit, so the nearest surface
   to the cage / pushed-out LOW). Embree runs in robust (watertight) mode: a ray through a shared edge
   hits one of its triangles.
4. **Backface policy.** A hit whose HIGH triangle faces away from the ray origin (``Ng . d > 0``: the
   origin is inside HIGH, or HIGH's winding is inverted there) is **skipped** by default: the ray
   continues from just past it (up to 4 times; at least 16 float32 ulps of the largest coordinate across
   the face's plane, in Embree's frame centred on HIGH's bounding box, so the skip holds for a mesh far
   from the origin too). ``backfaces="accept"`` takes it as it is. Skips are counted; when most first
   hits are backfaces a warning says HIGH's faces probably point inwards. Embree traces in float32 on
   HIGH shifted to its bounding-box centre (the rays too), so precision does not depend on where the
   mesh sits.
5. **HIGH's normal** at the hit: HIGH's vertex normals interpolated with the hit's barycentrics and
   normalised (``high_normals="smooth"``; HIGH without normals gets welded area-weighted ones) or the
   hit triangle's geometric normal (``"face"``).
6. **Encode.** ``space="object"`` stores that normal. ``space="tangent"`` inverts the consumer's decode
   exactly (§7): with T, N the *unnormalised* interpolations of the corner tangents and normals and
   ``B = w cross(N, T)`` per pixel (``bitangent="per-pixel"``, Blender's and glTF's convention; w is the
   interpolated tangent sign) or B the interpolation of the corner bitangents ``w cross(N_k, T_k)``
   (``"per-vertex"``), the consumer computes ``n = normalize(x T + y B + z N)``; the baker stores
   ``(x, y, z) = normalize(M^-1 n_high)``, ``M = [T B N]``, so the decode returns n_high to rounding.
   Where M is singular (a degenerate frame) the texel is flat, (0, 0, 1), and counted.
7. **Supersampling** averages the S unit vectors of a texel *in the output space* (tangent or object)
   and renormalises: deterministic stratified positions, no jitter, so more samples only filter.
8. **Misses** (no hit within the ray's length): the sample is flat, (0, 0, 1) in tangent space, LOW's
   own normal in object space; counted, and the miss fraction per texel can be written as a mask.
9. **Padding** (:func:`bakekit.raster.pad_texels`, the rule of every UV-space bake) extends every island
   outward by ``padding`` texels; texels beyond it are flat (0, 0, 1) in either space. Never NaN anywhere.

Defaults: ``front = rear = 0.05 x`` the diagonal of LOW's bounding box.

Implementation: steps 3-8 run per band of rows on :func:`bakekit.parallel.map_blocks`, each band in one call
of the compiled kernel :mod:`bakekit._meshkernels` (``bakekit/_meshkernels.c``: interpolation, the rays,
Embree's 8-ray packets, the skips, HIGH's normal, the encoding and the texel average, without the GIL), and
the rasteriser's samples come from the same module. :func:`_shade_band_numpy` is the reference it is
tested against bit for bit (``BAKEKIT_KERNELS=numpy`` runs it); dot products are summed in one fixed order
in both (:func:`bakekit.raycast.dot3`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import MeshError, OptionError
from .geometry import bounds, face_normals, smooth_normals
from .io.meshes import MeshData
from .parallel import map_blocks
from .progress import ProgressFn
from .raster import SAMPLE_COUNTS, RasterSamples, Rasteriser, pad_texels
from .raycast import MAX_BACKFACE_SKIPS, SKIP_ULPS, RayScene, _EmbreePackets, dot3  # noqa: F401 (re-exported)

SPACES = ("tangent", "object")
BITANGENTS = ("per-pixel", "per-vertex")
HIGH_NORMALS = ("smooth", "face")
BACKFACES = ("skip", "accept")
UNWRAPS = ("auto", "always", "never")
DEFAULT_DISTANCE_FRACTION = 0.05
_SAMPLES_PER_BAND = 1 << 15  # small bands: temporaries stay in the allocator's heap


def check_choice(value: str, valid: tuple[str, ...], option: str) -> str:
    if value not in valid:
        raise OptionError(f"unknown value {value!r}; valid: {', '.join(valid)}", option)
    return value


# ---------------------------------------------------------------------------------------------------
# HIGH: the ray-tracing scene
# ---------------------------------------------------------------------------------------------------
class HighScene:
    """HIGH in Embree (Embree 4 through ctypes, else embreex), with what shading a hit needs.

    ``normals``: ``(V, 3) float64`` unit vertex normals (smooth mode) or None (face mode);
    :meth:`face_normals` gives unit geometric normals of faces on demand. ``centre``: ``(3,) float64``, the
    centre of HIGH's bounding box, the origin of the float32 frame Embree traces in.
    """

    def __init__(self, high: MeshData, high_normals: str = "smooth"):
        check_choice(high_normals, HIGH_NORMALS, "high_normals")
        self.faces = high.faces
        self.positions = high.positions
        self.normals = None
        if high_normals == "smooth":
            n = high.normals if high.normals is not None else smooth_normals(high.positions, high.faces)
            length = np.linalg.norm(n, axis=1, keepdims=True)
            bad = ~(length[:, 0] > 0)
            if bad.any():  # zero normals in the file: the welded area-weighted ones there
                n = n.copy()
                n[bad] = smooth_normals(high.positions, high.faces)[bad]
                length = np.linalg.norm(n, axis=1, keepdims=True)
            self.normals = n / length
        # Embree (bakekit.raycast) works in float32 on HIGH shifted to its bounding-box centre (rays follow),
        # so a mesh far from the origin keeps the precision of one at the origin; BAKEKIT_EMBREE=embreex
        # selects embreex's own bindings over the ctypes packet path
        self.rays = RayScene(high.positions, high.faces)
        self.scene = self.rays.backend  # the Embree object (an _EmbreePackets, else embreex's scene)
        self.centre = self.rays.centre
        self.magnitude = self.rays.magnitude  # largest coordinate Embree sees
        self.group_rays: list = []  # per bake group: (HIGH face indices (K,), its RayScene)

    def set_groups(self, high_faces: list) -> None:
        """One Embree scene per bake group (:mod:`bakekit.groups`): ``high_faces``, per group the HIGH face
        indices its rays may hit. Each scene keeps all of HIGH's vertices, so every group traces in the same
        float32 frame as the whole mesh."""
        if getattr(self, "_groups_of", None) is high_faces:  # already built (UDIM tiles share the groups)
            return
        self._groups_of = high_faces
        self.group_rays = []
        for faces in high_faces:
            faces = np.asarray(faces, dtype=np.int64)
            self.group_rays.append((faces, RayScene(self.positions, self.faces[faces]) if len(faces) else None))

    def cast(self, origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray, backfaces: str = "skip",
             group: np.ndarray | None = None):
        """Closest hits of rays ``origins + t directions``, ``0 <= t <= lengths``.

        ``origins``, ``directions``: ``(N, 3) float64`` (directions unit); ``lengths``: ``(N,)``. Returns
        ``(triangle (N,) int64, -1 for a miss; bary (N, 3) float64; t (N,) float64; skipped (N,) int)``,
        ``skipped`` counting backface hits passed over (policy in the module docstring, implemented by
        :meth:`bakekit.raycast.RayScene.cast`). Embree works in float32, on HIGH shifted to :attr:`centre`
        (the rays too); its barycentrics (u, v) weigh corners 1 and 2: ``hit = (1-u-v) p0 + u p1 + v p2``.
        ``group (N,) int64``: each ray's bake group (:meth:`set_groups`; -1: all of HIGH), or None.
        """
        if group is None or not self.group_rays or np.all(group < 0):
            hits = self.rays.cast(origins, directions, lengths, backfaces=backfaces)
            return hits.triangle, hits.bary, hits.t, hits.skipped
        n = len(directions)
        triangle = np.full(n, -1, dtype=np.int64)
        bary = np.zeros((n, 3))
        t = np.asarray(lengths, dtype=np.float64).copy()
        skipped = np.zeros(n, dtype=np.int64)
        for g in np.unique(group).tolist():
            idx = np.flatnonzero(group == g)
            faces, rays = (np.arange(len(self.faces)), self.rays) if g < 0 else self.group_rays[g]
            if rays is None:
                continue
            hits = rays.cast(origins[idx], directions[idx], lengths[idx], backfaces=backfaces)
            hit = hits.triangle >= 0
            triangle[idx[hit]] = faces[hits.triangle[hit]]
            bary[idx] = hits.bary
            t[idx] = hits.t
            skipped[idx] = hits.skipped
        return triangle, bary, t, skipped

    @property
    def corner_normals(self) -> np.ndarray | None:
        """``(F, 3, 3) float64``: each face's corner normals (smooth mode; None in face mode), built on first use
        (the numpy path's gather; the compiled kernel reads :attr:`normals` through the faces instead)."""
        if self.normals is None:
            return None
        if getattr(self, "_corner_normals", None) is None:
            self._corner_normals = self.normals[self.faces]
        return self._corner_normals

    def kernel_ready(self) -> bool:
        """Whether :mod:`bakekit._meshkernels` can cast into this scene (and its group scenes): Embree's packet
        path, whose function and scene addresses the kernel calls."""
        return self.rays.kernel_handles is not None and all(
            rays is None or rays.kernel_handles is not None for _, rays in self.group_rays)

    def kernel_arrays(self) -> tuple:
        """HIGH as :mod:`bakekit._meshkernels` reads it: face count, unit vertex ``normals (V, 3) float64`` or None
        (face normals), ``positions (V, 3) float64``, vertex count, ``faces (F, 3) int64``, face-normal mode.
        Built once."""
        if getattr(self, "_kernel_arrays", None) is None:
            faces = np.ascontiguousarray(self.faces, dtype=np.int64).reshape(-1, 3)
            positions = np.ascontiguousarray(self.positions, dtype=np.float64).reshape(-1, 3)
            normals = None if self.normals is None else np.ascontiguousarray(self.normals, dtype=np.float64)
            self._kernel_arrays = (len(faces), normals, positions, len(positions), faces, int(normals is None))
        return self._kernel_arrays

    def face_normals(self, triangle: np.ndarray) -> np.ndarray:
        """Unit geometric normals ``(N, 3)`` of HIGH's faces ``triangle`` (zero for a degenerate face)."""
        return face_normals(self.positions, self.faces[triangle])[0]

    def shade(self, triangle: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Unit HIGH normals ``(N, 3)`` at hits (``triangle >= 0`` everywhere).

        Where the interpolated vertex normals cancel (opposite normals on one face) the face normal."""
        if self.corner_normals is None:
            return self.face_normals(triangle)
        n = np.einsum("nk,nkc->nc", bary, self.corner_normals[triangle])
        length = np.sqrt(_dot(n, n))
        ok = length > 1e-12
        n /= np.where(ok, length, 1.0)[:, None]
        if not ok.all():
            n[~ok] = self.face_normals(triangle[~ok])
        return n


# ---------------------------------------------------------------------------------------------------
# Tangent frames: the consumer's decode and its exact inverse (§7)
# ---------------------------------------------------------------------------------------------------
def interpolated_frame(corner_normals: np.ndarray, corner_tangents: np.ndarray, triangle: np.ndarray,
                       bary: np.ndarray, bitangent: str = "per-pixel") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The consumer's unnormalised T, B, N at samples (§7).

    ``corner_normals (F, 3, 3)``, ``corner_tangents (F, 3, 4)`` (xyz, w); ``triangle (N,)``, ``bary (N, 3)``.
    per-pixel: ``T = sum b_k T_k``, ``N = sum b_k N_k``, ``B = (sum b_k w_k) cross(N, T)``.
    per-vertex: ``B = sum b_k w_k cross(N_k, T_k)``. Returns three ``(N, 3) float64`` arrays.
    """
    cn = corner_normals[triangle]
    ct = corner_tangents[triangle]
    n = np.einsum("nk,nkc->nc", bary, cn)
    t = np.einsum("nk,nkc->nc", bary, ct[:, :, :3])
    if check_choice(bitangent, BITANGENTS, "bitangent") == "per-pixel":
        w = np.einsum("nk,nk->n", bary, ct[:, :, 3])
        b = w[:, None] * np.cross(n, t)
    else:
        b = np.einsum("nk,nkc->nc", bary, ct[:, :, 3:4] * np.cross(cn, ct[:, :, :3]))
    return t, b, n


def decode_tangent_space(x: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The consumer's decode ``normalize(x T + y B + z N)`` (§7); ``(N, 3)`` each, unit out (zero stays zero)."""
    from .encode import normalise_vectors

    return normalise_vectors(x[:, 0:1] * t + x[:, 1:2] * b + x[:, 2:3] * n)


def encode_tangent_space_per_pixel(n_obj: np.ndarray, t: np.ndarray, n: np.ndarray, w: np.ndarray,
                                   tolerance: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """:func:`encode_tangent_space` for the per-pixel bitangent ``B = w cross(N, T)``, in closed form.

    With ``D = |T|^2 |N|^2 - (T.N)^2 = |N x T|^2 >= 0`` the inverse of ``[T, w N x T, N]`` applied to n is
    ``((n.T)|N|^2 - (n.N)(T.N), n.(N x T) / w, (n.N)|T|^2 - (n.T)(T.N)) / D``; D > 0 only scales, so x is that
    vector normalised. Degenerate (flat) where ``D <= tolerance |T|^2 |N|^2`` or w = 0.
    """
    nt_, nn_ = _dot(n_obj, t), _dot(n_obj, n)
    tt, nn, tn = _dot(t, t), _dot(n, n), _dot(t, n)
    d = tt * nn - tn * tn
    degenerate = ~(d > tolerance * tt * nn) | ~(np.abs(w) > 0)
    x = np.empty_like(n_obj)
    x[:, 0] = nt_ * nn - nn_ * tn
    x[:, 1] = _dot(n_obj, _cross(n, t)) / np.where(degenerate, 1.0, w)
    x[:, 2] = nn_ * tt - nt_ * tn
    length = np.sqrt(_dot(x, x))
    degenerate |= ~(length > 0) | ~np.isfinite(length)
    x /= np.where(degenerate, 1.0, length)[:, None]
    x[degenerate] = (0.0, 0.0, 1.0)
    return x, degenerate


def encode_tangent_space(n_obj: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray,
                         tolerance: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Tangent-space vectors that :func:`decode_tangent_space` turns back into ``n_obj`` exactly.

    Solves ``[T B N] x = n_obj`` by the adjugate, ``x = (n.(B x N), n.(N x T), n.(T x B)) / det``, and
    normalises x. Returns ``(x (N, 3) unit, degenerate (N,) bool)``; where ``|det|`` is below
    ``tolerance |T| |B| |N|`` (a singular frame) x is (0, 0, 1).
    """
    bn = _cross(b, n)
    det = _dot(t, bn)
    x = np.column_stack([_dot(n_obj, bn), _dot(n_obj, _cross(n, t)), _dot(n_obj, _cross(t, b))])
    scale = np.sqrt(_dot(t, t) * _dot(b, b) * _dot(n, n))
    degenerate = ~(np.abs(det) > tolerance * scale) | ~(scale > 0)
    x /= np.where(degenerate, 1.0, det)[:, None]
    length = np.sqrt(_dot(x, x))
    degenerate |= ~(length > 0) | ~np.isfinite(length)
    x /= np.where(degenerate, 1.0, length)[:, None]
    x[degenerate] = (0.0, 0.0, 1.0)
    return x, degenerate


# ---------------------------------------------------------------------------------------------------
# The bake over arrays
# ---------------------------------------------------------------------------------------------------
@dataclass
class MeshBakeResult:
    """``normals``: ``(H, W, 3) float32`` unit vectors in the baked space, before padding; texels no
    sample covers are (0, 0, 1). ``coverage``: ``(H, W) float32``, the fraction of a texel's samples inside
    LOW's triangles. ``misses``: ``(H, W) float32``, the fraction of a texel's samples whose ray missed.
    ``stats``: counts (samples, rays, misses, backface skips, degenerate frames, overlapped samples)."""

    normals: np.ndarray
    coverage: np.ndarray
    misses: np.ndarray
    stats: dict = field(default_factory=dict)


def default_distance(low: MeshData) -> float:
    lo, hi = bounds(low.positions)
    return DEFAULT_DISTANCE_FRACTION * float(np.linalg.norm(hi - lo))


def bake_normals(low: MeshData, high: MeshData | HighScene, width: int, height: int, *, samples: int = 1,
                 front: float | None = None, rear: float | None = None, cage: np.ndarray | None = None,
                 space: str = "tangent", bitangent: str = "per-pixel", high_normals: str = "smooth",
                 backfaces: str = "skip", corner_tangents: np.ndarray | None = None, threads: int | None = None,
                 progress: ProgressFn | None = None, groups=None, texel_mask: np.ndarray | None = None
                 ) -> MeshBakeResult:
    """Bake HIGH's normals into LOW's UV layout (the steps in the module docstring).

    ``texel_mask``: ``(H * W,) bool`` or None: shade only these texels (the others stay (0, 0, 1) with
    coverage 0; :func:`bake_normals_adaptive` merges them with a first pass).

    ``low``: a mesh with ``uvs`` and ``normals`` (unit; see :func:`prepare_low`). ``high``: a mesh or a
    prepared :class:`HighScene`. ``cage``: ``(V_low, 3)`` cage positions, LOW's topology. ``corner_tangents``
    ``(F, 3, 4)``: MikkTSpace tangents (computed when None and ``space == "tangent"``). ``groups``: a
    :class:`bakekit.groups.BakeGroups` (rays from a LOW face hit only its group's HIGH faces), or None.
    """
    if samples not in SAMPLE_COUNTS:
        raise OptionError(f"{samples} samples per texel; valid: {', '.join(map(str, SAMPLE_COUNTS))}", "samples")
    check_choice(space, SPACES, "space")
    check_choice(bitangent, BITANGENTS, "bitangent")
    check_choice(backfaces, BACKFACES, "backfaces")
    if low.uvs is None or low.normals is None:
        raise MeshError(f"{low.path or 'LOW'}: the bake needs LOW's uvs and normals (see prepare_low)")
    check_low_geometry(low)
    front = default_distance(low) if front is None else float(front)
    rear = default_distance(low) if rear is None else float(rear)
    if not (np.isfinite(front) and front >= 0):
        raise OptionError(f"{front!r} must be a finite distance >= 0", "front")
    if not (np.isfinite(rear) and rear >= 0):
        raise OptionError(f"{rear!r} must be a finite distance >= 0", "rear")
    if cage is None and front + rear <= 0:
        raise OptionError("`front` and `rear` are both 0: the rays have no length", "front")
    scene = high if isinstance(high, HighScene) else HighScene(high, high_normals)
    low_face_group = None
    if groups is not None:
        low_face_group = np.asarray(groups.low_face_group, dtype=np.int64)
        if len(low_face_group) != low.n_faces:
            raise MeshError(f"{low.path or 'LOW'}: bake groups for {len(low_face_group)} faces, LOW has {low.n_faces}")
        scene.set_groups(groups.high_faces)
    if space == "tangent":
        if corner_tangents is None:
            from .tangents import mikktspace

            corner_tangents = mikktspace(low.positions, low.normals, low.uvs, low.faces)
        corner_tangents = np.asarray(corner_tangents, dtype=np.float64).reshape(-1, 3, 4)
        if len(corner_tangents) != low.n_faces:
            raise MeshError(f"{len(corner_tangents)} faces of tangents for LOW's {low.n_faces} faces")
    # every per-corner attribute the shading interpolates, in one (F, 3, K) array: one gather per sample
    parts = [low.positions[low.faces], low.normals[low.faces]]
    if space == "tangent":
        parts.append(corner_tangents)
        if bitangent == "per-vertex":
            parts.append(corner_tangents[:, :, 3:4] * _cross(low.normals[low.faces], corner_tangents[:, :, :3]))
    if cage is not None:
        parts.append(np.asarray(cage, dtype=np.float64)[low.faces])
    corner_attr = np.ascontiguousarray(np.concatenate(parts, axis=2))
    layout = _Layout(space=space, bitangent=bitangent, cage=cage is not None)
    low_face_normals, low_face_areas = face_normals(low.positions, low.faces)
    low_face_normals[~(low_face_areas > 0)] = (0.0, 0.0, 1.0)  # a degenerate face: +Z, never NaN

    normals = np.zeros((height * width, 3), dtype=np.float32)
    normals[:, 2] = 1.0
    covered = np.zeros(height * width, dtype=np.float32)
    missed = np.zeros(height * width, dtype=np.float32)
    band_rows = max(1, _SAMPLES_PER_BAND // (width * samples))
    if texel_mask is not None:
        band_rows = min(band_rows, 8)  # short bands, so rows with nothing to shade are skipped
    raster = Rasteriser(low.uvs, low.faces, width, height, samples, band_rows=band_rows)
    bands = raster.bands()
    counters = {"samples": 0, "misses": 0, "backface_skips": 0, "backface_first_hits": 0, "hits": 0,
                "degenerate_frames": 0, "overlapped_samples": 0, "extrapolated_samples": 0}

    def band(rows: tuple[int, int]) -> dict:
        if texel_mask is not None and not texel_mask[rows[0] * width:rows[1] * width].any():
            return dict.fromkeys(counters, 0)  # nothing to shade in these rows: not even rasterised
        r = raster.band(*rows)
        if texel_mask is not None and len(r):
            keep = texel_mask[r.texel]
            r = _replace_samples(r, keep)
        if not len(r):
            return dict.fromkeys(counters, 0) | {"overlapped_samples": r.overlapped}
        return _shade_band(r, scene, corner_attr, layout, low_face_normals, front, rear, backfaces,
                           normals, covered, missed, low_face_group)

    # the one pool: bands not yet started are dropped on an interrupt instead of finishing the bake
    results = map_blocks(lambda r0, r1: band((r0, r1)), bands, threads=threads, progress=progress)
    for res in results:
        for k in counters:
            counters[k] += res[k]
    counters["rays"] = counters["samples"] + counters["backface_skips"]
    counters["miss_texels"] = int(np.count_nonzero(missed))
    counters["covered_texels"] = int(np.count_nonzero(covered))
    counters.update(front=front, rear=rear, samples_per_texel=samples)
    return MeshBakeResult(normals=normals.reshape(height, width, 3), coverage=covered.reshape(height, width),
                          misses=missed.reshape(height, width), stats=counters)


def _replace_samples(r: RasterSamples, keep: np.ndarray) -> RasterSamples:
    """The samples of ``r`` where ``keep``, ``(N,) bool`` (the overlap count stays the band's)."""
    from dataclasses import replace as _replace

    return _replace(r, texel=r.texel[keep], sample=r.sample[keep], triangle=r.triangle[keep], bary=r.bary[keep],
                    inside=r.inside[keep])


ADAPTIVE_SAMPLES = 4
"""``samples="auto"``: the samples per texel of the second pass, where the first pass's normal varies."""
DEFAULT_ADAPTIVE_TOLERANCE_DEG = 2.5


def neighbour_variation_deg(normals: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """``(H, W) float64``: the largest angle (deg) between a texel's normal and its 4 neighbours', among
    covered texels (uncovered neighbours are left out); 0 for uncovered texels."""
    from .encode import angular_error_deg

    h, w = covered.shape
    n = np.asarray(normals, dtype=np.float32)
    out = np.zeros((h, w))
    for axis in (0, 1):
        a = n[:-1] if axis == 0 else n[:, :-1]
        b = n[1:] if axis == 0 else n[:, 1:]
        both = (covered[:-1] & covered[1:]) if axis == 0 else (covered[:, :-1] & covered[:, 1:])
        angle = np.where(both, angular_error_deg(a, b, dtype=np.float32), 0.0)
        if axis == 0:
            out[:-1] = np.maximum(out[:-1], angle)
            out[1:] = np.maximum(out[1:], angle)
        else:
            out[:, :-1] = np.maximum(out[:, :-1], angle)
            out[:, 1:] = np.maximum(out[:, 1:], angle)
    return np.where(covered, out, 0.0)


def bake_normals_adaptive(low: MeshData, high: MeshData | HighScene, width: int, height: int, *,
                          tolerance: float = DEFAULT_ADAPTIVE_TOLERANCE_DEG, **kwargs) -> MeshBakeResult:
    """``samples="auto"``: one ray per texel, then :data:`ADAPTIVE_SAMPLES` where the normal varies.

    The first pass (1 sample at each texel centre) gives each texel's largest angle to its neighbours,
    ``D`` (:func:`neighbour_variation_deg`). A point sample at the centre of a texel across which the
    normal turns by about ``D`` per texel is off the texel's mean by at most about ``D / 2`` (exactly 0
    where it turns linearly); texels whose estimate ``D / 2`` exceeds ``tolerance`` degrees are baked
    again with :data:`ADAPTIVE_SAMPLES` stratified samples (coverage stays the first pass's: a texel whose
    centre is outside LOW is not baked, as at 1 sample). ``kwargs``
    go to :func:`bake_normals` (not ``samples``). ``stats`` adds ``samples_per_texel = "auto"``,
    ``resampled_texels``, ``resampled_fraction`` and ``estimated_error_deg`` (the largest ``D / 2`` left
    at one sample).
    """
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise OptionError(f"must be a finite angle >= 0 degrees, not {tolerance!r}", "tolerance")
    kwargs.pop("samples", None)
    progress = kwargs.pop("progress", None)
    scene = high if isinstance(high, HighScene) else HighScene(high, kwargs.get("high_normals", "smooth"))
    if kwargs.get("space", "tangent") == "tangent" and kwargs.get("corner_tangents") is None:
        kwargs["corner_tangents"] = _mikktspace(low)
    first = bake_normals(low, scene, width, height, samples=1,
                         progress=(lambda f: progress(0.5 * f)) if progress else None, **kwargs)
    covered = first.coverage > 0
    estimate = 0.5 * neighbour_variation_deg(first.normals, covered)
    again = covered & (estimate > tolerance)
    stats = dict(first.stats)
    if again.any():
        second = bake_normals(low, scene, width, height, samples=ADAPTIVE_SAMPLES, texel_mask=again.reshape(-1),
                              progress=(lambda f: progress(0.5 + 0.5 * f)) if progress else None, **kwargs)
        first.normals[again] = second.normals[again]
        first.misses[again] = second.misses[again]
        for k in ("samples", "misses", "backface_skips", "backface_first_hits", "hits", "degenerate_frames",
                  "extrapolated_samples", "rays"):
            stats[k] += second.stats[k]
        stats["miss_texels"] = int(np.count_nonzero(first.misses))
    elif progress:
        progress(1.0)
    left = covered & ~again
    stats.update(samples_per_texel="auto", resampled_texels=int(again.sum()),
                 resampled_fraction=float(again.sum()) / max(1, int(covered.sum())),
                 estimated_error_deg=float(estimate[left].max()) if left.any() else 0.0, tolerance_deg=tolerance)
    return MeshBakeResult(normals=first.normals, coverage=first.coverage, misses=first.misses, stats=stats)


def bake_udim_tiles(low: MeshData, high: MeshData | HighScene, width: int, height: int, *,
                    corner_tangents: np.ndarray | None = None, cage: np.ndarray | None = None, groups=None,
                    space: str = "tangent", **kwargs) -> list[tuple[int, MeshBakeResult]]:
    """:func:`bake_normals` once per UDIM tile LOW's faces use (:mod:`bakekit.udim`), in tile order.

    Each tile bakes only its own faces, with uvs shifted into [0, 1] (so coverage and padding stay inside
    the tile); tangents, the cage and the bake groups are LOW's own, taken per face. ``kwargs`` go to
    :func:`bake_normals`. Returns ``[(tile number, result), ...]``; front/rear default from all of LOW.
    """
    from dataclasses import replace as _replace

    from .udim import tile_of_faces, tile_offset

    tiles = tile_of_faces(low.uvs, low.faces, low.path or "LOW")
    scene = high if isinstance(high, HighScene) else HighScene(high, kwargs.get("high_normals", "smooth"))
    if space == "tangent" and corner_tangents is None:
        corner_tangents = _mikktspace(low)
    kwargs.setdefault("front", default_distance(low))
    kwargs.setdefault("rear", default_distance(low))
    if kwargs["front"] is None:
        kwargs["front"] = default_distance(low)
    if kwargs["rear"] is None:
        kwargs["rear"] = default_distance(low)
    out = []
    for tile in np.unique(tiles).tolist():
        faces = np.flatnonzero(tiles == tile)
        part = MeshData(positions=low.positions, faces=low.faces[faces], normals=low.normals,
                        uvs=low.uvs - tile_offset(tile), path=low.path)
        tile_groups = None if groups is None else _replace(groups, low_face_group=groups.low_face_group[faces])
        result = bake_normals(part, scene, width, height, space=space, cage=cage, groups=tile_groups,
                              corner_tangents=None if corner_tangents is None else
                              np.asarray(corner_tangents).reshape(-1, 3, 4)[faces], **kwargs)
        out.append((int(tile), result))
    return out


@dataclass(frozen=True)
class _Layout:
    """Where each attribute sits in the last axis of the per-corner array: P 0:3, N 3:6, then T 6:9 and
    w 9 (tangent space), per-vertex B (3 more), cage (3 more)."""

    space: str
    bitangent: str
    cage: bool

    def slices(self):
        k = 6
        t = w = bv = c = None
        if self.space == "tangent":
            t, w, k = slice(6, 9), 9, 10
            if self.bitangent == "per-vertex":
                bv, k = slice(10, 13), 13
        if self.cage:
            c = slice(k, k + 3)
        return t, w, bv, c


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``cross(a, b)`` over the last axis of ``(..., 3)`` arrays (faster than np.cross for long arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(ay * bz, az * by, out=out[..., 0])
    np.subtract(az * bx, ax * bz, out=out[..., 1])
    np.subtract(ax * by, ay * bx, out=out[..., 2])
    return out


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of ``(N, 3)`` arrays in the kernels' fixed order (:func:`bakekit.raycast.dot3`)."""
    return dot3(a, b)


_SPACE_CODES = {("object", "per-pixel"): 0, ("object", "per-vertex"): 0, ("tangent", "per-pixel"): 1,
                ("tangent", "per-vertex"): 2}


def _shade_band(r: RasterSamples, scene: HighScene, corner_attr, layout, low_face_normals, front, rear,
                backfaces, normals_out, covered_out, missed_out, low_face_group=None) -> dict:
    """Shade one band of samples into ``normals_out (H*W, 3) float32``, ``covered_out``, ``missed_out``
    ``(H*W,) float32``; returns the band's counters. The compiled kernel when there is one (and Embree runs
    through the packet path), else the numpy reference; the two give the same bits."""
    from .raycast import compiled_kernels

    kernels = compiled_kernels()
    if kernels is not None and scene.kernel_ready():
        return _shade_band_kernel(kernels, r, scene, corner_attr, layout, low_face_normals, front, rear, backfaces,
                                  normals_out, covered_out, missed_out, low_face_group)
    return _shade_band_numpy(r, scene, corner_attr, layout, low_face_normals, front, rear, backfaces,
                             normals_out, covered_out, missed_out, low_face_group)


def _shade_band_kernel(kernels, r: RasterSamples, scene: HighScene, corner_attr, layout, low_face_normals, front,
                       rear, backfaces, normals_out, covered_out, missed_out, low_face_group=None) -> dict:
    """:func:`_shade_band_numpy` in :mod:`bakekit._meshkernels`: one C pass per sample (interpolation, ray,
    Embree, backface skips, HIGH's normal, encoding) with the GIL released, then one pass per texel.

    ``kernels.shade_samples`` takes, in order: the band's sample count; ``triangle (N,) int64``, ``bary (N, 3)
    float64``; the samples to shade, ``rows (M,) int64`` or None (all); LOW's face count, the attribute count
    K and ``corner_attr (F, 3, K) float64``; the output space (0 object, 1 tangent per-pixel B, 2 per-vertex B),
    the cage's first attribute (-1 none), front, rear, ``low_face_normals (F, 3) float64``; Embree's
    ``rtcIntersect8`` and scene addresses (scene 0: every ray misses), the scene's centre, magnitude and
    smallest skip step, whether backfaces are skipped; the face map of a group scene (its size, or -1, and
    ``(K,) int64`` or None); HIGH's face count, unit vertex ``normals (V, 3) float64`` (None for face normals),
    ``positions (V, 3) float64``, the vertex count, ``faces (F, 3) int64``, face-normal mode; and writes
    ``value (N, 3) float64``, ``hit (N,) bool``, ``skipped (N,) int64``, ``degenerate (N,) bool``."""
    n = len(r)
    tri = np.ascontiguousarray(r.triangle, dtype=np.int64)
    bary = np.ascontiguousarray(r.bary, dtype=np.float64)
    value = np.empty((n, 3))
    hit = np.empty(n, dtype=bool)
    skipped = np.empty(n, dtype=np.int64)
    degenerate = np.empty(n, dtype=bool)
    sl_c = layout.slices()[3]
    high = scene.kernel_arrays()
    common = (n, tri, bary)
    tail = (len(corner_attr), corner_attr.shape[2], corner_attr, _SPACE_CODES[layout.space, layout.bitangent],
            -1 if sl_c is None else sl_c.start, float(front), float(rear), low_face_normals)
    out = (value, hit, skipped, degenerate)

    def run(rows, rays, face_map):
        handles = rays.kernel_handles if rays is not None else (0, 0)
        centre = rays.centre if rays is not None else scene.centre
        magnitude = rays.magnitude if rays is not None else scene.magnitude
        epsilon = rays.epsilon if rays is not None else scene.rays.epsilon
        kernels.shade_samples(*common, rows, *tail, *handles, tuple(float(c) for c in centre), float(magnitude),
                              float(epsilon), int(backfaces == "skip"), -1 if face_map is None else len(face_map),
                              face_map, *high, *out)

    group = None if low_face_group is None else low_face_group[tri]
    if group is None or not scene.group_rays or np.all(group < 0):
        run(None, scene.rays, None)
    else:
        for g in np.unique(group).tolist():
            rows = np.flatnonzero(group == g)
            if g < 0:
                run(rows, scene.rays, None)
            else:
                faces, rays = scene.group_rays[g]
                run(rows, rays, None if rays is None else np.ascontiguousarray(faces, dtype=np.int64))
    inside = np.ascontiguousarray(r.inside, dtype=bool)
    texel = np.ascontiguousarray(r.texel, dtype=np.int64)
    kernels.accumulate_texels(n, texel, value, hit, inside, r.samples, len(covered_out), normals_out, covered_out,
                              missed_out)
    misses = n - int(np.count_nonzero(hit))
    return {"samples": n, "misses": misses, "backface_skips": int(skipped.sum()),
            "backface_first_hits": int(np.count_nonzero(skipped)), "hits": n - misses,
            "degenerate_frames": int(np.count_nonzero(degenerate)), "overlapped_samples": r.overlapped,
            "extrapolated_samples": n - int(np.count_nonzero(inside))}


def _shade_band_numpy(r: RasterSamples, scene: HighScene, corner_attr, layout, low_face_normals, front, rear,
                      backfaces, normals_out, covered_out, missed_out, low_face_group=None) -> dict:
    """The numpy reference of :func:`_shade_band` (the steps of the module docstring, array by array)."""
    tri, bary = r.triangle, r.bary
    attr = np.einsum("nk,nkc->nc", bary, corner_attr[tri])  # every interpolated attribute at once
    sl_t, sl_w, sl_bv, sl_c = layout.slices()
    p, n_low = attr[:, 0:3], attr[:, 3:6]
    length = np.sqrt(_dot(n_low, n_low))
    bad_normal = ~(length > 1e-12)
    n_hat = n_low / np.where(bad_normal, 1.0, length)[:, None]
    if bad_normal.any():  # interpolated normals cancel: the triangle's geometric normal
        n_hat[bad_normal] = low_face_normals[tri[bad_normal]]
    if sl_c is None:
        origins = p + front * n_hat
        directions = -n_hat
        lengths = np.full(len(p), front + rear)
    else:
        c = attr[:, sl_c]
        to_low = p - c
        dist = np.sqrt(_dot(to_low, to_low))
        far = dist > 1e-12
        directions = np.where(far[:, None], to_low / np.where(far, dist, 1.0)[:, None], -n_hat)
        origins = c
        lengths = dist + rear
    group = None if low_face_group is None else low_face_group[tri]
    hit_tri, hit_bary, _, skipped = scene.cast(origins, directions, lengths, backfaces, group=group)
    hit = hit_tri >= 0
    n_obj = n_hat  # a miss in object space: LOW's own normal
    if hit.all():
        n_obj = scene.shade(hit_tri, hit_bary)
    elif hit.any():
        n_obj = n_hat.copy()
        n_obj[hit] = scene.shade(hit_tri[hit], hit_bary[hit])
    degenerate = 0
    if layout.space == "tangent":
        t = attr[:, sl_t]
        if sl_bv is None:  # per pixel: B = w cross(N, T) from the unnormalised interpolations
            value, degen = encode_tangent_space_per_pixel(n_obj, t, n_low, attr[:, sl_w])
        else:
            value, degen = encode_tangent_space(n_obj, t, attr[:, sl_bv], n_low)
        value[~hit] = (0.0, 0.0, 1.0)  # a miss: flat
        degenerate = int(np.count_nonzero(degen & hit))
    else:
        value = n_obj
    # average the samples of each texel (texel ids ascending, so each texel's samples are contiguous)
    texel = r.texel
    if r.samples == 1:
        unique, sums = texel, value
        inside_counts, miss_counts = r.inside.astype(np.float32), (~hit).astype(np.float32)
    else:
        start = np.flatnonzero(np.r_[True, texel[1:] != texel[:-1]])
        unique = texel[start]
        sums = np.add.reduceat(value, start, axis=0)
        length = np.sqrt(_dot(sums, sums))
        ok = length > 1e-12
        sums = np.where(ok[:, None], sums / np.where(ok, length, 1.0)[:, None], np.array([0.0, 0.0, 1.0]))
        inside_counts = np.add.reduceat(r.inside.astype(np.float32), start)
        miss_counts = np.add.reduceat((~hit).astype(np.float32), start)
    normals_out[unique] = sums
    covered_out[unique] = inside_counts / r.samples
    missed_out[unique] = miss_counts / r.samples
    return {"samples": len(texel), "misses": int(np.count_nonzero(~hit)), "backface_skips": int(skipped.sum()),
            "backface_first_hits": int(np.count_nonzero(skipped > 0)), "hits": int(np.count_nonzero(hit)),
            "degenerate_frames": degenerate, "overlapped_samples": r.overlapped,
            "extrapolated_samples": int(np.count_nonzero(~r.inside))}


def _summed_stats(all_stats: list[dict]) -> dict:
    """The counters of several bakes (UDIM tiles) added up; front, rear and samples per texel from the first."""
    out = dict(all_stats[0])
    for more in all_stats[1:]:
        for k, v in more.items():
            if k not in ("front", "rear", "samples_per_texel"):
                out[k] += v
    return out


def _mikktspace(low: MeshData) -> np.ndarray:
    from .tangents import mikktspace

    return mikktspace(low.positions, low.normals, low.uvs, low.faces)


def pad_normals(normals: np.ndarray, coverage: np.ndarray, padding: int, inplace: bool = False) -> np.ndarray:
    """Edge padding: extend covered texels outward by ``padding`` texels and renormalise them.

    ``normals (H, W, 3) float32`` unit where ``coverage (H, W) > 0``; texels neither covered nor reached
    by the padding become (0, 0, 1). Returns a ``(H, W, 3) float32`` array (``normals`` itself if ``inplace``).
    """
    return pad_texels(normals, coverage > 0, padding, renormalise=True, background=(0.0, 0.0, 1.0),
                      inplace=inplace)[0]


# ---------------------------------------------------------------------------------------------------
# LOW's preparation: uvs, normals
# ---------------------------------------------------------------------------------------------------
def unwrap(mesh: MeshData) -> tuple[MeshData, np.ndarray]:
    """xatlas charts and packs ``mesh``; returns the new mesh (vertices split at chart seams, uvs in [0, 1])
    and ``vmapping (V',) int64``, the original vertex of each new one. A mesh without normals is first
    welded by exact position (STL files are triangle soups)."""
    import xatlas

    positions, faces, original = mesh.positions, mesh.faces, np.arange(mesh.n_vertices)
    if mesh.normals is None:
        # a triangle soup (STL) or a mesh split only for attributes it no longer has: weld exactly equal
        # positions so that xatlas sees the surface's connectivity instead of one chart per triangle
        _, first, weld = np.unique(positions + 0.0, axis=0, return_index=True, return_inverse=True)
        original = first
        positions, faces = positions[first], weld.reshape(-1)[faces]
    vmapping, indices, uvs = xatlas.parametrize(positions.astype(np.float32), faces.astype(np.uint32))
    vmapping = original[vmapping.astype(np.int64)]

    def take(a):
        return None if a is None else a[vmapping]

    return MeshData(positions=mesh.positions[vmapping], faces=indices.astype(np.int64), normals=take(mesh.normals),
                    uvs=uvs.astype(np.float64), tangents=None, colors=take(mesh.colors), path=mesh.path,
                    face_parts=mesh.face_parts, part_names=mesh.part_names), vmapping  # xatlas keeps face order


def check_low_geometry(low: MeshData) -> None:
    """Raise :class:`MeshError` naming LOW when no face has an area (every triangle collapsed to a line or a
    point): there is no surface to bake onto, and the default ray distances (a share of the bounding box)
    would be zero."""
    _, areas = face_normals(low.positions, low.faces)
    if not (areas > 0).any():
        raise MeshError(f"{low.path or 'LOW'}: LOW is degenerate: none of its {low.n_faces} triangles has an area")


def prepare_low(low: MeshData, unwrap_mode: str = "auto", summary=None) -> tuple[MeshData, np.ndarray | None]:
    """LOW with uvs (from the file, or xatlas per ``unwrap_mode``) and unit normals (file or welded smooth).

    Returns ``(mesh, vmapping)``; ``vmapping`` maps new vertices to the file's (None when not unwrapped).
    """
    check_choice(unwrap_mode, UNWRAPS, "unwrap")
    check_low_geometry(low)
    vmapping = None
    if low.uvs is None and unwrap_mode == "never":
        raise MeshError(f"{low.path or 'LOW'}: has no uvs; use `unwrap` auto to generate them")
    if unwrap_mode == "always" or low.uvs is None:
        low, vmapping = unwrap(low)
        if summary is not None:
            summary.choices["unwrap"] = "xatlas"
    elif summary is not None:
        summary.choices["unwrap"] = "from file"
    smooth = None
    if low.normals is None:
        normals = smooth_normals(low.positions, low.faces)
        if summary is not None:
            summary.choices["low_normals"] = "computed (area-weighted, welded across uv seams)"
    else:
        normals = low.normals.copy()
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        bad = ~(length[:, 0] > 0)
        if bad.any():
            smooth = smooth_normals(low.positions, low.faces)
            normals[bad] = smooth[bad]
            length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals /= length
        if summary is not None:
            summary.choices["low_normals"] = "from file"
    return MeshData(positions=low.positions, faces=low.faces, normals=normals, uvs=low.uvs, tangents=None,
                    colors=low.colors, path=low.path, face_parts=low.face_parts, part_names=low.part_names), vmapping


# ---------------------------------------------------------------------------------------------------
# File to file
# ---------------------------------------------------------------------------------------------------
