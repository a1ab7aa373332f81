"""Perturbed normals of a bump ``d(u, v)`` on a parametric surface, and the ``bakekit bump`` bake.

The seed's construction: displace the surface along its unit normal, ``p' = p + d n``; shade with the
normal of the displaced surface ``n' = p'_u x p'_v`` where::

    p'_u = p_u + d_u n + d n_u,      p'_v = p_v + d_v n + d n_v        (model "exact")
    p'_u = p_u + d_u n,              p'_v = p_v + d_v n                (model "blinn": drops d n_u, d n_v)

Every surface in :mod:`bakekit.surfaces` is parametrised along its lines of curvature, so in the tangent
frame ``T = p_u/|p_u|, B = n x T, N = n`` (CONVENTIONS.md §2, OpenGL Y+) we have ``p_u = a T``,
``p_v = b B``, ``n_u = alpha T``, ``n_v = beta B``; with ``A = a + d alpha`` and ``Bv = b + d beta`` the cross
product is exactly::

    n' = p'_u x p'_v = (-d_u Bv) T + (-A d_v) B + (A Bv) N               (blinn: A = a, Bv = b)

which :func:`perturbed_normals` evaluates per texel (no approximation: it is the cross product written out;
:func:`perturbed_normals_vector` does the cross product of the 3-vectors, for checks). On the plane this is
``n' ~ (-d_u / W, -d_v / H, 1)``.

Defined behaviour where the construction fails:

* **Poles** (sphere, v = 0, 1): ``p_u = 0`` there; the frame uses the limit ``T = (cos 2 pi u, 0, -sin 2 pi u)``
  (see :mod:`bakekit.surfaces`). Texel centres never sit on a pole, so the formula above is finite in every
  texel. Where it vanishes (``a = 0`` exactly, at tessellation vertices or user samples, with ``d_u = 0``)
  the normal is the meridian limit ``normalize(0, -d_v, Bv)``, and ``(0, 0, 1)`` if that vanishes too. A
  bump that varies with u at a pole tears the displaced sphere there: the normals of the pole rows then
  tilt towards ±T, which is the geometry, and :func:`bake_bump` warns.
* **Folds**: where the displaced surface folds over or collapses, ``n' . n <= 0``; bakekit counts a texel
  as folded when ``A Bv <= FOLD_EPS a b`` (the displaced surface's area, relative to the base surface's,
  is at most 1e-6 or reversed) and applies ``--on-fold`` (:data:`FOLD_POLICIES`): ``clamp`` (default:
  ``z = max(z, 0)``, renormalised, so the normal lies on the horizon; continuous), ``mirror`` (``z = |z|``,
  reflected into the upper hemisphere; continuous), ``keep`` (the geometric normal, z < 0 allowed) or
  ``error`` (refuse the bake). The count and the first fold's (u, v) are in the summary and on stderr.
  The blinn model never folds (its ``z = a b > 0``).
* **Non-finite bumps**: an expression that is NaN or infinite anywhere (``log(0)``, ``sqrt(-1)``) is an
  :class:`~bakekit.expr.ExpressionDomainError` naming the (u, v); a bump image with NaN heights is an
  :class:`~bakekit.errors.InputError` naming the file.

Bump images (``--bump-map``): :class:`BumpMap` samples ``d = scale * h`` bilinearly between texel centres
(CONVENTIONS.md §1); its derivatives are the bilinear interpolation of central differences at the image's
own texel spacing (exactly the central difference of the interpolant over one source texel). Edges wrap
where the surface is periodic (u on sphere, cylinder and torus, v on the torus) and clamp elsewhere.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import expr as expr_module
from .conventions import texel_centre_axes, texel_centres
from .encode import angular_error_deg
from .errors import BakeError, InputError, OptionError
from .progress import ProgressFn, report
from .parallel import map_blocks
from .sampling import sample_image
from .surfaces import Surface

MODELS = ("exact", "blinn", "auto")
SPACES = ("tangent", "object")
FOLD_POLICIES = ("clamp", "mirror", "keep", "error")
FOLD_EPS = 1e-6
"""A texel is folded when the displaced surface's area ratio ``A Bv / (a b)`` is at most this."""
DEFAULT_TOLERANCE_DEG = 0.1
BLOCK_ROWS = 64


