"""Parametric surfaces with analytic ``p, p_u, p_v, n, n_u, n_v`` over texture coordinates (u, v) in [0, 1]^2.

Every derivative is with respect to the *texture* coordinates u and v (not the angles), because that is
what a bump ``d(u, v)`` is differentiated by. World axes are OpenGL's: y up; a surface seen from +z has
u growing to the right and v growing up, so its texture is not mirrored. ``n = p_u x p_v / |p_u x p_v|``
points outward. With phi = 2 pi u:

==========  ===================================================  ==========================  =====================================
surface     p(u, v)                                              domain, parameters          singular / seams
==========  ===================================================  ==========================  =====================================
plane       ((u - 1/2) W, (v - 1/2) H, 0)                        W = --width, H = --height   none; n = +z
sphere      R (cos t sin phi, sin t, cos t cos phi),             R = --radius                poles v = 0, 1 (t = -+pi/2): p_u = 0;
            t = pi (v - 1/2)                                                                 seam u = 0 ~ 1
cylinder    (R sin phi, (v - 1/2) L, R cos phi)                  R = --radius, L = --length  seam u = 0 ~ 1; open ends (no caps)
torus       ((R + r cos t) sin phi, r sin t, (R + r cos t) cos   R = --major-radius,         seams u = 0 ~ 1 and v = 0 ~ 1;
            phi), t = 2 pi v (v = 0 on the outer equator)        r = --minor-radius, r < R   regular (r < R enforced)
==========  ===================================================  ==========================  =====================================

All four parametrisations are orthogonal and follow the lines of curvature, so in the tangent frame
``T = p_u / |p_u|``, ``B = n x T``, ``N = n`` (CONVENTIONS.md §2, OpenGL Y+) the derivatives are diagonal::

    p_u = a T,   p_v = b B,   n_u = alpha T,   n_v = beta B

with the coefficients of :meth:`Surface.coefficients` (:data:`SURFACE_TABLE` lists them). This is what
lets :mod:`bakekit.bump` compute the exact perturbed normal per texel with a handful of products.

**Pole fallback frame (sphere).** At v = 0 and v = 1, p_u = 0 and ``p_u / |p_u|`` is undefined. bakekit's
T is ``(cos phi, 0, -sin phi)`` everywhere, which is ``p_u / |p_u|`` wherever p_u != 0 and its limit along
the meridian u at the pole; B = n x T = ``p_v / |p_v|`` likewise. The frame is therefore finite and
continuous in v up to and including the pole rows, and along a pole row it turns with u, as the meridians
do. A texel centre never lies on a pole (v = 1 - (r + 1/2)/H), but tessellation vertices do.

Arrays: methods take ``u``, ``v`` of any broadcastable shapes (``(1, W)`` and ``(H, 1)`` for a texture)
and any float dtype (``float64``; ``longdouble`` for high-precision checks) and return the broadcast
shape plus ``(3,)`` for vectors.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import OptionError
from .limits import MAX_SURFACE_QUADS, check_surface_quads  # noqa: F401 - one cap for every surface

_PI_TEXT = "3.14159265358979323846264338327950288"


def _pi(dtype) -> np.floating:
    return np.dtype(dtype).type(_PI_TEXT)


@dataclass
class SurfacePoint:
    """A surface and its first derivatives at (u, v): each field ``(..., 3)`` in the input's float dtype.

    ``p``: position; ``p_u``, ``p_v``: partial derivatives; ``n``: unit outward normal; ``n_u``, ``n_v``: its
    partial derivatives.
    """

    p: np.ndarray
    p_u: np.ndarray
    p_v: np.ndarray
    n: np.ndarray
    n_u: np.ndarray
    n_v: np.ndarray


@dataclass
class Coefficients:
    """``p_u = a T``, ``p_v = b B``, ``n_u = alpha T``, ``n_v = beta B`` (broadcastable arrays, not vectors).

    ``a = |p_u| >= 0``, ``b = |p_v| > 0``; ``alpha``, ``beta`` are the principal curvatures times a and b
    (positive for the convex directions of the outward normal).
    """

    a: np.ndarray
    b: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray


def _vec(x, y, z, shape) -> np.ndarray:
    x, y, z = np.broadcast_arrays(x, y, z)
    out = np.empty(np.broadcast_shapes(shape, x.shape) + (3,), dtype=np.result_type(x, y, z))
    out[..., 0], out[..., 1], out[..., 2] = x, y, z
    return out


def _uv(u, v):
    u = np.asarray(u)
    v = np.asarray(v)
    dtype = np.result_type(u, v, np.float64)
    return u.astype(dtype, copy=False), v.astype(dtype, copy=False), np.broadcast_shapes(u.shape, v.shape)


def _positive(value, option: str) -> float:
    x = float(value)
    if not np.isfinite(x) or x <= 0:
        raise OptionError(f"must be a finite number greater than 0, not {value!r}", option)
    return x


class Surface:
    """A parametric surface over texture (u, v) in [0, 1]^2. Subclasses define the formulas."""

    name = "surface"
    PARAMS: dict[str, tuple[str, float]] = {}  # parameter -> (option name, default)
    periodic_u = False
    periodic_v = False
    pole_rows: tuple[float, ...] = ()  # values of v where p_u = 0

    def __init__(self, **params):
        for key, value in params.items():
            setattr(self, key, value)

    @property
    def params(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in self.PARAMS}

    @property
    def scale(self) -> float:
        """A length typical of the surface (for relative tolerances)."""
        return max(self.params.values())

    # -- the formulas (subclasses) -------------------------------------------------------------------
    def evaluate(self, u, v) -> SurfacePoint:
        """``p, p_u, p_v, n, n_u, n_v`` at (u, v), each ``(..., 3)``."""
        raise NotImplementedError

    def frame_vectors(self, u, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tangent frame ``(T, B, N)``, each ``(..., 3)`` unit, with the pole fallback (module docstring)."""
        raise NotImplementedError

    def coefficients(self, u, v) -> Coefficients:
        """``a, b, alpha, beta`` with ``p_u = a T``, ``p_v = b B``, ``n_u = alpha T``, ``n_v = beta B``."""
        raise NotImplementedError

    # -- derived -------------------------------------------------------------------------------------
    def tessellate(self, nu: int, nv: int) -> dict[str, np.ndarray]:
        """A triangle mesh of the surface on an ``nu x nv`` grid of quads, matching the baked frame.

        Vertices sit at ``u = i / nu``, ``v = j / nv`` (``(nu + 1) (nv + 1)`` of them: the seam column
        u = 1 duplicates u = 0, and row v = 1 duplicates v = 0 on the torus, so UVs are continuous per
        vertex). Returns ``positions (V, 3)``, ``faces (F, 3) int64`` (counter-clockwise seen from outside),
        ``normals (V, 3)`` (the analytic n), ``uvs (V, 2)`` (OpenGL v-up, CONVENTIONS.md §1) and
        ``tangents (V, 4)``: xyz = T of :meth:`frame_vectors` and w = +1, since B = n x T. A consumer that
        rebuilds ``B = w cross(N, T)`` decodes the map exactly as it was baked at every vertex. Triangles
        that collapse at a pole (two corners at one position) are left out.
        """
        nu, nv = int(nu), int(nv)
        if nu < 1 or nv < 1:
            raise OptionError(f"needs at least 1 x 1 quads, not {nu} x {nv}", "tessellation")
        if self.periodic_u and nu < 3 or self.periodic_v and nv < 3:
            raise OptionError(f"a closed {self.name} needs at least 3 quads around, not {nu} x {nv}",
                              "tessellation")
        check_surface_quads(nu * nv, f"{nu}x{nv}")
        us = np.arange(nu + 1, dtype=np.float64) / nu
        vs = np.arange(nv + 1, dtype=np.float64) / nv
        u = np.broadcast_to(us[None, :], (nv + 1, nu + 1)).reshape(-1)
        v = np.broadcast_to(vs[:, None], (nv + 1, nu + 1)).reshape(-1)
        point = self.evaluate(u, v)
        t_vec, _, n_vec = self.frame_vectors(u, v)
        idx = np.arange((nv + 1) * (nu + 1), dtype=np.int64).reshape(nv + 1, nu + 1)
        a = idx[:-1, :-1]   # (u_i, v_j)
        b = idx[:-1, 1:]    # (u_i+1, v_j)
        c = idx[1:, 1:]     # (u_i+1, v_j+1)
        d = idx[1:, :-1]    # (u_i, v_j+1)
        lower = np.stack([a, b, c], axis=-1)
        upper = np.stack([a, c, d], axis=-1)
        keep_lower = np.ones(a.shape, dtype=bool)
        keep_upper = np.ones(a.shape, dtype=bool)
        if 0.0 in self.pole_rows:
            keep_lower[0, :] = False   # a and b coincide at v = 0
        if 1.0 in self.pole_rows:
            keep_upper[-1, :] = False  # c and d coincide at v = 1
        # two triangles per quad, quad after quad, so neighbours stay near each other in the index buffer
        faces = np.stack([lower, upper], axis=2)[np.stack([keep_lower, keep_upper], axis=2)]
        tangents = np.concatenate([t_vec, np.ones((t_vec.shape[0], 1))], axis=1)
        return {
            "positions": point.p,
            "faces": faces,
            "normals": n_vec,
            "uvs": np.stack([u, v], axis=1),
            "tangents": tangents,
        }

    def describe(self) -> str:
        return f"{self.name}(" + ", ".join(f"{k}={v:g}" for k, v in self.params.items()) + ")"


