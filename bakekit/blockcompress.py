"""Block compression (BCn): bakekit's own RGTC2 (BC5) encoder, and maintained encoders in the ``textures`` extra.

* ``bc5`` (RGTC2: two BC4 channels, each a 4x4 block of two 8-bit endpoints and 16 3-bit indices), encoded
  here in numpy (:func:`bc4_rows`). For normal maps it stores x and y of ``0.5 n + 0.5``; the consumer
  rebuilds ``z = sqrt(1 - x^2 - y^2)`` (CONVENTIONS.md §9) and so cannot see a mip's shortened mean: fold
  the variance into roughness at bake time (:mod:`bakekit.mips`). Why not a library (``bakekit bench
  mips``, 4096² level 0 of the bench field, added over the 8-bit map, mean by the exact decode / by
  texture2ddecoder's truncating one): quicktex 0.24 / 0.12 deg at about 21 Mpx/s, single-threaded and
  holding the GIL (two threads run slower than one), a third of the 1.5 s budget on its own; etcpak
  0.31 / 0.56 deg at about 70 Mpx/s (it releases the GIL), past the 0.5 deg target by the second measure.
  This encoder: 0.15 / 0.23 deg at about 110 Mpx/s on the row-block pool.
* ``bc7`` (BPTC): etcpak's BC7 encoder (bc7enc's, default parameters), RGBA 8-bit colour or data.
* ``bc6h`` (BPTC unsigned float, ``BC6H_UF16``): encoded here in numpy, mode 11 only (one region, 10-bit
  endpoints, 4-bit indices; :func:`bc6h_encode_blocks`), for HDR cube maps. No maintained encoder with a
  clear licence installs here: etcpak and quicktex have no BC6H, bc7enc-py (bc7enc_rdo's bindings, an
  alpha) none either, pynvtt only wraps NVIDIA's NVTT 3 (its own licence, installed apart), and Debian
  packages none. The format is unsigned: negative values (and NaN) are stored as 0, values past 65504 as
  65504 (:func:`half_bits`). Error (``bakekit bench mips``, a smooth analytic environment, 256² faces):
  0.3 % mean, 1.2 % p99 relative to the half-float source, about B10G11R11's at a quarter of its bytes.

The BC4 block (Khronos Data Format Specification 1.3, "RGTC"; D3D11 functional specification, "BC4"):
bytes 0 and 1 are the endpoints ``red0``, ``red1``; bytes 2-7 a little-endian 48-bit word holding texel
``i = 4 y + x``'s index in bits ``3i .. 3i + 2``. With ``red0 > red1`` the palette is ``red0`` (index 0),
``red1`` (index 1) and ``((7 - t) red0 + t red1) / 7`` for ``t = 1 .. 6`` (index ``t + 1``); the decoded
value is that real number (hardware interpolates at more than 8 bits; some software decoders, Mesa's and
texture2ddecoder's, truncate it to an integer). BC5 is the red block then the green block.

The encoder, per channel and block of 8-bit values with range ``R = max - min``:

* ``R <= 7``: endpoints ``red1 = min(min, 248)``, ``red0 = red1 + 7``, so the palette is the eight
  consecutive integers ``red1 .. red0``, which holds every value exactly: no error, whatever the decoder
  (a flat block, such as the flat normal's 128, stays exactly itself);
* ``R > 7``: ``red0 = max``, ``red1 = min``, each texel the nearest entry of the real palette (an exact
  tie between two entries may go to either): at most ``R / 14`` from the value.

Always the eight-value mode (``red0 > red1``). Deterministic: the same arithmetic whatever the thread count.

Inputs are values in [0, 1], quantised to 8 bits by rounding first (:mod:`bakekit.encode`). Images whose
sides are not multiples of 4 (small mip levels) are padded to whole blocks by repeating the last row and
column; a GPU ignores the texels beyond the image (the block rule of KTX2 and D3D).
"""
from __future__ import annotations

import numpy as np

from .encode import quantise
from .errors import OptionError
from .parallel import map_blocks