# ---------------------------------------------------------------------------------------------------
# Bump sources
# ---------------------------------------------------------------------------------------------------
class BumpMap:
    """A bump given as a height image: ``d(u, v) = scale * h(u, v)``, bilinear between texel centres.

    ``heights``: ``(H, W)`` finite floats, row 0 the top of the image (v = 1 side, CONVENTIONS.md §1).
    ``wrap_u`` / ``wrap_v``: periodic edges (else clamp-to-edge). :meth:`evaluate` returns
    ``(d, d_u, d_v)``; the derivatives are bilinearly interpolated central differences over one texel
    (``d_u = scale * (h[c+1] - h[c-1]) * W / 2``; ``d_v`` towards row 0), so they equal the plain central
    difference at texel centres and vary continuously between them.
    """

    def __init__(self, heights: np.ndarray, scale: float = 1.0, wrap_u: bool = False, wrap_v: bool = False,
                 source: str = "bump map"):
        h = np.asarray(heights, dtype=np.float64)
        if h.ndim != 2 or h.size == 0:
            raise InputError(f"{source}: a bump map is a non-empty (H, W) image, not shape {h.shape}")
        if not np.isfinite(h).all():
            bad = np.argwhere(~np.isfinite(h))[0]
            raise InputError(f"{source}: height is not finite at row {bad[0]}, column {bad[1]}")
        self.source = source
        self.scale = float(scale)
        self.wrap_u, self.wrap_v = bool(wrap_u), bool(wrap_v)
        rows, cols = h.shape
        pad_mode_x = "wrap" if wrap_u else "edge"
        pad_mode_y = "wrap" if wrap_v else "edge"
        px = np.pad(h, ((0, 0), (1, 1)), mode=pad_mode_x)
        py = np.pad(h, ((1, 1), (0, 0)), mode=pad_mode_y)
        self.h = h * self.scale
        self.h_u = (px[:, 2:] - px[:, :-2]) * (0.5 * cols * self.scale)   # d/du, u = (c + 0.5)/W
        self.h_v = (py[:-2, :] - py[2:, :]) * (0.5 * rows * self.scale)   # d/dv, v grows towards row 0
        self._stack = np.stack([self.h, self.h_u, self.h_v], axis=-1)  # (H, W, 3) float64, one lookup for all

    @property
    def depends_on(self) -> frozenset[str]:
        return frozenset({"u", "v"})

    def evaluate(self, u, v, check: bool = True):
        """``(d, d_u, d_v)`` at ``(u, v)`` (broadcastable), each of their broadcast shape, float64."""
        u = np.asarray(u, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        shape = np.broadcast_shapes(u.shape, v.shape)
        rows, cols = self.h.shape
        # continuous column u W and row (1 - v) H: texel centres at (c + 0.5, r + 0.5)
        out = sample_image(self._stack, u * cols, (1.0 - v) * rows, "bilinear",
                           ("wrap" if self.wrap_u else "clamp", "wrap" if self.wrap_v else "clamp"))
        out = out.reshape(shape + (3,))
        return out[..., 0], out[..., 1], out[..., 2]


def as_bump(bump, option: str = "bump"):
    """A bump source from an expression text, a :class:`~bakekit.expr.BumpExpression` or a :class:`BumpMap`."""
    if isinstance(bump, str):
        return expr_module.parse(bump, option)
    if hasattr(bump, "evaluate"):
        return bump
    raise OptionError(f"expected an expression or a bump map, not {type(bump).__name__}", option)


# ---------------------------------------------------------------------------------------------------
# Perturbed normals
# ---------------------------------------------------------------------------------------------------
def _check_model(model: str) -> str:
    if model not in ("exact", "blinn"):
        raise OptionError(f"unknown model {model!r}; valid: exact, blinn (and auto for a bake)", "model")
    return model


def perturbed_components(coefficients, d, d_u, d_v, model: str = "exact"):
    """Unnormalised tangent-frame components ``(x, y, z)`` of ``n' = p'_u x p'_v`` and the area ratio.

    ``coefficients``: :class:`~bakekit.surfaces.Coefficients`; ``d, d_u, d_v``: broadcastable arrays.
    Returns ``(x, y, z, area_ratio, Bv)`` with ``x = -d_u Bv``, ``y = -A d_v``, ``z = A Bv``,
    ``area_ratio = A Bv / (a b)`` (1 where ``a b = 0``, at a pole) and ``Bv = b + d beta``.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _components(coefficients, d, d_u, d_v, _check_model(model))


def _components(coefficients, d, d_u, d_v, model):
    a, b, alpha, beta = coefficients.a, coefficients.b, coefficients.alpha, coefficients.beta
    if model == "exact":
        big_a = a + d * alpha
        big_b = b + d * beta
    else:
        big_a = a + 0 * d
        big_b = b + 0 * d
    x = -d_u * big_b
    y = -big_a * d_v
    z = big_a * big_b
    ab = a * b
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(ab > 0, z / np.where(ab > 0, ab, 1.0), 1.0)
    return x, y, z, ratio, big_b


def _normalise_components(x, y, z, d_v, big_b):
    """Unit ``(..., 3)`` from components; the pole fallback ``normalize(0, -d_v, Bv)``, then ``(0, 0, 1)``."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _normalised(x, y, z, d_v, big_b)


def _normalised(x, y, z, d_v, big_b):
    x, y, z = np.broadcast_arrays(x, y, z)
    out = np.empty(x.shape + (3,), dtype=np.result_type(x, np.float64))
    with np.errstate(over="ignore", invalid="ignore"):
        length = np.sqrt(x * x + y * y + z * z)
    overflow = ~np.isfinite(length)
    if overflow.any():
        # components beyond 1e154 overflow the squares: rescale those texels by their largest component
        m = np.maximum(np.maximum(np.abs(x), np.abs(y)), np.abs(z))
        m = np.where(overflow & np.isfinite(m) & (m > 0), m, 1.0)
        x, y, z = x / m, y / m, z / m
        length = np.sqrt(x * x + y * y + z * z)
    ok = length > 0
    safe = np.where(ok, length, 1.0)
    out[..., 0] = x / safe
    out[..., 1] = y / safe
    out[..., 2] = z / safe
    if not ok.all():
        fy = np.broadcast_to(-d_v, x.shape)
        fz = np.broadcast_to(big_b, x.shape)
        flen = np.sqrt(fy * fy + fz * fz)
        fok = flen > 0
        fsafe = np.where(fok, flen, 1.0)
        fallback = np.stack([np.zeros(x.shape), np.where(fok, fy / fsafe, 0.0), np.where(fok, fz / fsafe, 1.0)],
                            axis=-1)
        out = np.where(ok[..., None], out, fallback)
    return out


def perturbed_normals(surface: Surface, bump, u, v, model: str = "exact", space: str = "tangent") -> np.ndarray:
    """Unit perturbed normals ``(..., 3) float64`` of ``bump`` on ``surface`` at (u, v), folds kept as they are.

    ``bump``: expression text, :class:`~bakekit.expr.BumpExpression` or :class:`BumpMap`. ``u``, ``v``:
    broadcastable arrays in [0, 1]. ``space``: ``"tangent"`` (components along T, B, N; OpenGL Y+) or
    ``"object"`` (world xyz). ``model``: ``"exact"`` or ``"blinn"``.
    """
    bump = as_bump(bump)
    d, d_u, d_v = bump.evaluate(u, v)
    x, y, z, _, big_b = perturbed_components(surface.coefficients(u, v), d, d_u, d_v, model)
    n_ts = _normalise_components(x, y, z, d_v, big_b)
    return to_space(surface, u, v, n_ts, space)


def to_space(surface: Surface, u, v, n_ts: np.ndarray, space: str) -> np.ndarray:
    """Tangent-frame normals ``(..., 3)`` as they are (``"tangent"``) or in world xyz (``"object"``)."""
    if space == "tangent":
        return n_ts
    if space != "object":
        raise OptionError(f"unknown space {space!r}; valid: {', '.join(SPACES)}", "space")
    t_vec, b_vec, n_vec = surface.frame_vectors(u, v)
    return n_ts[..., 0:1] * t_vec + n_ts[..., 1:2] * b_vec + n_ts[..., 2:3] * n_vec


def perturbed_normals_vector(surface: Surface, d, d_u, d_v, u, v, model: str = "exact") -> tuple[np.ndarray, np.ndarray]:
    """The seed's formula with 3-vectors: ``normalize((p_u + d_u n + d n_u) x (p_v + d_v n + d n_v))``.

    An independent route to the same normals (it uses :meth:`Surface.evaluate`, not the frame coefficients),
    in the dtype of its inputs (``longdouble`` for high-precision references). Returns
    ``(world (..., 3), tangent-frame (..., 3))``, unit; no pole fallback (a zero cross product stays zero).
    """
    pt = surface.evaluate(u, v)
    d, d_u, d_v = (np.asarray(x)[..., None] for x in (d, d_u, d_v))
    pu = pt.p_u + d_u * pt.n
    pv = pt.p_v + d_v * pt.n
    if _check_model(model) == "exact":
        pu = pu + d * pt.n_u
        pv = pv + d * pt.n_v
    cross = np.cross(pu, pv)
    length = np.sqrt(np.sum(cross * cross, axis=-1, keepdims=True))
    world = cross / np.where(length > 0, length, 1)
    t_vec, b_vec, n_vec = surface.frame_vectors(u, v)
    tangent = np.stack([np.sum(world * t_vec, -1), np.sum(world * b_vec, -1), np.sum(world * n_vec, -1)], axis=-1)
    return world, tangent


def apply_fold_policy(n_ts: np.ndarray, folded: np.ndarray, policy: str) -> np.ndarray:
    """Apply ``--on-fold`` to unit tangent-frame normals ``(..., 3)`` where ``folded`` (in place; returned).

    ``clamp``: z = max(z, 0), renormalised ((0, 0, 1) if nothing is left); ``mirror``: z = |z|; ``keep``:
    unchanged. (``error`` is handled by the caller.)
    """
    if policy not in FOLD_POLICIES:
        raise OptionError(f"unknown fold policy {policy!r}; valid: {', '.join(FOLD_POLICIES)}", "on_fold")
    if policy in ("keep", "error") or not folded.any():
        return n_ts
    sel = n_ts[folded]
    if policy == "mirror":
        sel[:, 2] = np.abs(sel[:, 2])
    else:
        sel[:, 2] = np.maximum(sel[:, 2], 0.0)
        length = np.linalg.norm(sel, axis=-1, keepdims=True)
        ok = length[:, 0] > 0
        sel = np.where(ok[:, None], sel / np.where(length > 0, length, 1.0), np.array([0.0, 0.0, 1.0]))
    n_ts[folded] = sel
    return n_ts


# ---------------------------------------------------------------------------------------------------
# Whole maps
# ---------------------------------------------------------------------------------------------------
@dataclass
class BumpBake:
    """The result of :func:`bake_bump_arrays`.

    ``normals``: ``(H, W, 3) float32`` unit, in ``space``, fold policy applied, ``y_down`` applied.
    ``heights``: ``(H, W) float64`` d at the texel centres, or None. ``model``: the model used;
    ``stats``: fold counts, tilt, blinn error (for auto and blinn).
    """

    normals: np.ndarray
    heights: np.ndarray | None
    model: str
    stats: dict = field(default_factory=dict)


def _check_finite(normals, u, v):
    """Refuse normals that overflowed (a bump beyond ~1e150 world units), naming the first (u, v)."""
    ok = np.isfinite(normals).all(axis=-1)
    if not ok.all():
        r, c = np.argwhere(~ok)[0]
        raise OptionError(f"the bump is too large to bake (its normal overflows) at (u, v) = "
                          f"({float(u[0, c]):.6g}, {float(v[r, 0]):.6g})", "bump")


def _check_choices(model: str, space: str, on_fold: str, tolerance: float) -> None:
    """The named choices of a bump bake, each an :class:`OptionError` naming its option and the valid names."""
    for value, valid, option in ((model, MODELS, "model"), (space, SPACES, "space"),
                                 (on_fold, FOLD_POLICIES, "on_fold")):
        if value not in valid:
            raise OptionError(f"unknown {option.replace('_', ' ')} {value!r}; valid: {', '.join(valid)}", option)
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise OptionError(f"must be a finite angle >= 0 degrees, not {tolerance!r}", "tolerance")


def bake_bump_arrays(surface: Surface, bump, width: int, height: int, model: str = "exact",
                     tolerance: float = DEFAULT_TOLERANCE_DEG, space: str = "tangent", on_fold: str = "clamp",
                     y_down: bool = False, keep_heights: bool = False, threads: int | None = None,
                     blinn_error: bool = True, progress: ProgressFn | None = None) -> BumpBake:
    """Bake the perturbed-normal map of ``bump`` on ``surface`` at the texel centres of a ``width x height`` map.

    Texel (r, c) is at ``u = (c + 0.5)/W``, ``v = 1 - (r + 0.5)/H`` (CONVENTIONS.md §1). ``model``:
    ``exact``, ``blinn`` or ``auto`` (blinn when its largest angle from exact is at most ``tolerance``
    degrees over the whole map, else exact). With ``model="blinn"`` the exact normals are computed too,
    for the ``blinn_max_error_deg`` statistic, unless ``blinn_error=False``. Row blocks run on a thread per
    core.
    """
    _check_choices(model, space, on_fold, tolerance)
    bump = as_bump(bump)
    width, height = int(width), int(height)
    u_axis, v_axis = texel_centre_axes(height, width)
    u_all, v_all = u_axis[None, :], v_axis[:, None]  # (1, W) and (H, 1)
    want_blinn = model in ("blinn", "auto")
    want_exact = model in ("exact", "auto")
    exact = np.empty((height, width, 3), dtype=np.float32) if want_exact else None
    blinn = np.empty((height, width, 3), dtype=np.float32) if want_blinn else None
    heights = np.empty((height, width), dtype=np.float64) if keep_heights else None
    blocks = [(r0, min(height, r0 + BLOCK_ROWS)) for r0 in range(0, height, BLOCK_ROWS)]

    def block(r0, r1):
        v = v_all[r0:r1]
        d, d_u, d_v = bump.evaluate(u_all, v)
        co = surface.coefficients(u_all, v)
        result = {"folded": 0, "first_fold": None, "blinn_err": 0.0, "min_z": 1.0}
        if heights is not None:
            heights[r0:r1] = d
        if want_exact:
            x, y, z, ratio, big_b = perturbed_components(co, d, d_u, d_v, "exact")
            n_exact = _normalise_components(x, y, z, d_v, big_b)
            folded = np.broadcast_to(ratio <= FOLD_EPS, n_exact.shape[:-1])
            count = int(folded.sum())
            if count:
                rr, cc = np.argwhere(folded)[0]
                result["folded"] = count
                result["first_fold"] = (float(u_all[0, cc]), float(v[rr, 0]), r0 + int(rr), int(cc))
            result["min_z"] = float(n_exact[..., 2].min())
            _check_finite(n_exact, u_all, v)
        if want_blinn:
            x, y, z, _, big_b = perturbed_components(co, d, d_u, d_v, "blinn")
            n_blinn = _normalise_components(x, y, z, d_v, big_b)
            if want_exact:
                result["blinn_err"] = float(angular_error_deg(n_blinn, n_exact).max())
            elif not blinn_error:
                result["min_z"] = float(n_blinn[..., 2].min())
            else:
                # blinn alone: its error against exact is still reported
                x, y, z, ratio, big_b = perturbed_components(co, d, d_u, d_v, "exact")
                result["blinn_err"] = float(angular_error_deg(n_blinn, _normalise_components(x, y, z, d_v, big_b)).max())
                result["min_z"] = float(n_blinn[..., 2].min())
            _check_finite(n_blinn, u_all, v)
            blinn[r0:r1] = n_blinn
        if want_exact:
            if count and on_fold in ("clamp", "mirror"):
                n_exact = apply_fold_policy(n_exact, np.ascontiguousarray(folded), on_fold)
            exact[r0:r1] = n_exact
        return result

    results = map_blocks(block, blocks, threads=threads, progress=lambda f: report(progress, 0.9 * f))

    blinn_err = max((r["blinn_err"] for r in results), default=0.0)
    folded_total = sum(r["folded"] for r in results)
    first = next((r["first_fold"] for r in results if r["first_fold"] is not None), None)
    if model == "auto":
        chosen = "blinn" if blinn_err <= tolerance else "exact"
    else:
        chosen = model
    stats: dict = {"texels": width * height}
    if want_blinn and (want_exact or blinn_error):
        stats["blinn_max_error_deg"] = blinn_err
    if chosen == "exact":
        stats["folded_texels"] = folded_total
        stats["folded_fraction"] = folded_total / float(width * height)
        if first is not None:
            stats["first_fold"] = {"u": first[0], "v": first[1], "row": first[2], "column": first[3]}
        if folded_total and on_fold == "error":
            raise BakeError(f"the bump folds the surface at {folded_total} texels (n'.n <= 0 or collapsed), the "
                            f"first at (u, v) = ({first[0]:.6g}, {first[1]:.6g}); reduce the amplitude or choose "
                            "another `on_fold` policy")
        normals = exact
    else:
        stats["folded_texels"] = 0
        stats["folded_fraction"] = 0.0
        normals = blinn
    min_z = min(r["min_z"] for r in results) if results else 1.0
    stats["max_tilt_deg"] = float(np.degrees(np.arccos(np.clip(min_z, -1.0, 1.0))))
    if space == "object":
        for r0, r1 in blocks:
            v = v_all[r0:r1]
            normals[r0:r1] = to_space(surface, u_all, v, normals[r0:r1].astype(np.float64), "object")
    elif y_down:
        normals[..., 1] *= -1.0
    report(progress, 1.0)
    return BumpBake(normals, heights, chosen, stats)


def seam_report(surface: Surface, bump, samples: int = 257) -> tuple[dict, list[str]]:
    """Check that ``bump`` matches itself across the surface's seams and is single-valued at poles.

    Returns ``(stats, warnings)``: the largest jumps of d and of its derivatives across u = 0 ~ 1 (sphere,
    cylinder, torus) and v = 0 ~ 1 (torus), and the spread of d along each pole row (sphere).
    """
    stats: dict = {}
    warnings: list[str] = []
    t = texel_centres(samples)
    # amplitude and slope of the bump over a coarse grid: jumps are judged relative to them
    g = texel_centres(64)
    try:
        d, d_u, d_v = (np.asarray(x) for x in bump.evaluate(g[None, :], g[:, None]))
    except expr_module.ExpressionDomainError:
        return stats, warnings  # the bake itself reports where it is not finite
    amplitude = float(np.max(np.abs(d)))
    slope = float(max(np.max(np.abs(d_u)), np.max(np.abs(d_v))))
    tol_d = 1e-7 * amplitude + 1e-12 * surface.scale
    tol_slope = 1e-7 * slope + 1e-12 * surface.scale

    checks = []
    if surface.periodic_u:
        checks.append(("u", (np.zeros_like(t), t), (np.ones_like(t), t)))
    if surface.periodic_v:
        checks.append(("v", (t, np.zeros_like(t)), (t, np.ones_like(t))))
    for axis, first, second in checks:
        try:
            one, two = bump.evaluate(*first), bump.evaluate(*second)
        except expr_module.ExpressionDomainError:
            continue
        jumps = [float(np.max(np.abs(np.asarray(x) - np.asarray(y)))) for x, y in zip(one, two)]
        stats[f"seam_{axis}_jump"] = jumps[0]
        stats[f"seam_{axis}_slope_jump"] = max(jumps[1], jumps[2])
        if jumps[0] > tol_d:
            warnings.append(f"the bump is not periodic in {axis}: d jumps by {jumps[0]:.3g} across the seam "
                            f"{axis} = 0 ~ 1, which will show as a crack in the shading")
        elif max(jumps[1], jumps[2]) > tol_slope:
            warnings.append(f"the bump's slope is not periodic in {axis}: it jumps by {max(jumps[1], jumps[2]):.3g} "
                            f"across the seam {axis} = 0 ~ 1, which will show as a crease")
    for pole in surface.pole_rows:
        try:
            d_pole = np.asarray(bump.evaluate(t, np.full_like(t, pole))[0])
        except expr_module.ExpressionDomainError:
            continue
        spread = float(d_pole.max() - d_pole.min())
        stats[f"pole_v{int(pole)}_spread"] = spread
        if spread > tol_d:
            warnings.append(f"the bump varies with u at the pole v = {pole:g} (by {spread:.3g}): the displaced "
                            "sphere tears there, so the pole rows tilt towards ±T")
    return stats, warnings


# ---------------------------------------------------------------------------------------------------
# File to file
# ---------------------------------------------------------------------------------------------------


__all__ = ["BumpBake", "BumpMap", "FOLD_EPS", "FOLD_POLICIES", "MODELS", "SPACES", "apply_fold_policy",
           "as_bump", "bake_bump_arrays", "perturbed_components", "perturbed_normals",
           "perturbed_normals_vector", "seam_report", "to_space"]
