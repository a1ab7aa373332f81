"""Vectors to pixel values and back, and quantisation to the stored bit depth (CONVENTIONS.md §2).

Unit vectors ``n`` in [-1, 1]^3 are encoded as ``rgb = 0.5 n + 0.5`` in [0, 1]; ``signed`` encodings (EXR
only) store n as it is. Integer depths quantise by rounding, as OpenImageIO does:
``q = clamp(floor(max * x + 0.5), 0, max)``, so the flat normal (0, 0, 1) is (128, 128, 255) in 8 bits and
(32768, 32768, 65535) in 16 bits. Truncation would double the 8-bit error.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import OptionError

DEPTHS = ("8", "16", "half", "float")
INTEGER_MAX = {"8": 255, "16": 65535}
INTEGER_DTYPE = {"8": np.uint8, "16": np.uint16}
HALF_MAX = 65504.0  # the largest finite half
ZERO_LENGTH = 1e-6  # a vector shorter than this has no direction (angular_error_deg(checked=True))


def check_depth(depth: str) -> str:
    """Return ``depth`` if it is one of :data:`DEPTHS`, else raise :class:`OptionError` listing them."""
    depth = str(depth)
    if depth not in DEPTHS:
        raise OptionError(f"unknown depth {depth!r}; valid: {', '.join(DEPTHS)}", "depth")
    return depth


def check_signed_storage(fmt: str, depth: str) -> None:
    """Refuse ``--signed`` (raw [-1, 1] vectors) into storage that cannot hold negative values: integer
    depths, and Radiance HDR, whose RGBE shares one exponent and has no sign (every negative becomes 0)."""
    if depth not in ("half", "float", "rgba16f") or fmt == "hdr":
        why = " (Radiance RGBE stores no negative values)" if fmt == "hdr" else ""
        raise OptionError(f"signed vectors need a half or float output (EXR, TIFF), not {fmt.upper()} {depth}{why}",
                          "signed")


def encode_vectors(vectors: np.ndarray, signed: bool = False) -> np.ndarray:
    """Vectors ``(..., C)`` in [-1, 1] to pixel values ``(..., C) float32``.

    ``signed=False``: ``0.5 v + 0.5`` in [0, 1]. ``signed=True``: v unchanged (for float EXR outputs).
    """
    v = np.asarray(vectors, dtype=np.float32)
    if signed:
        return np.ascontiguousarray(v)
    return encode_into(v.copy())


def encode_into(values: np.ndarray) -> np.ndarray:
    """``0.5 v + 0.5`` in place on a ``float32`` array (the one arithmetic every encoder uses); returns it."""
    values *= np.float32(0.5)
    values += np.float32(0.5)
    return values


def decode_vectors(pixels: np.ndarray, signed: bool = False, normalise: bool = True, y_down: bool = False,
                   dtype=np.float64) -> np.ndarray:
    """Pixel values ``(..., C)`` to vectors: ``2 rgb - 1`` (or as stored if ``signed``), in ``dtype``.

    With ``normalise`` and C = 3, the result has unit length; zero vectors stay zero (never NaN).
    With C = 2 (an ``rg`` map), z is rebuilt as ``sqrt(max(0, 1 - x^2 - y^2))``. ``y_down`` negates y, so
    a Y- (DirectX) map comes back in the Y+ (OpenGL) frame (§2). ``dtype=np.float32`` computes in float32
    throughout (``p * 2 - 1``, then z), as ``compare`` measures maps: angles do not need unit length, so
    pass ``normalise=False`` there.
    """
    if np.dtype(dtype) == np.float32:
        p = np.asarray(pixels, dtype=np.float32)
        if signed:
            v = np.array(p, dtype=np.float32, copy=True)
        else:
            v = p * np.float32(2.0)
            v -= np.float32(1.0)
        if v.shape[-1] == 2:
            z = np.float32(1.0) - v[..., 0] * v[..., 0] - v[..., 1] * v[..., 1]
            np.maximum(z, 0, out=z)
            np.sqrt(z, out=z)
            v = np.concatenate([v, z[..., None]], axis=-1)
        if y_down:
            v[..., 1] *= np.float32(-1.0)
        return normalise_vectors(v).astype(np.float32) if normalise else v
    p = np.asarray(pixels, dtype=np.float64)
    v = p if signed else 2.0 * p - 1.0
    if v.shape[-1] == 2:
        z = np.sqrt(np.maximum(0.0, 1.0 - v[..., 0] ** 2 - v[..., 1] ** 2))
        v = np.concatenate([v, z[..., None]], axis=-1)
    if y_down:
        v = np.array(v, copy=True)
        v[..., 1] *= -1.0
    if normalise:
        v = normalise_vectors(v)
    return v


def normalise_vectors(v: np.ndarray, fallback: tuple[float, ...] | None = None) -> np.ndarray:
    """Unit vectors along ``v`` ``(..., C)``; where |v| is 0 or not finite, ``fallback`` (default: zeros)."""
    v = np.asarray(v, dtype=np.float64)
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = np.isfinite(length) & (length > 0)
    out = np.divide(v, np.where(ok, length, 1.0))
    if not ok.all():
        fill = np.zeros(v.shape[-1]) if fallback is None else np.asarray(fallback, dtype=np.float64)
        out = np.where(ok, out, fill)
    return out


def quantise(values: np.ndarray, depth: str) -> np.ndarray:
    """Pixel values in [0, 1] to the stored type: ``uint8``/``uint16`` by rounding, ``float16`` or ``float32``.

    Integer depths clamp to [0, max] and map NaN to 0; float depths store the values as given.
    """
    depth = check_depth(depth)
    x = np.asarray(values, dtype=np.float32)
    if depth in INTEGER_MAX:
        x = np.array(x, dtype=np.float32)  # a copy to round in place
        nan = np.isnan(x)
        if nan.any():  # (infinities need nothing: the clamp takes them to 0 and max, as nan_to_num's extremes)
            x[nan] = 0.0
        return quantise_into(x, depth).astype(INTEGER_DTYPE[depth])
    if depth == "half":
        return x.astype(np.float16)
    return np.ascontiguousarray(x)


def quantise_into(values: np.ndarray, depth: str) -> np.ndarray:
    """``clamp(floor(max * x + 0.5), 0, max)`` in place on a ``float32`` array without NaN (an infinity clamps
    to 0 or max); returns it (still float).

    The one rounding every integer writer uses, so a fused bake and :func:`quantise` store the same bytes.
    """
    m = np.float32(INTEGER_MAX[depth])
    values *= m
    values += np.float32(0.5)
    np.floor(values, out=values)
    np.clip(values, 0, m, out=values)
    return values


def dequantised_value(stored: np.ndarray, depth: str) -> np.ndarray:
    """What a consumer reads back from :func:`quantise`'s output, as ``float64`` in [0, 1] (or as stored)."""
    depth = check_depth(depth)
    if depth in INTEGER_MAX:
        return np.asarray(stored, dtype=np.float64) / INTEGER_MAX[depth]
    return np.asarray(stored, dtype=np.float64)