EXTRA_INSTALL = "pip install 'bakekit[textures]'"
BLOCK_FORMATS = ("bc5", "bc7", "bc6h")


def _etcpak():
    try:
        import etcpak
    except ImportError:
        raise OptionError(f"needs the etcpak encoder, not installed: {EXTRA_INSTALL}", "texture_format") from None
    return etcpak


def check_encoder(name: str) -> None:
    """Raise :class:`OptionError` (exit 2) if no encoder for block format ``name`` is available here."""
    if name not in BLOCK_FORMATS:
        raise OptionError(f"unknown block format {name!r}; valid: {', '.join(BLOCK_FORMATS)}", "texture_format")
    if name == "bc7":
        _etcpak()


def pad_to_blocks(pixels: np.ndarray, block: int = 4) -> np.ndarray:
    """``(H, W, C)`` padded to multiples of ``block`` by repeating the last row and column."""
    h, w = pixels.shape[:2]
    ph, pw = -h % block, -w % block
    if ph == 0 and pw == 0:
        return pixels
    return np.pad(pixels, ((0, ph), (0, pw), (0, 0)), mode="edge")


def compress(pixels: np.ndarray, name: str) -> bytes | memoryview:
    """One image ``(H, W, C)`` in [0, 1] (or ``uint8``, already quantised; linear radiance for ``bc6h``) as BCn blocks, block rows in the order of the image rows.

    ``bc5``: channels 0 and 1 (more are ignored). ``bc7``: RGBA (alpha 1 where absent). ``bc6h``: linear RGB
    (float values, not quantised; :func:`bc6h_encode`). Returns
    ``ceil(H/4) ceil(W/4) 16`` bytes (a bytes-like object).
    """
    check_encoder(name)
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    if name == "bc6h":
        return bc6h_encode(pixels)
    if name == "bc5":
        if pixels.shape[2] < 2:
            raise OptionError(f"bc5 needs two channels, got {pixels.shape[2]}", "texture_format")
        rg = pixels[..., :2] if pixels.dtype == np.uint8 else quantise(pixels[..., :2].astype(np.float32), "8")
        return bc5_encode(rg)
    p = pixels if pixels.dtype == np.uint8 else pixels.astype(np.float32, copy=False)
    h, w, c = p.shape
    rgba = np.zeros((h, w, 4), dtype=np.uint8)
    rgba[..., 3] = 255
    rgba[..., :min(c, 4)] = pixels[..., :4] if pixels.dtype == np.uint8 else quantise(p[..., :4], "8")
    rgba = np.ascontiguousarray(pad_to_blocks(rgba))
    ph, pw = rgba.shape[:2]
    return bytes(_etcpak().compress_bc7(rgba.tobytes(), pw, ph))


_SEVEN, _HALF = np.float32(7.0), np.float32(0.5)


def _min4(a, b, c, d):
    return np.minimum(np.minimum(a, b), np.minimum(c, d))


def _max4(a, b, c, d):
    return np.maximum(np.maximum(a, b), np.maximum(c, d))