class Plane(Surface):
    name = "plane"
    PARAMS = {"width": ("width", 1.0), "height": ("height", 1.0)}

    def __init__(self, width=1.0, height=1.0):
        super().__init__(width=_positive(width, "width"), height=_positive(height, "height"))

    def evaluate(self, u, v):
        u, v, shape = _uv(u, v)
        zero = np.zeros(shape, dtype=u.dtype)
        w, h = u.dtype.type(self.width), u.dtype.type(self.height)
        half = u.dtype.type(0.5)
        p = _vec((u - half) * w, (v - half) * h, zero, shape)
        return SurfacePoint(p, _vec(w, zero, zero, shape), _vec(zero, h, zero, shape), _vec(zero, zero, 1, shape),
                            _vec(zero, zero, zero, shape), _vec(zero, zero, zero, shape))

    def frame_vectors(self, u, v):
        u, v, shape = _uv(u, v)
        zero = np.zeros(shape, dtype=u.dtype)
        return _vec(1, zero, zero, shape), _vec(zero, 1, zero, shape), _vec(zero, zero, 1, shape)

    def coefficients(self, u, v):
        u, v, _ = _uv(u, v)
        t = u.dtype.type
        return Coefficients(t(self.width), t(self.height), t(0.0), t(0.0))


class _AngularSurface(Surface):
    """A surface of longitude phi = 2 pi u and an angle t from ``_angles``, framed T = (cos phi, 0, -sin phi),
    B = (-sin t sin phi, cos t, -sin t cos phi), N = (cos t sin phi, sin t, cos t cos phi): sphere and torus."""

    def frame_vectors(self, u, v):
        u, v, shape, pi, cp, sp, ct, st = self._angles(u, v)
        zero = np.zeros(shape, dtype=u.dtype)
        return (_vec(cp, zero, -sp, shape), _vec(-st * sp, ct, -st * cp, shape), _vec(ct * sp, st, ct * cp, shape))


