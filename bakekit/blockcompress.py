"""Block compression (BCn) through maintained encoders in the optional ``textures`` extra.

* ``bc5`` (RGTC2, two independent 8-bit-interpolated channels per 4x4 block): quicktex's BC5 encoder
  (chosen over etcpak's, which is 4x faster but adds 0.56 deg mean angular error over the 8-bit map on the
  bench field against quicktex's 0.12 deg; see README). For normal maps it stores x and y of
  ``0.5 n + 0.5``; the consumer rebuilds ``z = sqrt(1 - x^2 - y^2)``
  (CONVENTIONS.md §9) and so cannot see a mip's shortened mean: fold the variance into roughness at bake
  time (:mod:`bakekit.mips`).
* ``bc7`` (BPTC): etcpak's BC7 encoder (bc7enc's, default parameters), RGBA 8-bit colour or data.
* ``bc6h``: no encoder with a clear licence installs here (etcpak, quicktex and bc7enc have none), so it
  is refused with a message saying so.

Inputs are values in [0, 1], quantised to 8 bits by rounding first (:mod:`bakekit.encode`). Images whose
sides are not multiples of 4 (small mip levels) are padded to whole blocks by repeating the last row and
column; a GPU ignores the texels beyond the image (the block rule of KTX2 and D3D).
"""
from __future__ import annotations

import numpy as np

from .encode import quantise
from .errors import OptionError

EXTRA_INSTALL = "pip install 'bakekit[textures]'"
BLOCK_FORMATS = ("bc5", "bc7", "bc6h")


def _etcpak():
    try:
        import etcpak
    except ImportError:
        raise OptionError(f"needs the etcpak encoder, not installed: {EXTRA_INSTALL}", "texture_format") from None
    return etcpak


def _quicktex_bc5():
    try:
        from quicktex import RawTexture
        from quicktex.s3tc.bc5 import BC5Encoder
    except ImportError:
        raise OptionError(f"needs the quicktex encoder, not installed: {EXTRA_INSTALL}", "texture_format") from None
    return RawTexture, BC5Encoder


def check_encoder(name: str) -> None:
    """Raise :class:`OptionError` (exit 2) if no encoder for block format ``name`` is available here."""
    if name not in BLOCK_FORMATS:
        raise OptionError(f"unknown block format {name!r}; valid: {', '.join(BLOCK_FORMATS)}", "texture_format")
    if name == "bc6h":
        raise OptionError("bc6h: no BC6H encoder with a clear licence installs here (etcpak, quicktex and bc7enc "
                          "have none); use rgba16f, b10g11r11 or rgb9e5 for HDR data", "texture_format")
    if name == "bc5":
        _quicktex_bc5()
    else:
        _etcpak()


def pad_to_blocks(pixels: np.ndarray, block: int = 4) -> np.ndarray:
    """``(H, W, C)`` padded to multiples of ``block`` by repeating the last row and column."""
    h, w = pixels.shape[:2]
    ph, pw = -h % block, -w % block
    if ph == 0 and pw == 0:
        return pixels
    return np.pad(pixels, ((0, ph), (0, pw), (0, 0)), mode="edge")


def compress(pixels: np.ndarray, name: str) -> bytes:
    """One image ``(H, W, C)`` in [0, 1] (or ``uint8``, already quantised) as BCn blocks, block rows in the order of the image rows.

    ``bc5``: channels 0 and 1 (more are ignored). ``bc7``: RGBA (alpha 1 where absent). Returns
    ``ceil(H/4) ceil(W/4) 16`` bytes.
    """
    check_encoder(name)
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    p = pixels if pixels.dtype == np.uint8 else pixels.astype(np.float32, copy=False)
    h, w, c = p.shape
    rgba = np.zeros((h, w, 4), dtype=np.uint8)
    rgba[..., 3] = 255
    rgba[..., :min(c, 4)] = pixels[..., :4] if pixels.dtype == np.uint8 else quantise(p[..., :4], "8")
    if name == "bc5" and c < 2:
        raise OptionError(f"bc5 needs two channels, got {c}", "texture_format")
    rgba = np.ascontiguousarray(pad_to_blocks(rgba))
    ph, pw = rgba.shape[:2]
    if name == "bc5":
        raw_texture, bc5_encoder = _quicktex_bc5()
        return bytes(bc5_encoder(0, 1).encode(raw_texture.frombytes(rgba.tobytes(), pw, ph)))
    return bytes(_etcpak().compress_bc7(rgba.tobytes(), pw, ph))
