"""Ray casting against a triangle mesh through Embree: one scene builder and one caster for the whole package.

:class:`RayScene` builds an Embree scene from ``positions (V, 3)``, ``faces (F, 3)`` and casts rays
``origins + t directions``, ``tnear <= t <= tfar``, returning the closest hit's triangle, t and barycentrics
(:class:`RayHits`). Shared policy:

- **Centre shift.** Embree traces in float32; the mesh goes to it shifted to the centre of its bounding box
  (the rays follow, subtracted in float64 and rounded once), so precision does not depend on where the mesh
  sits.
- **Robust (watertight) mode:** a ray through a shared edge hits one of its triangles.
- **Fastest path available.** Embree 4 through ctypes on the library embreex ships (:class:`_EmbreePackets`:
  memcpy build, 8-ray packets, GIL released), verified once per process on known rays; else embreex's own
  bindings (one ray per call, no tnear: the ray is advanced to tnear in float64 first). ``BAKEKIT_EMBREE=embreex``
  forces embreex.
- Embree's barycentrics (u, v) weigh corners 1 and 2: ``hit = (1-u-v) p0 + u p1 + v p2``; ``Ng`` is
  ``cross(p1 - p0, p2 - p0)`` (front side counter-clockwise).

Options that callers choose: ``refine=True`` recomputes t and the barycentrics of each hit in float64
(Moller-Trumbore, :func:`refine_hits`: exact intersection, weights clipped to the triangle);
``backfaces="skip"`` passes over hits on faces turned away from the ray (meshbake's rule, :meth:`RayScene.cast`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .errors import MeshError
from .geometry import bounds

BACKENDS = ("auto", "packets", "embreex")
MAX_BACKFACE_SKIPS = 4
SKIP_ULPS = 16  # a skip restarts this many float32 ulps past the face (RayScene._skip_step)
CHUNK = 1 << 18  # rays per Embree call: bounds the packet buffer (96 bytes a ray)


class _EmbreePackets:
    """Embree 4 through ctypes on the library embreex ships: a memcpy-fast build and 8-ray packets.

    embreex's ``TriangleMesh`` copies the buffers element by element (about 0.4 s for 500k triangles) and
    its ``run`` traces one ray per call; here the vertex and index buffers are filled by numpy and rays go
    to ``rtcIntersect8`` in 64-byte-aligned SoA packets (``RTCRayHit8``: 12 ray fields of 8 lanes, then
    Ng x, y, z, u, v, primID, geomID, instID...), the GIL released inside each call so bands run in
    parallel. :meth:`build` checks the layout on a known ray and returns None (use embreex) on any doubt.
    ``run`` answers like embreex's ``run(..., output=1)`` and takes a tnear.
    """

    _lib = None
    _verified = None
    STRIDE = 24  # lanes-arrays per packet: 21 used by RTCRayHit8, padded to a multiple of 64 bytes
    LANES = 8  # AVX2's width: 8-ray packets trace ~15 % faster here than 16-ray ones (emulated as 2 x 8)

    @classmethod
    def _load(cls):
        if cls._lib is None:
            import ctypes
            import glob

            import embreex

            folder = os.path.join(os.path.dirname(os.path.dirname(embreex.__file__)), "embreex.libs")
            found = sorted(glob.glob(os.path.join(folder, "libembree4*.so*")))
            if not found:
                cls._lib = False
                return None
            lib = ctypes.CDLL(found[0])
            vp = ctypes.c_void_p
            for name, restype, argtypes in (
                ("rtcNewDevice", vp, [ctypes.c_char_p]), ("rtcNewScene", vp, [vp]),
                ("rtcNewGeometry", vp, [vp, ctypes.c_int]),
                ("rtcSetNewGeometryBuffer", vp, [vp, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t,
                                                 ctypes.c_size_t]),
                ("rtcCommitGeometry", None, [vp]), ("rtcAttachGeometry", ctypes.c_uint, [vp, vp]),
                ("rtcReleaseGeometry", None, [vp]), ("rtcCommitScene", None, [vp]),
                ("rtcReleaseScene", None, [vp]), ("rtcReleaseDevice", None, [vp]),
                ("rtcGetDeviceError", ctypes.c_int, [vp]), ("rtcIntersect8", None, [vp, vp, vp, vp]),
                ("rtcSetSceneFlags", None, [vp, ctypes.c_int]), ("rtcSetSceneBuildQuality", None, [vp, ctypes.c_int]),
                ("rtcSetGeometryBuildQuality", None, [vp, ctypes.c_int]),
            ):
                fn = getattr(lib, name)
                fn.restype, fn.argtypes = restype, argtypes
            cls._lib = lib
        return cls._lib or None

    @classmethod
    def build(cls, positions: np.ndarray, faces: np.ndarray):
        """The scene of a triangle mesh, or None when the library is missing or fails the layout check."""
        try:
            if cls._load() is None or not cls._layout_ok():
                return None
        except OSError:
            cls._lib = False
            return None
        return cls._build(positions, faces)

    @classmethod
    def _build(cls, positions: np.ndarray, faces: np.ndarray):
        import ctypes

        lib = cls._lib
        device = lib.rtcNewDevice(None)
        if not device:
            return None
        scene = lib.rtcNewScene(device)
        lib.rtcSetSceneFlags(scene, 1 << 2)  # RTC_SCENE_FLAG_ROBUST: watertight, no rays through shared edges
        # RTC_BUILD_QUALITY_LOW (Morton) for the scene and its geometry (the geometry's is the one that counts):
        # a quarter to a half of the default build's CPU time (0.05-0.14 s against 0.18-0.31 s for 517k
        # triangles) for 5-10 % slower rays, a net gain up to ~10^7 rays; hits differ from the default's only
        # where a ray ties exactly on a shared edge (2 rays in 10^6 on the bench's case)
        lib.rtcSetSceneBuildQuality(scene, 0)
        geometry = lib.rtcNewGeometry(device, 0)  # RTC_GEOMETRY_TYPE_TRIANGLE
        lib.rtcSetGeometryBuildQuality(geometry, 0)
        nv, nf = len(positions), len(faces)
        vb = lib.rtcSetNewGeometryBuffer(geometry, 1, 0, 0x9003, 12, nv)  # VERTEX, FLOAT3
        ib = lib.rtcSetNewGeometryBuffer(geometry, 0, 0, 0x5003, 12, nf)  # INDEX, UINT3
        if not vb or not ib:
            lib.rtcReleaseDevice(device)
            return None
        np.ctypeslib.as_array((ctypes.c_float * (3 * nv)).from_address(vb))[:] = \
            np.asarray(positions, dtype=np.float32).ravel()
        np.ctypeslib.as_array((ctypes.c_uint32 * (3 * nf)).from_address(ib))[:] = \
            np.asarray(faces, dtype=np.uint32).ravel()
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometry(scene, geometry)
        lib.rtcReleaseGeometry(geometry)
        lib.rtcCommitScene(scene)
        self = cls(lib, device, scene)
        return self if lib.rtcGetDeviceError(device) == 0 else None

    def __init__(self, lib, device, scene):
        import ctypes

        self.lib, self.device, self.handle = lib, device, scene
        self._valid = (ctypes.c_int * self.LANES)(*([-1] * self.LANES))

    def kernel_handles(self) -> tuple[int, int]:
        """The addresses of ``rtcIntersect8`` and of this scene, for :mod:`bakekit._meshkernels`."""
        import ctypes

        return ctypes.cast(self.lib.rtcIntersect8, ctypes.c_void_p).value, self.handle

    def __del__(self):
        if getattr(self, "lib", None):
            self.lib.rtcReleaseScene(self.handle)
            self.lib.rtcReleaseDevice(self.device)

    @classmethod
    def _layout_ok(cls) -> bool:
        """Once per process: a one-triangle scene must answer three known rays exactly (hit, miss, short)."""
        if cls._verified is None:
            cls._verified = False
            probe = cls._build(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), np.array([[0, 1, 2]]))
            if probe is not None:
                o = np.array([[0.2, 0.3, 1.0], [2.0, 2.0, 1.0], [0.2, 0.3, 1.0]], np.float32)
                d = np.array([[0, 0, -1]] * 3, np.float32)
                r = probe.run(o, d, np.array([5.0, 5.0, 0.5], np.float32))
                cls._verified = bool(
                    r["primID"].tolist() == [0, -1, -1] and np.allclose(r["tfar"], [1.0, 5.0, 0.5])
                    and np.allclose([r["u"][0], r["v"][0]], [0.2, 0.3]) and r["Ng"][0, 2] > 0)
        return cls._verified

    def run(self, origins, directions, dists, output=1, tnear=None) -> dict:
        """Closest hits of float32 rays ``origins (n, 3)``, ``directions (n, 3)``, ``tnear (n,)`` (default 0)
        to ``dists (n,)`` (tfar): a dict of ``primID`` (-1 miss), ``u``, ``v``, ``tfar``, ``Ng`` as embreex's.

        With :mod:`bakekit._meshkernels` built, its ``trace8`` fills the same packets (the same 8 consecutive
        rays each, padded alike) in C without the GIL; else the packets are filled by numpy below."""
        n = len(origins)
        kernels = compiled_kernels()
        if kernels is not None:
            f32 = np.float32
            out = {"primID": np.empty(n, np.int32), "u": np.empty(n, f32), "v": np.empty(n, f32),
                   "tfar": np.empty(n, f32), "Ng": np.empty((n, 3), f32)}
            kernels.trace8(*self.kernel_handles(), n, np.ascontiguousarray(origins, f32),
                            np.ascontiguousarray(directions, f32),
                            None if tnear is None else np.ascontiguousarray(tnear, f32),
                            np.ascontiguousarray(dists, f32), out["primID"], out["u"], out["v"], out["tfar"], out["Ng"])
            return out
        import ctypes

        lanes = self.LANES
        packets = max(1, -(-n // lanes))
        full = n // lanes
        raw = np.empty(packets * self.STRIDE * lanes + 16, dtype=np.float32)
        offset = (-raw.ctypes.data % 64) // 4
        buf = raw[offset: offset + packets * self.STRIDE * lanes].reshape(packets, self.STRIDE, lanes)
        ibuf = buf.view(np.uint32)

        def put(first: int, values: np.ndarray, fill: float) -> None:
            """Write ``values (n, k)`` into lanes of fields first..first+k (SoA), padding the last packet."""
            values = values.reshape(n, -1)
            k = values.shape[1]
            target = buf[:, first:first + k, :]
            if full:
                target[:full] = values[: full * lanes].reshape(full, lanes, k).transpose(0, 2, 1)
            if full < packets:
                tail = np.full((lanes, k), fill, dtype=np.float32)
                tail[: n - full * lanes] = values[full * lanes:]
                target[full] = tail.T

        put(0, origins, 0.0)
        if tnear is None:
            buf[:, 3] = 0.0
        else:
            put(3, tnear, 0.0)
        put(4, directions, 1.0)
        buf[:, 7] = 0.0  # time
        put(8, dists, -1.0)  # tfar; padding lanes have tfar < tnear: inactive
        ibuf[:, 9] = 0xFFFFFFFF  # mask
        ibuf[:, 10:12] = 0  # id, flags
        buf[:, 12:17] = 0.0  # Ng, u, v: Embree leaves a miss's untouched (no garbage, no NaN)
        ibuf[:, 17:] = 0xFFFFFFFF  # primID, geomID, instID...: invalid
        fn, scene = self.lib.rtcIntersect8, self.handle
        base, step = buf.ctypes.data, self.STRIDE * lanes * 4
        valid_ptr = ctypes.addressof(self._valid)
        for address in range(base, base + packets * step, step):  # ~1 us of Python a packet: keep it bare
            fn(valid_ptr, scene, address, None)

        def get(field: int) -> np.ndarray:
            return buf[:, field, :].reshape(-1)[:n]

        ng = buf[:, 12:15, :].transpose(0, 2, 1).reshape(-1, 3)[:n]
        return {"primID": ibuf[:, 17, :].reshape(-1)[:n].view(np.int32), "u": get(15), "v": get(16),
                "tfar": get(8), "Ng": ng}


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of ``(N, 3)`` arrays, summed in one fixed order, ``(a0 b0 + a1 b1) + a2 b2``
    (einsum's float64 order is its SIMD's, ``(a0 b0 + a2 b2) + a1 b1`` here, and may differ elsewhere): the
    order :mod:`bakekit._meshkernels` uses, so the two paths agree bit for bit on any machine."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


_KERNELS: list = []


def compiled_kernels():
    """:mod:`bakekit._meshkernels` (the mesh bake's compiled kernels, built from ``bakekit/_meshkernels.c`` at
    install), or None when it is not built or ``BAKEKIT_KERNELS=numpy`` asks for the numpy reference paths
    (the two give the same bits; the tests compare them). Read once per process."""
    if not _KERNELS:
        module = None
        if os.environ.get("BAKEKIT_KERNELS", "") != "numpy":
            try:
                from . import _meshkernels as module
            except ImportError:
                module = None
        _KERNELS.append(module)
    return _KERNELS[0]


@dataclass
class RayHits:
    """Closest hits of ``N`` rays.

    ``triangle (N,) int64``: the face index, -1 for a miss; ``t (N,) float64``: distance along the ray (the
    direction's units; tfar for a miss); ``bary (N, 3) float64``: weights of the face's corners 0, 1, 2 (zero
    for a miss); ``u``, ``v`` ``(N,) float32`` and ``ng (N, 3) float32``: Embree's own answer (after the last
    skip); ``skipped (N,) int64``: backface hits passed over."""

    triangle: np.ndarray
    t: np.ndarray
    bary: np.ndarray
    u: np.ndarray
    v: np.ndarray
    ng: np.ndarray
    skipped: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.triangle >= 0


def prepare_backend(backend: str | None = None) -> None:
    """Load Embree and check its packet layout now (:meth:`_EmbreePackets._layout_ok`, once per process:
    ~12 ms), not in the first :class:`RayScene`: ``bakekit mesh`` does it while HIGH is still being read
    ahead, when the main thread would only wait. Never raises: a library that fails here fails (and falls
    back) in the scene as before."""
    if _backend_choice(backend) == "embreex":
        return
    try:
        if _EmbreePackets._load() is not None:
            _EmbreePackets._layout_ok()
    except OSError:
        _EmbreePackets._lib = False


def _backend_choice(backend: str | None) -> str:
    if backend is None:
        backend = "embreex" if os.environ.get("BAKEKIT_EMBREE", "") == "embreex" else "auto"
    if backend not in BACKENDS:
        raise ValueError(f"unknown Embree backend {backend!r}; valid: {', '.join(BACKENDS)}")
    return backend


class RayScene:
    """A triangle mesh ``positions (V, 3)``, ``faces (F, 3)`` in Embree, shifted to its bounding-box centre.

    ``centre (3,) float64``: the origin of the float32 frame Embree traces in; ``magnitude``: the largest
    coordinate Embree sees; ``backend``: the Embree object (an :class:`_EmbreePackets` or embreex's
    ``EmbreeScene``); ``path``: ``"packets"`` or ``"embreex"``. ``backend=None`` means ``"auto"`` unless
    ``BAKEKIT_EMBREE=embreex``; ``"packets"`` falls back to embreex when the ctypes library is unusable.
    """

    def __init__(self, positions: np.ndarray, faces: np.ndarray, backend: str | None = None):
        self.positions = np.asarray(positions, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        if len(self.faces) == 0:
            raise MeshError("mesh has no faces")
        lo, hi = bounds(self.positions)
        self.centre = 0.5 * (lo + hi)
        shifted = np.ascontiguousarray(self.positions - self.centre, dtype=np.float32)
        self.magnitude = float(np.abs(shifted).max(initial=0.0))
        self.epsilon = 1e-6 * max(float(np.linalg.norm(hi - lo)), 1e-12)  # the smallest backface skip step
        self.backend = None
        if _backend_choice(backend) != "embreex":
            self.backend = _EmbreePackets.build(shifted, self.faces)
        self.path = "packets"
        self.kernel_handles = None  # (rtcIntersect8, scene) addresses for bakekit._meshkernels, or None
        if self.backend is not None and compiled_kernels() is not None:
            self.kernel_handles = self.backend.kernel_handles()
        if self.backend is None:  # embreex's own bindings: slower to build (a per-element copy), same hits
            from embreex import mesh_construction, rtcore_scene

            self.path = "embreex"
            self.backend = rtcore_scene.EmbreeScene(robust=True)  # watertight, as the ctypes scene
            self._mesh = mesh_construction.TriangleMesh(self.backend, shifted,
                                                        np.ascontiguousarray(self.faces, dtype=np.int32))

    def run_local(self, origins: np.ndarray, directions: np.ndarray, tfar: np.ndarray,
                  tnear: np.ndarray | None = None) -> dict:
        """One Embree query in its own frame: float32 ``origins (n, 3)`` (already minus :attr:`centre`),
        ``directions (n, 3)``, ``tfar (n,)``, ``tnear (n,)`` or None (0). Returns embreex's ``output=1`` dict
        (``primID``, ``u``, ``v``, ``tfar``, ``Ng``), chunked by :data:`CHUNK` rays. Thread-safe: the packet
        path releases the GIL inside Embree, so callers may cast bands on several threads."""
        n = len(origins)
        if n <= CHUNK:
            return self._run_local(origins, directions, tfar, tnear)
        parts = [self._run_local(origins[a:a + CHUNK], directions[a:a + CHUNK], tfar[a:a + CHUNK],
                                 None if tnear is None else tnear[a:a + CHUNK]) for a in range(0, n, CHUNK)]
        return {k: np.concatenate([p[k] for p in parts]) for k in ("primID", "u", "v", "tfar", "Ng")}

    def _run_local(self, origins, directions, tfar, tnear) -> dict:
        if self.path == "packets":
            return self.backend.run(origins, directions, tfar, output=1, tnear=tnear)
        if tnear is None or not np.any(tnear):
            r = self.backend.run(np.ascontiguousarray(origins), np.ascontiguousarray(directions),
                                 dists=np.ascontiguousarray(tfar), output=1)
            return {k: np.asarray(r[k]) for k in ("primID", "u", "v", "tfar", "Ng")}
        # embreex has no tnear: start the ray at tnear (float64) and run it for tfar - tnear
        near = tnear.astype(np.float64)
        start = (origins.astype(np.float64) + near[:, None] * directions.astype(np.float64)).astype(np.float32)
        length = (tfar.astype(np.float64) - near).astype(np.float32)
        live = length >= 0
        r = self.backend.run(start, np.ascontiguousarray(directions), dists=np.maximum(length, 0), output=1)
        prim = np.where(live, np.asarray(r["primID"]), -1).astype(np.int32)
        t = np.where(prim >= 0, np.asarray(r["tfar"], dtype=np.float64) + near, tfar).astype(np.float32)
        return {"primID": prim, "u": np.asarray(r["u"]), "v": np.asarray(r["v"]), "tfar": t, "Ng": np.asarray(r["Ng"])}

    def cast(self, origins: np.ndarray, directions: np.ndarray, tfar=1e37, tnear=None,
             backfaces: str = "accept", refine: bool = False) -> RayHits:
        """Closest hits of rays ``origins + t directions``, ``tnear <= t <= tfar``.

        ``origins``: ``(N, 3)`` or one ``(3,)``; ``directions``: ``(N, 3)`` (float64; unit when ``backfaces``
        is ``"skip"``); ``tfar``, ``tnear``: scalars or ``(N,)`` (tnear default 0). ``backfaces="skip"``: a hit
        whose face is turned away from the ray (``Ng . d > 0``) is passed over, the ray continuing from
        :meth:`_skip_step` past it, up to :data:`MAX_BACKFACE_SKIPS` times (then a miss); counted in
        ``skipped``. ``refine``: t and barycentrics of hits recomputed in float64 (:func:`refine_hits`), else
        Embree's float32 ones.
        """
        if backfaces not in ("accept", "skip"):
            raise ValueError(f"unknown backface policy {backfaces!r}; valid: accept, skip")
        directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        n = len(directions)
        origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), (n, 3))
        lengths = np.broadcast_to(np.asarray(tfar, dtype=np.float64), (n,))
        near = None if tnear is None else np.broadcast_to(np.asarray(tnear, dtype=np.float64), (n,))
        d = directions.astype(np.float32)
        local = origins - self.centre  # Embree's frame (float64 here, rounded once below)
        result = self.run_local(local.astype(np.float32), d, lengths.astype(np.float32),
                                None if near is None else near.astype(np.float32))
        triangle = result["primID"].astype(np.int64)
        u, v = np.array(result["u"], dtype=np.float32), np.array(result["v"], dtype=np.float32)
        t = result["tfar"].astype(np.float64)
        ng = np.array(result["Ng"], dtype=np.float32)  # a copy: updated after each skip
        skipped = np.zeros(n, dtype=np.int64)
        if backfaces == "skip":
            back = (triangle >= 0) & (dot3(ng, d) > 0)
            eps32 = float(np.finfo(np.float32).eps)
            for attempt in range(MAX_BACKFACE_SKIPS + 1):
                if not back.any():
                    break
                idx = np.flatnonzero(back)
                if attempt == MAX_BACKFACE_SKIPS:
                    triangle[idx] = -1  # still a backface after the last skip: a miss
                    break
                skipped[idx] += 1
                # float32 ulps of the largest coordinate either cast of a ray sees, in Embree's frame
                ulp = np.maximum(self.magnitude, np.abs(local[idx]).max(axis=1)) * eps32
                travelled = t[idx] + self._skip_step(ng[idx], d[idx], ulp)
                remaining = lengths[idx] - travelled
                start = local[idx] + travelled[:, None] * directions[idx]
                again = self.run_local(start.astype(np.float32), d[idx],
                                       np.maximum(remaining, 0.0).astype(np.float32))
                triangle[idx] = np.where(remaining > 0, again["primID"], -1)
                u[idx] = again["u"]
                v[idx] = again["v"]
                t[idx] = travelled + again["tfar"]
                ng[idx] = again["Ng"]
                back = np.zeros(n, dtype=bool)
                back[idx] = (triangle[idx] >= 0) & (dot3(again["Ng"], d[idx]) > 0)
        u64 = u.astype(np.float64)
        v64 = v.astype(np.float64)
        bary = np.column_stack([1.0 - u64 - v64, u64, v64])
        if refine:
            bary = np.zeros((n, 3))
            hit = np.flatnonzero(triangle >= 0)
            if len(hit):
                bary[hit], t[hit] = refine_hits(self.positions, self.faces[triangle[hit]], origins[hit],
                                                directions[hit])
        return RayHits(triangle, t, bary, u, v, ng, skipped)

    def _skip_step(self, ng: np.ndarray, d: np.ndarray, ulp: np.ndarray) -> np.ndarray:
        """How far past a skipped backface ``(K,)`` the ray restarts: ``SKIP_ULPS`` float32 ulps ``ulp (K,)`` of
        the largest coordinate in Embree's frame *across the face's plane* (along the ray that is
        ``/ cos``, ``cos = |Ng . d| / |Ng|``), and at least ``1e-6 x`` the mesh's diagonal. The restart point's
        rounding to float32 (half an ulp per coordinate) and Embree's error in t (a few ulps) are far
        below that, so the next cast cannot re-hit the face it skipped."""
        ng = ng.astype(np.float64)
        cos = np.abs(dot3(ng, d.astype(np.float64))) / np.maximum(np.sqrt(dot3(ng, ng)), 1e-300)
        return np.maximum(self.epsilon, SKIP_ULPS * ulp / np.maximum(cos, 1e-3))

    def occluded(self, origins: np.ndarray, directions: np.ndarray, tfar=1e37) -> np.ndarray:
        """Whether each ray ``(N, 3)`` hits anything within ``tfar``: ``(N,) bool``."""
        return self.cast(origins, directions, tfar).triangle >= 0


def refine_hits(positions, tri, origins, directions):
    """Moller-Trumbore in float64 for known hits: barycentrics ``(K, 3)`` and distances ``(K,)``.

    ``positions (V, 3)``, ``tri (K, 3)`` the hit faces' corners, ``origins``, ``directions (K, 3)``. A
    degenerate (zero-area) triangle Embree reported gets weights (1/3, 1/3, 1/3); weights are clipped to
    the triangle so a hit on an edge never extrapolates.
    """
    a = positions[tri[:, 0]]
    e1 = positions[tri[:, 1]] - a
    e2 = positions[tri[:, 2]] - a
    pvec = np.cross(directions, e2)
    det = np.sum(e1 * pvec, axis=1)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = origins - a
    u = np.sum(tvec * pvec, axis=1) * inv
    qvec = np.cross(tvec, e1)
    v = np.sum(directions * qvec, axis=1) * inv
    t = np.sum(e2 * qvec, axis=1) * inv
    u = np.where(ok, u, 1.0 / 3.0)
    v = np.where(ok, v, 1.0 / 3.0)
    b = np.stack([1.0 - u - v, u, v], axis=1)
    np.clip(b, 0.0, 1.0, out=b)
    b /= b.sum(axis=1, keepdims=True)
    return b, t


def interpolate(attribute: np.ndarray, faces: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Barycentric interpolation of a per-vertex ``attribute (V, K)`` at hits ``face (N,)``, ``bary (N, 3)``."""
    corners = faces[face]  # (N, 3)
    attr = np.asarray(attribute)
    return (
        attr[corners[:, 0]] * bary[:, 0:1] + attr[corners[:, 1]] * bary[:, 1:2] + attr[corners[:, 2]] * bary[:, 2:3]
    )