def bc4_rows(plane: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """BC4 blocks of a ``(4 R, W) uint8`` plane (``W`` a multiple of 4): ``(red0, red1, low, high)``, each
    ``(R, W/4)``: the endpoints (``uint8``) and the 24-bit index words of block rows 0-1 and 2-3 (``uint32``).

    The encoder of the module docstring, written along image rows so every numpy loop runs the width of
    the image: per texel, ``t = floor(d 7 / span + 1/2)`` steps from ``red0`` (``d = red0 - value``; in
    ``float32``, which rounds every non-tie to the nearest step: a non-tie lies at least ``1 / (2 span)``
    from the half), index ``t + 1`` for ``t = 1 .. 6``, 0 for ``t = 0`` and 1 for ``t = 7``.
    """
    r, w = plane.shape[0] // 4, plane.shape[1]
    v = plane.reshape(r, 4, w)  # (block row, texel row in the block, texel column)
    lo = _min4(*np.moveaxis(_min4(v[:, 0], v[:, 1], v[:, 2], v[:, 3]).reshape(r, w // 4, 4), 2, 0))
    hi = _max4(*np.moveaxis(_max4(v[:, 0], v[:, 1], v[:, 2], v[:, 3]).reshape(r, w // 4, 4), 2, 0))
    small = hi - lo <= 7
    red1 = np.where(small, np.minimum(lo, 248), lo)
    red0 = np.where(small, red1 + 7, hi)
    steps_per_level = np.repeat(_SEVEN / (red0 - red1).astype(np.float32), 4, axis=1)  # (R, W)
    t = np.subtract(np.repeat(red0, 4, axis=1)[:, None, :], v, dtype=np.float32)  # d = red0 - value
    t *= steps_per_level[:, None, :]
    t += _HALF
    code = t.astype(np.uint8)  # floor: t >= 1/2
    code += 1
    code &= 7  # t = 1 .. 6 -> 2 .. 7, t = 7 -> 0, t = 0 -> 1 ...
    code ^= (code < 2).view(np.uint8)  # ... and 0 <-> 1: t = 0 -> 0, t = 7 -> 1
    c = code.reshape(r, 4, w // 4, 4)  # (block row, texel row, block, texel column)
    pairs = c[..., 0::2] | (c[..., 1::2] << 3)  # texel columns 0-1 and 2-3: 6 bits each
    row_bits = pairs[..., 0].astype(np.uint16) | (pairs[..., 1].astype(np.uint16) << 6)  # 12 bits a texel row
    low = row_bits[:, 0].astype(np.uint32) | (row_bits[:, 1].astype(np.uint32) << 12)
    high = row_bits[:, 2].astype(np.uint32) | (row_bits[:, 3].astype(np.uint32) << 12)
    return red0, red1, low, high


BC5_BLOCK_ROWS = 16
"""Block rows (of 4 texel rows) per task of :func:`bc5_encode`."""


def bc5_encode(rg: np.ndarray) -> memoryview:
    """RGTC2 (BC5) blocks of an ``(H, W, 2) uint8`` image, block rows in the order of the image rows:
    ``ceil(H/4) ceil(W/4) 16`` bytes (a byte ``memoryview``), each block the red BC4 block then the green
    one (:func:`bc4_rows`). Row blocks run on the one pool; the bytes do not depend on the thread count."""
    a = pad_to_blocks(np.asarray(rg, dtype=np.uint8)[..., :2])
    bh, bw = a.shape[0] // 4, a.shape[1] // 4
    out = np.empty((bh, bw, 2, 8), dtype=np.uint8)

    def rows(b0: int, b1: int) -> None:
        for channel in (0, 1):
            red0, red1, low, high = bc4_rows(np.ascontiguousarray(a[4 * b0:4 * b1, :, channel]))
            block = out[b0:b1, :, channel]
            block[..., 0] = red0
            block[..., 1] = red1
            block[..., 2:5] = low.astype("<u4", copy=False).view(np.uint8).reshape(b1 - b0, bw, 4)[..., :3]
            block[..., 5:8] = high.astype("<u4", copy=False).view(np.uint8).reshape(b1 - b0, bw, 4)[..., :3]

    map_blocks(rows, bh, BC5_BLOCK_ROWS)
    return memoryview(out).cast("B")


# ---------------------------------------------------------------------------------------------------
# BC6H (BPTC unsigned float), mode 11: one region, 10-bit endpoints, 4-bit indices
# ---------------------------------------------------------------------------------------------------

BC6H_WEIGHTS = np.array([0, 4, 9, 13, 17, 21, 26, 30, 34, 38, 43, 47, 51, 55, 60, 64], dtype=np.int64)
"""The 4-bit index weights (in 64ths) of BPTC's one-region modes."""
BC6H_MODE11 = 0b00011
"""Mode 11's five mode bits (D3D numbering; ``0x03`` as decoders read bits 0-4)."""
HALF_MAX = 65504.0
"""The largest finite half float, 0x7BFF: the most a BC6H_UF16 texel holds."""
_BC6H_FIT_STEPS = 8  # power iterations for the principal axis


def half_bits(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB ``(..., 3)`` to unsigned half-float bit patterns ``(..., 3) uint16`` in [0, 0x7BFF], as BC6H's
    unsigned format stores them: negatives, -0 and NaN become 0, values past 65504 (and +inf) 65504, the
    rest round to the nearest half (ties to even). For non-negative halves the bit pattern grows with the
    value (it is close to ``1024 (log2 x + 15)``): the "integer domain" the format interpolates in."""
    v = np.asarray(rgb, dtype=np.float32)
    v = np.nan_to_num(v, nan=0.0, posinf=HALF_MAX, neginf=0.0)
    v = np.clip(v, 0.0, HALF_MAX) + np.float32(0.0)  # + 0 turns -0 (which clip keeps) into +0: not 0x8000
    return v.astype(np.float16).view(np.uint16)


def bc6h_unquantise(code: np.ndarray) -> np.ndarray:
    """A 10-bit unsigned BC6H endpoint code to the 16-bit interpolation domain: 0 -> 0, 1023 -> 0xFFFF, else
    ``((code << 16) + 0x8000) >> 10 = 64 code + 32`` (the specification's ``unquantize``), ``int64``."""
    c = np.asarray(code, dtype=np.int64)
    return np.where(c == 0, 0, np.where(c == 1023, 0xFFFF, 64 * c + 32))


def bc6h_palette(code0: np.ndarray, code1: np.ndarray) -> np.ndarray:
    """The 16 half-float bit patterns a mode-11 block's endpoint codes ``(..., 3)`` decode to, ``(..., 16, 3)
    int64``: ``interp = ((64 - w) e0 + w e1 + 32) >> 6`` on the unquantised endpoints, then the unsigned
    ``finish_unquantize``, ``(interp * 31) >> 6``."""
    e0 = bc6h_unquantise(code0)[..., None, :]
    e1 = bc6h_unquantise(code1)[..., None, :]
    w = BC6H_WEIGHTS[:, None]
    return ((((64 - w) * e0 + w * e1 + 32) >> 6) * 31) >> 6


def _code_below(u: np.ndarray) -> np.ndarray:
    """The largest 10-bit code whose unquantised value is at most ``u`` (``u >= 0``)."""
    code = np.clip(np.floor((u - 32.0) / 64.0), 0, 1022)
    return np.where(u >= 65535.0, 1023, code).astype(np.int64)


def _code_above(u: np.ndarray) -> np.ndarray:
    """The smallest 10-bit code whose unquantised value is at least ``u`` (``u <= 65535``)."""
    code = np.clip(np.ceil((u - 32.0) / 64.0), 1, 1023)
    code = np.where(u > 65440.0, 1023, code)
    return np.where(u <= 0.0, 0, code).astype(np.int64)


def _quantise_endpoint(u: np.ndarray) -> np.ndarray:
    """The 10-bit code whose unquantised value is nearest ``u`` (the 16-bit interpolation domain)."""
    code = np.clip(np.floor((u - 32.0) / 64.0 + 0.5), 1, 1022)
    code = np.where(u < 48.0, 0, code)  # nearer 0 than 96
    code = np.where(u > 65487.5, 1023, code)  # nearer 0xFFFF than 65440
    return code.astype(np.int64)


_WEIGHT_MIDPOINTS = (BC6H_WEIGHTS[1:] + BC6H_WEIGHTS[:-1]) / 2.0


def _nearest_indices(bits: np.ndarray, code0: np.ndarray, code1: np.ndarray):
    """Per texel the palette index of least squared error in half bits among the three entries nearest its
    projection onto the palette's line (the palette is that line up to rounding), and each block's total
    error. ``bits`` ``(N, 16, 3)``; returns ``(N, 16) int64`` and ``(N,) int64``."""
    e0, e1 = bc6h_unquantise(code0), bc6h_unquantise(code1)  # (N, 3)
    first = (((e0 * 64 + 32) >> 6) * 31) >> 6  # the palette's ends, entries 0 and 15
    direction = (((e1 * 64 + 32) >> 6) * 31) >> 6
    direction -= first
    h = bits.astype(np.int64)
    length2 = (direction * direction).sum(axis=1)
    along = np.einsum("nti,ni->nt", h - first[:, None, :], direction) * (64.0 / np.maximum(length2, 1))[:, None]
    centre = np.clip(np.searchsorted(_WEIGHT_MIDPOINTS, along), 1, 14)  # (N, 16)
    candidates = centre[..., None] + np.arange(-1, 2)  # (N, 16, 3), ascending
    w = BC6H_WEIGHTS[candidates][..., None]  # (N, 16, 3, 1)
    entries = ((((64 - w) * e0[:, None, None, :] + w * e1[:, None, None, :] + 32) >> 6) * 31) >> 6
    d = h[:, :, None, :] - entries
    err = (d * d).sum(axis=3)
    best = err.argmin(axis=2)  # the lowest of equal errors: deterministic
    index = np.take_along_axis(candidates, best[..., None], axis=2)[..., 0]
    return index, np.take_along_axis(err, best[..., None], axis=2)[..., 0].sum(axis=1)


def bc6h_encode_blocks(bits: np.ndarray) -> np.ndarray:
    """Mode-11 BC6H blocks of ``(N, 16, 3) uint16`` half bit patterns (texel ``4 y + x``, from
    :func:`half_bits`), ``(N, 16) uint8``.

    The fit, in the domain the format interpolates in (the 16-bit unquantised endpoint domain, where a half
    pattern ``h`` decodes from ``u = 64 (h + 1/2) / 31``): the line through the texels' mean along their
    principal axis (power iteration on the 3 x 3 covariance), the endpoints at the extreme projections;
    the endpoints are quantised to the nearest 10-bit codes or to the codes just outside them (whichever
    gives the lower error), and then refitted once by least squares given the chosen indices (kept where
    the error in half bits is lower). Each texel takes, of the three palette
    entries nearest its projection onto the palette's line, the one of least squared error in half bits,
    from the exact decode (:func:`bc6h_palette`). The anchor (texel 0)
    has a 3-bit index: where its index is 8 or more the endpoints swap and every index ``i`` becomes
    ``15 - i`` (the weights are symmetric), which decodes to the same values.
    """
    h = np.asarray(bits, dtype=np.uint16)
    u = (h.astype(np.float64) + 0.5) * (64.0 / 31.0)  # (N, 16, 3)
    mean = u.mean(axis=1)
    c = u - mean[:, None, :]
    cov = np.einsum("nti,ntj->nij", c, c)
    axis = np.take_along_axis(cov, cov.diagonal(axis1=1, axis2=2).argmax(axis=1)[:, None, None], axis=1)[:, 0]
    for _ in range(_BC6H_FIT_STEPS):
        axis = np.einsum("nij,nj->ni", cov, axis)
        norm = np.sqrt((axis * axis).sum(axis=1, keepdims=True))
        axis = np.where(norm > 1e-12, axis / np.where(norm > 1e-12, norm, 1.0), 1.0 / np.sqrt(3.0))
    s = np.einsum("nti,ni->nt", c, axis)
    end0 = np.clip(mean + s.min(axis=1)[:, None] * axis, 0.0, 65535.0)
    end1 = np.clip(mean + s.max(axis=1)[:, None] * axis, 0.0, 65535.0)
    code0, code1 = _quantise_endpoint(end0), _quantise_endpoint(end1)
    index, error = _nearest_indices(h, code0, code1)
    # the codes just outside the ends instead (a flat channel then spans one code step, which the
    # indices divide finely)
    rising = end0 <= end1
    out0 = np.where(rising, _code_below(end0), _code_above(end0))
    out1 = np.where(rising, _code_above(end1), _code_below(end1))
    out_index, out_error = _nearest_indices(h, out0, out1)
    outward = out_error < error
    code0, code1 = np.where(outward[:, None], out0, code0), np.where(outward[:, None], out1, code1)
    index, error = np.where(outward[:, None], out_index, index), np.where(outward, out_error, error)
    # least squares: u ~ ((64 - w) e0 + w e1) / 64 per channel, for the chosen weights
    w = BC6H_WEIGHTS[index] / 64.0  # (N, 16)
    a, b = 1.0 - w, w
    aa, ab, bb = (a * a).sum(1), (a * b).sum(1), (b * b).sum(1)
    au, bu = np.einsum("nt,nti->ni", a, u), np.einsum("nt,nti->ni", b, u)
    det = aa * bb - ab * ab
    ok = np.abs(det) > 1e-9
    safe = np.where(ok, det, 1.0)[:, None]
    fit0 = np.clip((bb[:, None] * au - ab[:, None] * bu) / safe, 0.0, 65535.0)
    fit1 = np.clip((aa[:, None] * bu - ab[:, None] * au) / safe, 0.0, 65535.0)
    refit0, refit1 = _quantise_endpoint(fit0), _quantise_endpoint(fit1)
    refit_index, refit_error = _nearest_indices(h, refit0, refit1)
    better = ok & (refit_error < error)
    code0 = np.where(better[:, None], refit0, code0)
    code1 = np.where(better[:, None], refit1, code1)
    index = np.where(better[:, None], refit_index, index)
    swap = index[:, 0] >= 8
    code0, code1 = np.where(swap[:, None], code1, code0), np.where(swap[:, None], code0, code1)
    index = np.where(swap[:, None], 15 - index, index)
    return _bc6h_mode11_bytes(code0, code1, index)


def _bc6h_mode11_bytes(code0: np.ndarray, code1: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Pack mode-11 blocks, ``(N, 16) uint8``. Bits (little-endian 128-bit word): 0-4 mode 00011, 5-14 rw,
    15-24 gw, 25-34 bw (endpoint 0), 35-44 rx, 45-54 gx, 55-64 bx (endpoint 1), 65-67 texel 0's index
    (3 bits, the anchor), then 4 bits per texel 1 .. 15."""
    e0, e1 = code0.astype(np.uint64), code1.astype(np.uint64)
    idx = index.astype(np.uint64)
    low = (np.uint64(BC6H_MODE11) | e0[:, 0] << np.uint64(5) | e0[:, 1] << np.uint64(15) | e0[:, 2] << np.uint64(25)
           | e1[:, 0] << np.uint64(35) | e1[:, 1] << np.uint64(45) | (e1[:, 2] & np.uint64(0x1FF)) << np.uint64(55))
    high = (e1[:, 2] >> np.uint64(9)) | idx[:, 0] << np.uint64(1)
    for t in range(1, 16):
        high |= idx[:, t] << np.uint64(4 * t)
    out = np.empty((len(low), 2), dtype="<u8")
    out[:, 0], out[:, 1] = low, high
    return out.view(np.uint8).reshape(-1, 16)


BC6H_BLOCK_ROWS = 8
"""Block rows (of 4 texel rows) per task of :func:`bc6h_encode`."""


def bc6h_encode(rgb: np.ndarray) -> memoryview:
    """BC6H_UF16 blocks (mode 11, :func:`bc6h_encode_blocks`) of linear RGB ``(H, W, C >= 3)``, block rows in
    the order of the image rows: ``ceil(H/4) ceil(W/4) 16`` bytes. Values as :func:`half_bits` takes them
    (negatives clamp to 0: the format is unsigned). Row blocks run on the one pool."""
    p = np.asarray(rgb, dtype=np.float32)
    if p.ndim != 3 or p.shape[2] < 3:
        raise OptionError(f"bc6h needs RGB, got shape {p.shape}", "texture_format")
    bits = pad_to_blocks(half_bits(p[..., :3]))
    bh, bw = bits.shape[0] // 4, bits.shape[1] // 4
    out = np.empty((bh, bw, 16), dtype=np.uint8)

    def rows(b0: int, b1: int) -> None:
        texels = bits[4 * b0:4 * b1].reshape(b1 - b0, 4, bw, 4, 3).transpose(0, 2, 1, 3, 4).reshape(-1, 16, 3)
        out[b0:b1] = bc6h_encode_blocks(texels).reshape(b1 - b0, bw, 16)

    map_blocks(rows, bh, BC6H_BLOCK_ROWS)
    return memoryview(out).cast("B")
