"""Block compression (BCn): bakekit's own RGTC2 (BC5) encoder, and maintained encoders in the ``textures`` extra.

* ``bc5`` (RGTC2: two BC4 channels, each a 4x4 block of two 8-bit endpoints and 16 3-bit indices), encoded
  here in numpy (:func:`bc4_rows`). For normal maps it stores x and y of ``0.5 n + 0.5``; the consumer
  rebuilds ``z = sqrt(1 - x^2 - y^2)`` (CONVENTIONS.md §9) and so cannot see a mip's shortened mean: fold
  the variance into roughness at bake time (:mod:`bakekit.mips`). Why not a library: quicktex's encoder
  (0.12 deg added over the 8-bit map on the bench field, decoded by texture2ddecoder) runs at about
  40 Mpx/s on one core holding the GIL, a third of the 1.5 s budget of a 4096² chain on its own; etcpak's
  is fast but adds 0.57 deg mean, past the 0.5 deg target. This one runs on the row-block pool, and its
  error is measured by ``bakekit bench mips`` against both.
* ``bc7`` (BPTC): etcpak's BC7 encoder (bc7enc's, default parameters), RGBA 8-bit colour or data.
* ``bc6h``: no encoder with a clear licence installs here (etcpak, quicktex and bc7enc have none), so it
  is refused with a message saying so.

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
    if name == "bc6h":
        raise OptionError("bc6h: no BC6H encoder with a clear licence installs here (etcpak, quicktex and bc7enc "
                          "have none); use rgba16f, b10g11r11 or rgb9e5 for HDR data", "texture_format")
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
    """One image ``(H, W, C)`` in [0, 1] (or ``uint8``, already quantised) as BCn blocks, block rows in the order of the image rows.

    ``bc5``: channels 0 and 1 (more are ignored). ``bc7``: RGBA (alpha 1 where absent). Returns
    ``ceil(H/4) ceil(W/4) 16`` bytes (a bytes-like object).
    """
    check_encoder(name)
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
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
    t = (np.repeat(red0, 4, axis=1)[:, None, :] - v).astype(np.float32)
    t *= steps_per_level[:, None, :]
    t += _HALF
    code = t.astype(np.uint8)  # floor: t >= 1/2
    code += 1
    code &= 7  # t = 1 .. 6 -> 2 .. 7, t = 7 -> 0, t = 0 -> 1 ...
    code ^= (code < 2).view(np.uint8)  # ... and 0 <-> 1: t = 0 -> 0, t = 7 -> 1
    code = code.astype(np.uint16)
    for x in (1, 2, 3):
        code[..., x::4] <<= 3 * x
    row_bits = ((code[..., 0::4] | code[..., 1::4]) | (code[..., 2::4] | code[..., 3::4])).astype(np.uint32)
    row_bits[:, 1::2] <<= 12  # (R, 4, W/4): 12 bits per texel row of a block
    return red0, red1, row_bits[:, 0] | row_bits[:, 1], row_bits[:, 2] | row_bits[:, 3]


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
            block[..., 2:5] = low.astype("<u4").view(np.uint8).reshape(b1 - b0, bw, 4)[..., :3]
            block[..., 5:8] = high.astype("<u4").view(np.uint8).reshape(b1 - b0, bw, 4)[..., :3]

    map_blocks(rows, bh, BC5_BLOCK_ROWS)
    return memoryview(out).cast("B")
