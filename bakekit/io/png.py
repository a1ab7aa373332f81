"""A PNG encoder that uses both cores: row filtering in numpy and zlib in parallel blocks.

Why bakekit writes PNG itself: encoding dominates a normal-map bake (at 4096², libpng through
OpenImageIO spends 1-6 s compressing on one core while the maths takes 0.1 s). The format is simple and
fully specified (PNG 1.2 / ISO 15948): IHDR, IDAT, IEND chunks with CRC-32, a zlib stream of filtered rows.
Here every row is filtered with "Up" (type 2, one vectorised subtraction), and the filtered image is deflated in fixed blocks of rows, each block flushed to a byte boundary (``Z_FULL_FLUSH``)
and the blocks concatenated into one zlib stream with the Adler-32 of all the data, as pigz does; each
block is written as its own IDAT chunk as soon as it and those before it are done.
Blocks are fixed by row count, never by thread count, so the bytes are the same on any machine with the
same zlib. Reading stays with OpenImageIO.

Written chunks: IHDR, IDAT, IEND, plus sRGB (rendering intent 0) for colour images. Data maps carry no
colour chunk at all (CONVENTIONS.md §2).
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

from ..parallel import imap_blocks

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
COLOUR_TYPE = {1: 0, 2: 4, 3: 2, 4: 6}  # channels -> grey, grey+alpha, RGB, RGBA
BLOCK_BYTES = 1 << 20  # about a megabyte of filtered rows per deflate block


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))


def up_filter(raw: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """Filter ``raw`` rows ``(R, L) uint8`` with PNG filter type 2 ("Up": each byte minus the byte above).

    ``previous`` is the row above the first (None: zeros). Returns ``(R, L + 1) uint8``, each row led by 2.
    Up costs one subtraction per byte; on normal maps it compresses within a few per cent of libpng's
    adaptive choice (measured: +4 % on a noisy 16-bit map, equal on smooth ones) and leaves zlib the
    only real cost, which the blocks spread over the cores.
    """
    rows, length = raw.shape
    out = np.empty((rows, length + 1), dtype=np.uint8)
    out[:, 0] = 2
    np.subtract(raw[1:], raw[:-1], out=out[1:, 1:])
    if previous is None:
        out[0, 1:] = raw[0]
    else:
        np.subtract(raw[0], previous, out=out[0, 1:])
    return out


def write_png(fh, stored: np.ndarray, srgb: bool = False, level: int = 6, threads: int | None = None,
              text: dict | None = None, progress=None) -> int:
    """Write a PNG holding ``stored`` ``(H, W, C)`` ``uint8`` or ``uint16`` (C = 1 to 4) to the binary file
    ``fh``, block by block as the blocks are compressed; return the number of bytes written.

    ``srgb`` adds the sRGB chunk (colour images); ``level`` is zlib's 0-9; ``text`` adds one tEXt chunk per
    item (keyword: 1-79 Latin-1 characters; OpenImageIO reads them back as string attributes). Each block
    is one IDAT chunk; the first carries the zlib header and the last the Adler-32 of all the data.
    ``progress(fraction)`` is called as blocks are written.
    """
    px = np.ascontiguousarray(stored)
    if px.ndim == 2:
        px = px[:, :, None]
    h, w, c = px.shape
    if px.dtype == np.uint8:
        bit_depth = 8
        raw = px.reshape(h, w * c)
    elif px.dtype == np.uint16:
        bit_depth = 16
        raw = px.astype(">u2").view(np.uint8).reshape(h, w * c * 2)
    else:
        raise TypeError(f"PNG stores uint8 or uint16 samples, not {px.dtype}")
    if c not in COLOUR_TYPE:
        raise ValueError(f"PNG stores 1 to 4 channels, not {c}")
    row_bytes = raw.shape[1] + 1
    block_rows = max(1, BLOCK_BYTES // row_bytes)
    blocks = [(r0, min(h, r0 + block_rows)) for r0 in range(0, h, block_rows)]

    def deflate_block(index: int) -> tuple[bytes, int, int]:
        r0, r1 = blocks[index]
        filtered = up_filter(raw[r0:r1], raw[r0 - 1] if r0 > 0 else None).tobytes()
        comp = zlib.compressobj(level, zlib.DEFLATED, -15, 9)
        last = index == len(blocks) - 1
        data = comp.compress(filtered) + comp.flush(zlib.Z_FINISH if last else zlib.Z_FULL_FLUSH)
        return data, zlib.adler32(filtered), len(filtered)

    header = [PNG_SIGNATURE, _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bit_depth, COLOUR_TYPE[c], 0, 0, 0))]
    if srgb:
        header.append(_chunk(b"sRGB", b"\x00"))
    for key, value in (text or {}).items():
        keyword = str(key).encode("latin-1")
        if not 1 <= len(keyword) <= 79:
            raise ValueError(f"PNG text keyword {key!r} must be 1 to 79 characters")
        header.append(_chunk(b"tEXt", keyword + b"\x00" + str(value).encode("latin-1", "replace")))
    written = fh.write(b"".join(header))
    adler = 1
    # blocks compress in parallel on the one pool and are written in order as they arrive: the bytes do not
    # depend on the thread count (each block's deflate stream is independent, joined by full flushes)
    for index, (data, part_adler, length) in enumerate(imap_blocks(deflate_block, [(i,) for i in range(len(blocks))],
                                                                   threads=threads)):
        adler = _adler32_combine(adler, part_adler, length)
        if index == 0:
            data = b"\x78\x9c" + data
        if index == len(blocks) - 1:
            data = data + struct.pack(">I", adler)
        written += fh.write(_chunk(b"IDAT", data))
        if progress is not None:
            progress((index + 1) / len(blocks))
    written += fh.write(_chunk(b"IEND", b""))
    return written


def encode_png(stored: np.ndarray, **options) -> bytes:
    """The bytes :func:`write_png` would write (for tests and in-memory use)."""
    import io

    buf = io.BytesIO()
    write_png(buf, stored, **options)
    return buf.getvalue()


_ADLER_MOD = 65521


def _adler32_combine(adler1: int, adler2: int, length2: int) -> int:
    """Adler-32 of the concatenation of two byte strings from theirs (zlib's adler32_combine)."""
    rem = length2 % _ADLER_MOD
    sum1 = adler1 & 0xFFFF
    sum2 = (rem * sum1) % _ADLER_MOD
    sum1 += (adler2 & 0xFFFF) + _ADLER_MOD - 1
    sum2 += (adler1 >> 16) + (adler2 >> 16) + _ADLER_MOD - rem
    if sum1 >= _ADLER_MOD:
        sum1 -= _ADLER_MOD
    if sum1 >= _ADLER_MOD:
        sum1 -= _ADLER_MOD
    if sum2 >= (_ADLER_MOD << 1):
        sum2 -= _ADLER_MOD << 1
    if sum2 >= _ADLER_MOD:
        sum2 -= _ADLER_MOD
    return sum1 | (sum2 << 16)