class Sphere(_AngularSurface):
    name = "sphere"
    PARAMS = {"radius": ("radius", 1.0)}
    periodic_u = True
    pole_rows = (0.0, 1.0)

    def __init__(self, radius=1.0):
        super().__init__(radius=_positive(radius, "radius"))

    def _angles(self, u, v):
        u, v, shape = _uv(u, v)
        pi = _pi(u.dtype)
        phi = 2 * pi * u
        theta = pi * (v - u.dtype.type(0.5))
        return u, v, shape, pi, np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)

    def evaluate(self, u, v):
        u, v, shape, pi, cp, sp, ct, st = self._angles(u, v)
        r = u.dtype.type(self.radius)
        zero = np.zeros(shape, dtype=u.dtype)
        n = _vec(ct * sp, st, ct * cp, shape)
        n_u = _vec(2 * pi * ct * cp, zero, -2 * pi * ct * sp, shape)   # d n / du = p_u / R
        n_v = _vec(-pi * st * sp, pi * ct, -pi * st * cp, shape)         # d n / dv = p_v / R
        return SurfacePoint(r * n, r * n_u, r * n_v, n, n_u, n_v)

    def coefficients(self, u, v):
        u, v, shape, pi, cp, sp, ct, st = self._angles(u, v)
        r = u.dtype.type(self.radius)
        return Coefficients(2 * pi * r * ct, pi * r, 2 * pi * ct, pi + 0 * ct)