def angular_error_deg(a: np.ndarray, b: np.ndarray, *, dtype=np.float64, out: np.ndarray | None = None,
                      checked: bool = False) -> np.ndarray:
    """Angle in degrees between vectors ``a`` and ``b`` ``(..., 3)``: ``(...)`` in ``dtype``.

    Uses ``atan2(|a x b|, a . b)``, accurate for tiny angles where ``acos`` of the dot product is not, and
    independent of the vectors' lengths. ``checked``: where exactly one of the two is shorter than
    :data:`ZERO_LENGTH` or not finite the angle is 180 degrees, where both are, 0; never NaN (without it a
    zero vector gives 0 and a NaN gives NaN). ``dtype=np.float32`` works in float32 in place (into ``out``
    when given), the fast path of ``compare`` on whole maps.
    """
    if np.dtype(dtype) == np.float32:
        return _angle_float32(a, b, out, checked)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    with np.errstate(**({"invalid": "ignore", "over": "ignore"} if checked else {})):
        cross = np.linalg.norm(np.cross(a, b), axis=-1)
        dot = np.sum(a * b, axis=-1)
        angle = np.degrees(np.arctan2(cross, dot))
        if checked:
            _zero_or_nonfinite_pairs(angle, np.sum(a * a, axis=-1), np.sum(b * b, axis=-1))
    if out is not None:
        out[...] = angle
        return out
    return angle


