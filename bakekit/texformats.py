"""GPU texel formats: the table of names, Vulkan/DXGI/GL numbers and block sizes, and packing texels to bytes.

One row per ``--texture-format`` short name (CONVENTIONS.md §9 for the numbers):

======== ================================ ======== ======= ========================== ============
name     vkFormat                          DXGI     block   GL internal format          data
======== ================================ ======== ======= ========================== ============
rgba8    R8G8B8A8_UNORM (37)              28       1x1, 4  GL_RGBA8                   8-bit, rounds
rg8      R8G8_UNORM (16)                  49       1x1, 2  GL_RG8                     8-bit, rounds
rgba16f  R16G16B16A16_SFLOAT (97)         10       1x1, 8  GL_RGBA16F                 IEEE half, RNE
b10g11r11 B10G11R11_UFLOAT_PACK32 (122)   26       1x1, 4  GL_R11F_G11F_B10F          see below
rgb9e5   E5B9G9R9_UFLOAT_PACK32 (123)     67       1x1, 4  GL_RGB9_E5                 see below
bc5      BC5_UNORM_BLOCK (141)            83       4x4, 16 GL_COMPRESSED_RG_RGTC2     two channels
bc7      BC7_UNORM_BLOCK (145)            98       4x4, 16 GL_COMPRESSED_RGBA_BPTC_UNORM
bc6h     BC6H_UFLOAT_BLOCK (143)          95       4x4, 16 GL_COMPRESSED_RGB_BPTC_UNSIGNED_FLOAT
======== ================================ ======== ======= ========================== ============

Packed floats (OpenGL 4.6 §8.25 and §2.3.4.3-4, Vulkan "Packed formats"):

* ``B10G11R11_UFLOAT_PACK32``: one little-endian 32-bit word, R in bits 0-10, G in 11-21, B in 22-31;
  R and G are unsigned 11-bit floats (5-bit exponent, bias 15, 6-bit mantissa), B a 10-bit one (5-bit
  mantissa); exponent 0 is denormal. Conversion from float here: negative values and -0 to 0, NaN to NaN,
  +inf to inf, other values rounded to nearest (ties to even) in one step from the ``float32`` value, and
  finite values past the largest finite value (65024 for 11 bits, 64512 for 10) clamped to it.
* ``E5B9G9R9_UFLOAT_PACK32``: R mantissa bits 0-8, G 9-17, B 18-26, shared exponent 27-31, by the
  EXT_texture_shared_exponent rule: clamp to ``[0, 65408]`` (NaN to 0), ``e' = max(-16, floor(log2(max))) +
  16``, ``m = floor(max / 2^(e' - 24) + 0.5)``, ``e = e' + 1`` if ``m = 512``, and each channel
  ``floor(c / 2^(e - 24) + 0.5)``.

Rows: :func:`pack_level` writes the rows it is given in order; the containers decide the row order.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .encode import quantise
from .errors import OptionError


@dataclass(frozen=True)
class TexelFormat:
    """One GPU format. ``block``: texels per block side (1 or 4); ``block_bytes``: bytes per block (texel)."""

    name: str
    vk_format: int
    vk_name: str
    dxgi_format: int
    gl_internal_format: int
    block: int
    block_bytes: int
    channels: int
    type_size: int
    compressed: bool
    hdr: bool


GL_RGBA8, GL_RG8, GL_RGBA16F, GL_R11F_G11F_B10F, GL_RGB9_E5 = 0x8058, 0x822B, 0x881A, 0x8C3A, 0x8C3D
GL_COMPRESSED_RG_RGTC2, GL_COMPRESSED_RGBA_BPTC_UNORM = 0x8DBD, 0x8E8C
GL_COMPRESSED_RGB_BPTC_UNSIGNED_FLOAT = 0x8E8F

FORMATS: dict[str, TexelFormat] = {f.name: f for f in (
    TexelFormat("rgba8", 37, "VK_FORMAT_R8G8B8A8_UNORM", 28, GL_RGBA8, 1, 4, 4, 1, False, False),
    TexelFormat("rg8", 16, "VK_FORMAT_R8G8_UNORM", 49, GL_RG8, 1, 2, 2, 1, False, False),
    TexelFormat("rgba16f", 97, "VK_FORMAT_R16G16B16A16_SFLOAT", 10, GL_RGBA16F, 1, 8, 4, 2, False, True),
    TexelFormat("b10g11r11", 122, "VK_FORMAT_B10G11R11_UFLOAT_PACK32", 26, GL_R11F_G11F_B10F, 1, 4, 3, 4, False, True),
    TexelFormat("rgb9e5", 123, "VK_FORMAT_E5B9G9R9_UFLOAT_PACK32", 67, GL_RGB9_E5, 1, 4, 3, 4, False, True),
    TexelFormat("bc5", 141, "VK_FORMAT_BC5_UNORM_BLOCK", 83, GL_COMPRESSED_RG_RGTC2, 4, 16, 2, 1, True, False),
    TexelFormat("bc7", 145, "VK_FORMAT_BC7_UNORM_BLOCK", 98, GL_COMPRESSED_RGBA_BPTC_UNORM, 4, 16, 4, 1, True, False),
    TexelFormat("bc6h", 143, "VK_FORMAT_BC6H_UFLOAT_BLOCK", 95, GL_COMPRESSED_RGB_BPTC_UNSIGNED_FLOAT, 4, 16, 3, 1,
                True, True),
)}
TEXTURE_FORMATS = tuple(FORMATS)


def texel_format(name: str) -> TexelFormat:
    """The :class:`TexelFormat` called ``name``, else :class:`OptionError` listing :data:`TEXTURE_FORMATS`."""
    if name not in FORMATS:
        raise OptionError(f"unknown texture format {name!r}; valid: {', '.join(TEXTURE_FORMATS)}", "texture_format")
    return FORMATS[name]


def level_byte_length(fmt: TexelFormat, width: int, height: int) -> int:
    """Bytes of one ``width x height`` image: whole blocks, ``ceil(w/b) ceil(h/b) block_bytes``."""
    b = fmt.block
    return -(-width // b) * -(-height // b) * fmt.block_bytes


# ---------------------------------------------------------------------------------------------------
# Packing
# ---------------------------------------------------------------------------------------------------


def _channels(pixels: np.ndarray, want: int, fill: tuple[float, ...]) -> np.ndarray:
    """``(H, W, C)`` to ``(H, W, want)``: extra channels dropped, missing ones filled (0 for colour, 1 alpha)."""
    p = np.asarray(pixels, dtype=np.float32)
    if p.ndim == 2:
        p = p[..., None]
    if p.ndim != 3:
        raise OptionError(f"pixels of shape {p.shape}: expected (H, W, C)", "pixels")
    h, w, c = p.shape
    if c >= want:
        return np.ascontiguousarray(p[..., :want])
    out = np.empty((h, w, want), dtype=np.float32)
    out[..., :c] = p
    for k in range(c, want):
        out[..., k] = fill[k]
    return out


def _stored_channels(stored: np.ndarray, want: int) -> np.ndarray:
    """``uint8`` ``(H, W, C)`` to ``want`` channels: extra dropped, missing colour 0, missing alpha 255."""
    h, w, c = stored.shape
    if c == want:
        return stored
    if c > want:
        return np.ascontiguousarray(stored[..., :want])
    out = np.zeros((h, w, want), dtype=np.uint8)
    out[..., :c] = stored
    if want == 4:
        out[..., 3] = 255
    return out


def float_to_ufloat(x: np.ndarray, mantissa_bits: int) -> np.ndarray:
    """Unsigned small floats (5-bit exponent, bias 15, ``mantissa_bits`` of mantissa) as ``uint32`` codes.

    The rule in the module docstring: negatives to 0, NaN to NaN (all-ones exponent, mantissa 1 << (M-1)),
    +inf to inf, round to nearest even from the value, finite overflow clamped to the largest finite code.
    """
    m_bits = int(mantissa_bits)
    v = np.asarray(x, dtype=np.float32).astype(np.float64)
    nan = np.isnan(v)
    inf = np.isposinf(v)
    v = np.where(nan | inf | (v < 0), 0.0, v)
    largest = (2.0 - 2.0 ** -m_bits) * 2.0 ** 15
    _, e = np.frexp(v)  # v = f 2^e, f in [0.5, 1): floor(log2 v) = e - 1
    exponent = np.maximum(e - 1, -14)  # denormals share exponent -14
    ulp = np.ldexp(1.0, exponent - m_bits)
    q = np.rint(v / ulp) * ulp  # exact: v is a float32, ulp a power of two; np.rint ties to even
    q = np.minimum(q, largest)
    _, e = np.frexp(q)
    biased = np.where(q >= 2.0 ** -14, e - 1 + 15, 0)
    scale = np.ldexp(1.0, np.where(biased > 0, biased - 15, -14) - m_bits)
    mantissa = np.rint(q / scale).astype(np.int64) - np.where(biased > 0, 1 << m_bits, 0)
    code = (biased.astype(np.int64) << m_bits) | mantissa
    code = np.where(inf, 31 << m_bits, code)
    code = np.where(nan, (31 << m_bits) | (1 << (m_bits - 1)), code)
    return code.astype(np.uint32)


def ufloat_to_float(code: np.ndarray, mantissa_bits: int) -> np.ndarray:
    """The value of unsigned small-float codes (the inverse of :func:`float_to_ufloat`), ``float64``."""
    c = np.asarray(code, dtype=np.int64)
    m_bits = int(mantissa_bits)
    exponent = c >> m_bits
    mantissa = c & ((1 << m_bits) - 1)
    normal = np.ldexp(1.0 + mantissa / 2.0 ** m_bits, exponent - 15)
    denormal = np.ldexp(mantissa / 2.0 ** m_bits, -14)
    out = np.where(exponent == 0, denormal, normal)
    out = np.where(exponent == 31, np.where(mantissa == 0, np.inf, np.nan), out)
    return out


def pack_b10g11r11(rgb: np.ndarray) -> np.ndarray:
    """``(..., 3)`` linear RGB to ``(...) uint32`` B10G11R11_UFLOAT_PACK32 words (module docstring)."""
    p = np.asarray(rgb, dtype=np.float32)
    return (float_to_ufloat(p[..., 0], 6) | (float_to_ufloat(p[..., 1], 6) << np.uint32(11))
            | (float_to_ufloat(p[..., 2], 5) << np.uint32(22))).astype(np.uint32)


def unpack_b10g11r11(words: np.ndarray) -> np.ndarray:
    """``(...) uint32`` B10G11R11 words to ``(..., 3) float64``."""
    w = np.asarray(words, dtype=np.uint32)
    return np.stack([ufloat_to_float(w & 0x7FF, 6), ufloat_to_float((w >> 11) & 0x7FF, 6),
                     ufloat_to_float(w >> 22, 5)], axis=-1)


RGB9E5_MAX = 511.0 / 512.0 * 2.0 ** 16
"""The largest value E5B9G9R9 stores, 65408."""


def pack_rgb9e5(rgb: np.ndarray) -> np.ndarray:
    """``(..., 3)`` linear RGB to ``(...) uint32`` E5B9G9R9_UFLOAT_PACK32 words (EXT_texture_shared_exponent)."""
    p = np.asarray(rgb, dtype=np.float32).astype(np.float64)
    p = np.clip(np.nan_to_num(p, nan=0.0, posinf=RGB9E5_MAX), 0.0, RGB9E5_MAX)
    top = p.max(axis=-1)
    _, e = np.frexp(top)  # floor(log2 top) = e - 1 for top > 0
    floor_log2 = np.where(top > 0, e - 1, -16)
    exp_p = np.maximum(-16, floor_log2) + 16
    max_s = np.floor(top / np.ldexp(1.0, exp_p - 24) + 0.5)
    exp_shared = np.where(max_s >= 512, exp_p + 1, exp_p)
    scale = np.ldexp(1.0, exp_shared - 24)[..., None]
    m = np.floor(p / scale + 0.5).astype(np.uint32)
    return (m[..., 0] | (m[..., 1] << np.uint32(9)) | (m[..., 2] << np.uint32(18))
            | (exp_shared.astype(np.uint32) << np.uint32(27))).astype(np.uint32)


def unpack_rgb9e5(words: np.ndarray) -> np.ndarray:
    """``(...) uint32`` E5B9G9R9 words to ``(..., 3) float64``: ``m 2^(e - 24)``."""
    w = np.asarray(words, dtype=np.uint32).astype(np.int64)
    scale = np.ldexp(1.0, (w >> 27) - 24)[..., None]
    return np.stack([w & 511, (w >> 9) & 511, (w >> 18) & 511], axis=-1) * scale


def _buffer(a: np.ndarray) -> memoryview:
    """The bytes of ``a`` in C order as a flat byte ``memoryview`` (no copy when ``a`` is C-contiguous)."""
    return memoryview(np.ascontiguousarray(a)).cast("B")


def pack_level(pixels: np.ndarray, fmt: TexelFormat | str) -> bytes | memoryview:
    """One image ``(H, W, C)`` as the bytes of ``fmt``, rows in the order given, tightly packed.

    Returns a bytes-like object (``len`` is its byte count): a view of ``pixels`` itself for ``uint8`` values
    already in the stored layout (C-contiguous), else new bytes.

    Unsigned normalised formats take values in [0, 1] (an encoded normal map, ``0.5 n + 0.5``) and round
    (:func:`bakekit.encode.quantise`), or ``uint8`` values already quantised; float formats take linear values. ``bc5`` takes the first two channels,
    ``bc7`` RGBA (alpha 1 if absent), ``bc6h`` RGB (linear); bc5 and bc6h are encoded by bakekit, bc7 needs the ``textures`` extra
    (:mod:`bakekit.blockcompress`).
    """
    fmt = texel_format(fmt) if isinstance(fmt, str) else fmt
    if fmt.name in ("rgba8", "rg8") and getattr(pixels, "dtype", None) == np.uint8:
        return _buffer(_stored_channels(pixels, fmt.channels))
    if fmt.name in ("rgba8", "rg8"):
        return quantise(_channels(pixels, fmt.channels, (0.0, 0.0, 0.0, 1.0)), "8").tobytes()
    if fmt.name == "rgba16f":
        return _channels(pixels, 4, (0.0, 0.0, 0.0, 1.0)).astype("<f2").tobytes()
    if fmt.name == "b10g11r11":
        return pack_b10g11r11(_channels(pixels, 3, (0.0, 0.0, 0.0))).astype("<u4").tobytes()
    if fmt.name == "rgb9e5":
        return pack_rgb9e5(_channels(pixels, 3, (0.0, 0.0, 0.0))).astype("<u4").tobytes()
    from .blockcompress import compress

    if getattr(pixels, "dtype", None) == np.uint8:
        return compress(_stored_channels(pixels, fmt.channels), fmt.name)
    return compress(_channels(pixels, fmt.channels, (0.0, 0.0, 0.0, 1.0)), fmt.name)