class Cylinder(Surface):
    name = "cylinder"
    PARAMS = {"radius": ("radius", 1.0), "length": ("length", 2.0)}
    periodic_u = True

    def __init__(self, radius=1.0, length=2.0):
        super().__init__(radius=_positive(radius, "radius"), length=_positive(length, "length"))

    def evaluate(self, u, v):
        u, v, shape = _uv(u, v)
        t = u.dtype.type
        pi = _pi(u.dtype)
        phi = 2 * pi * u
        cp, sp = np.cos(phi), np.sin(phi)
        r, length = t(self.radius), t(self.length)
        zero = np.zeros(shape, dtype=u.dtype)
        p = _vec(r * sp, (v - t(0.5)) * length, r * cp, shape)
        n = _vec(sp, zero, cp, shape)
        n_u = _vec(2 * pi * cp, zero, -2 * pi * sp, shape)
        return SurfacePoint(p, r * n_u, _vec(zero, length, zero, shape), n, n_u, _vec(zero, zero, zero, shape))

    def frame_vectors(self, u, v):
        u, v, shape = _uv(u, v)
        phi = 2 * _pi(u.dtype) * u
        cp, sp = np.cos(phi), np.sin(phi)
        zero = np.zeros(shape, dtype=u.dtype)
        return _vec(cp, zero, -sp, shape), _vec(zero, 1, zero, shape), _vec(sp, zero, cp, shape)

    def coefficients(self, u, v):
        u, v, _ = _uv(u, v)
        t = u.dtype.type
        pi = _pi(u.dtype)
        return Coefficients(2 * pi * t(self.radius), t(self.length), 2 * pi, t(0.0))