def _zero_or_nonfinite_pairs(out: np.ndarray, la: np.ndarray, lb: np.ndarray) -> np.ndarray:
    """Set ``out`` to 180 where one of the squared lengths ``la``, ``lb`` is below ZERO_LENGTH^2 or not
    finite (or the angle is not finite), 0 where both are."""
    if out.size == 0:
        return out
    z2 = ZERO_LENGTH**2
    # fast check (NaN propagates through min, max and sum): is every texel an ordinary pair?
    if (z2 <= float(la.min()) and float(la.max()) < math.inf and z2 <= float(lb.min())
            and float(lb.max()) < math.inf and math.isfinite(float(out.sum()))):
        return out
    a_none = ~((la >= z2) & (la < np.inf))
    b_none = ~((lb >= z2) & (lb < np.inf))
    special = a_none | b_none | ~np.isfinite(out)
    out[special] = np.where(a_none[special] & b_none[special], 0.0, 180.0)
    return out


def _angle_float32(a, b, out, checked):
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    with np.errstate(invalid="ignore", over="ignore"):
        cx = ay * bz
        cx -= az * by
        cy = az * bx
        cy -= ax * bz
        cz = ax * by
        cz -= ay * bx
        cx *= cx
        cy *= cy
        cz *= cz
        cx += cy
        cx += cz
        np.sqrt(cx, out=cx)
        dot = ax * bx
        dot += ay * by
        dot += az * bz
        if out is None:
            out = np.empty(dot.shape, dtype=np.float32)
        np.arctan2(cx, dot, out=out)
        out *= np.float32(180.0 / math.pi)
        if not checked:
            return out
        la = ax * ax
        la += ay * ay
        la += az * az
        lb = bx * bx
        lb += by * by
        lb += bz * bz
        _zero_or_nonfinite_pairs(out, la, lb)
    return out


# ---------------------------------------------------------------------------------------------------
# Colour: the sRGB transfer for 8/16-bit colour files
# ---------------------------------------------------------------------------------------------------


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """The sRGB decoding (IEC 61966-2-1), ``(...)`` ``float32`` in, ``(...) float32`` out.

    ``linear = srgb / 12.92`` for ``srgb <= 0.04045``, else ``((srgb + 0.055) / 1.055) ** 2.4``.
    Values outside [0, 1] (and so the result) clamp to [0, 1] first.
    """
    x = np.clip(np.asarray(x, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """The sRGB encoding (IEC 61966-2-1), ``(...)`` ``float32`` in, ``(...) float32`` in [0, 1] out.

    ``srgb = 12.92 linear`` for ``linear <= 0.0031308``, else ``1.055 linear ** (1 / 2.4) - 0.055``.
    Values outside [0, 1] clamp first (values above 1 clip, as an 8-bit file must).
    """
    x = np.clip(np.asarray(x, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, x * 12.92, 1.055 * x ** (1.0 / 2.4) - 0.055).astype(np.float32)


def sanitise_radiance(pixels: np.ndarray) -> tuple[np.ndarray, dict]:
    """Radiance made storable: the value policy of environment maps; return ``(pixels float32, counts)``.

    NaN -> 0, +inf and values > 65504 -> 65504, negatives and -inf -> 0. ``counts`` has the number of
    values changed per kind (``nan``, ``inf``, ``over_half``, ``negative``); all zero for clean input.
    """
    px = np.asarray(pixels, dtype=np.float32)
    counts = {"nan": 0, "inf": 0, "over_half": 0, "negative": 0}
    lo, hi = (px.min(), px.max()) if px.size else (0.0, 0.0)
    if lo >= 0.0 and hi <= HALF_MAX:  # NaN fails both comparisons: clean input costs two passes
        return np.ascontiguousarray(px), counts
    nan = np.isnan(px)
    posinf = np.isposinf(px)
    counts = {"nan": int(nan.sum()), "inf": int(posinf.sum() + np.isneginf(px).sum()),
              "over_half": int(((px > HALF_MAX) & ~posinf).sum()), "negative": int((px < 0).sum())}
    px = np.nan_to_num(px, nan=0.0, posinf=HALF_MAX, neginf=0.0)
    np.clip(px, 0.0, HALF_MAX, out=px)
    return np.ascontiguousarray(px), counts
