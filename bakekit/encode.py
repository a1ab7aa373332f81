"""Vectors to pixel values and back, and quantisation to the stored bit depth (CONVENTIONS.md §2).

Unit vectors ``n`` in [-1, 1]^3 are encoded as ``rgb = 0.5 n + 0.5`` in [0, 1]; ``signed`` encodings (EXR
only) store n as it is. Integer depths quantise by rounding, as OpenImageIO does:
``q = clamp(floor(max * x + 0.5), 0, max)``, so the flat normal (0, 0, 1) is (128, 128, 255) in 8 bits and
(32768, 32768, 65535) in 16 bits. Truncation would double the 8-bit error.
"""
from __future__ import annotations

import numpy as np

from .errors import OptionError

DEPTHS = ("8", "16", "half", "float")
INTEGER_MAX = {"8": 255, "16": 65535}
INTEGER_DTYPE = {"8": np.uint8, "16": np.uint16}


def check_depth(depth: str) -> str:
    """Return ``depth`` if it is one of :data:`DEPTHS`, else raise :class:`OptionError` listing them."""
    depth = str(depth)
    if depth not in DEPTHS:
        raise OptionError(f"unknown depth {depth!r}; valid: {', '.join(DEPTHS)}", "depth")
    return depth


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


def decode_vectors(pixels: np.ndarray, signed: bool = False, normalise: bool = True) -> np.ndarray:
    """Pixel values ``(..., C)`` to vectors: ``2 rgb - 1`` (or as stored if ``signed``), ``float64``.

    With ``normalise`` and C = 3, the result has unit length; zero vectors stay zero (never NaN).
    With C = 2 (an ``rg`` map), z is rebuilt as ``sqrt(max(0, 1 - x^2 - y^2))``.
    """
    p = np.asarray(pixels, dtype=np.float64)
    v = p if signed else 2.0 * p - 1.0
    if v.shape[-1] == 2:
        z = np.sqrt(np.maximum(0.0, 1.0 - v[..., 0] ** 2 - v[..., 1] ** 2))
        v = np.concatenate([v, z[..., None]], axis=-1)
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
        return quantise_into(np.nan_to_num(x, nan=0.0), depth).astype(INTEGER_DTYPE[depth])
    if depth == "half":
        return x.astype(np.float16)
    return np.ascontiguousarray(x)


def quantise_into(values: np.ndarray, depth: str) -> np.ndarray:
    """``clamp(floor(max * x + 0.5), 0, max)`` in place on a finite ``float32`` array; returns it (still float).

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


def angular_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between unit vectors ``a`` and ``b`` ``(..., 3)``, ``(...) float64``.

    Uses ``atan2(|a x b|, a . b)``, accurate for tiny angles where ``acos`` of the dot product is not.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    return np.degrees(np.arctan2(cross, dot))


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