class Torus(_AngularSurface):
    name = "torus"
    PARAMS = {"major_radius": ("major_radius", 1.0), "minor_radius": ("minor_radius", 0.25)}
    periodic_u = True
    periodic_v = True

    def __init__(self, major_radius=1.0, minor_radius=0.25):
        major = _positive(major_radius, "major_radius")
        minor = _positive(minor_radius, "minor_radius")
        if not minor < major:
            raise OptionError(f"must be less than `major_radius` ({major:g}) for a torus without a "
                              f"self-intersection, not {minor:g}", "minor_radius")
        super().__init__(major_radius=major, minor_radius=minor)

    def _angles(self, u, v):
        u, v, shape = _uv(u, v)
        pi = _pi(u.dtype)
        phi = 2 * pi * u
        theta = 2 * pi * v
        return u, v, shape, pi, np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)

    def evaluate(self, u, v):
        u, v, shape, pi, cp, sp, ct, st = self._angles(u, v)
        big, small = u.dtype.type(self.major_radius), u.dtype.type(self.minor_radius)
        ring = big + small * ct
        zero = np.zeros(shape, dtype=u.dtype)
        p = _vec(ring * sp, small * st, ring * cp, shape)
        p_u = _vec(2 * pi * ring * cp, zero, -2 * pi * ring * sp, shape)
        b_vec = _vec(-st * sp, ct, -st * cp, shape)
        n = _vec(ct * sp, st, ct * cp, shape)
        n_u = _vec(2 * pi * ct * cp, zero, -2 * pi * ct * sp, shape)
        return SurfacePoint(p, p_u, 2 * pi * small * b_vec, n, n_u, 2 * pi * b_vec)

    def coefficients(self, u, v):
        u, v, shape, pi, cp, sp, ct, st = self._angles(u, v)
        big, small = u.dtype.type(self.major_radius), u.dtype.type(self.minor_radius)
        return Coefficients(2 * pi * (big + small * ct), 2 * pi * small + 0 * ct, 2 * pi * ct, 2 * pi + 0 * ct)


SURFACES: dict[str, type[Surface]] = {"plane": Plane, "sphere": Sphere, "cylinder": Cylinder, "torus": Torus}
"""Registry: surface name -> class. Use :func:`make_surface`."""

SURFACE_TABLE: tuple[dict[str, str], ...] = (
    {"surface": "plane", "p": "((u - 1/2) W, (v - 1/2) H, 0)", "domain": "W = --width, H = --height (1, 1)",
     "coefficients": "a = W, b = H, alpha = beta = 0", "singular": "none"},
    {"surface": "sphere", "p": "R (cos t sin phi, sin t, cos t cos phi), phi = 2 pi u, t = pi (v - 1/2)",
     "domain": "R = --radius (1)", "coefficients": "a = 2 pi R cos t, b = pi R, alpha = 2 pi cos t, beta = pi",
     "singular": "poles v = 0, 1 (p_u = 0; fallback T = (cos phi, 0, -sin phi)); seam u = 0 ~ 1"},
    {"surface": "cylinder", "p": "(R sin phi, (v - 1/2) L, R cos phi), phi = 2 pi u",
     "domain": "R = --radius (1), L = --length (2)", "coefficients": "a = 2 pi R, b = L, alpha = 2 pi, beta = 0",
     "singular": "none; seam u = 0 ~ 1; open ends"},
    {"surface": "torus", "p": "((R + r cos t) sin phi, r sin t, (R + r cos t) cos phi), phi = 2 pi u, t = 2 pi v",
     "domain": "R = --major-radius (1), r = --minor-radius (0.25), 0 < r < R",
     "coefficients": "a = 2 pi (R + r cos t), b = 2 pi r, alpha = 2 pi cos t, beta = 2 pi",
     "singular": "none; seams u = 0 ~ 1, v = 0 ~ 1"},
)
"""The table of the module docstring as data (formulas, domain, frame coefficients, singularities)."""


def make_surface(name: str, **params) -> Surface:
    """A surface by name with its parameters (``None`` takes the default).

    Unknown names and parameters that do not apply are :class:`OptionError` (``--surface`` or the option).
    """
    if name not in SURFACES:
        raise OptionError(f"unknown surface {name!r}; valid: {', '.join(SURFACES)}", "surface")
    cls = SURFACES[name]
    given = {k: v for k, v in params.items() if v is not None}
    for key in given:
        if key not in cls.PARAMS:
            valid = ", ".join(f"`{opt}`" for opt, _ in cls.PARAMS.values())
            raise OptionError(f"does not apply to the {name} (its parameters: {valid})", key)
    return cls(**given)


__all__ = ["Coefficients", "SURFACES", "SURFACE_TABLE", "Surface", "SurfacePoint", "make_surface",
           "Plane", "Sphere", "Cylinder", "Torus"]
