"""KTX 2.0 files (Khronos KTX File Format Specification 2.0): 2-D textures and cube maps with mip levels.

Layout written (all little-endian; section names as in the specification):

* identifier ``«KTX 20»\\r\\n\\x1A\\n``; header: vkFormat, typeSize, pixelWidth, pixelHeight, pixelDepth = 0,
  layerCount = 0, faceCount (1 or 6), levelCount, supercompressionScheme = 0;
* index: dfdByteOffset/Length, kvdByteOffset/Length, sgdByteOffset/Length = 0/0;
* level index: ``(byteOffset, byteLength, uncompressedByteLength)`` per level, **level 0 first**;
* the Data Format Descriptor (one Khronos basic descriptor block, version 2; ``dfdTotalSize`` first);
* key/value data, sorted by key: ``KTXorientation`` and ``KTXwriter`` (NUL-terminated strings), each
  padded to 4 bytes;
* the mip level array, **smallest level first** (the specification's order, "Mip Level Array"), each level
  starting on a multiple of ``lcm(texel block size, 4)`` from the start of the file (``mipPadding`` zeros);
  a cube map level holds its six faces in the order +X, -X, +Y, -Y, +Z, -Z.

Orientation. The spec's rule: the first texel of each image in the file is the one nearest the texture
coordinate origin (s, t) = (0, 0), i.e. the first row is the one ``glTexImage2D`` takes as t = 0, and
``KTXorientation`` only says how the image is meant to be viewed. bakekit's 2-D textures use v-up UVs
(CONVENTIONS.md §1: t = v, so t = 0 is the image's bottom row): rows are stored bottom row first, so a
consumer uploads each level as it is, and the orientation is ``"ru"`` (s increasing right, t up). Cube maps
must be ``"rd"`` (the spec, ``faceCount``): a face array's row 0 is t = 0 (CONVENTIONS.md §4), stored first.

Rows of uncompressed data are tightly packed (``GL_UNPACK_ALIGNMENT`` 1); block-compressed levels are
whole 4x4 blocks, block rows in the order of the stored texel rows.
"""
from __future__ import annotations

import math
import os
import struct
from collections.abc import Sequence

from ..errors import OptionError
from ..texformats import TexelFormat, level_byte_length
from .paths import atomic_path

IDENTIFIER = bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
HEADER_BYTES = 80  # identifier, 9 header words, index (4 words + 2 longs)
LEVEL_INDEX_ENTRY_BYTES = 24

# Khronos Data Format Specification 1.3 enums (KHR_DF_*)
KHR_DF_MODEL_RGBSDA, KHR_DF_MODEL_BC5, KHR_DF_MODEL_BC6H, KHR_DF_MODEL_BC7 = 1, 132, 133, 134
KHR_DF_PRIMARIES_BT709 = 1
KHR_DF_TRANSFER_LINEAR = 1
KHR_DF_SAMPLE_DATATYPE_FLOAT, KHR_DF_SAMPLE_DATATYPE_SIGNED = 0x80, 0x40
KHR_DF_SAMPLE_DATATYPE_EXPONENT = 0x20
CHANNEL_R, CHANNEL_G, CHANNEL_B, CHANNEL_A = 0, 1, 2, 15
FLOAT_ONE, FLOAT_MINUS_ONE = 0x3F800000, 0xBF800000

# per format: colour model and samples (bitOffset, bitLength, channel | qualifiers, lower, upper)
_UNORM8 = (0, 255)
_SFLOAT = (FLOAT_MINUS_ONE, FLOAT_ONE)
_UFLOAT = (0, FLOAT_ONE)
_F, _S, _E = KHR_DF_SAMPLE_DATATYPE_FLOAT, KHR_DF_SAMPLE_DATATYPE_SIGNED, KHR_DF_SAMPLE_DATATYPE_EXPONENT
DFD_SAMPLES: dict[str, tuple[int, tuple[tuple[int, int, int, int, int], ...]]] = {
    "rgba8": (KHR_DF_MODEL_RGBSDA, tuple((8 * i, 8, ch, *_UNORM8) for i, ch in enumerate((0, 1, 2, 15)))),
    "rg8": (KHR_DF_MODEL_RGBSDA, ((0, 8, CHANNEL_R, *_UNORM8), (8, 8, CHANNEL_G, *_UNORM8))),
    "rgba16f": (KHR_DF_MODEL_RGBSDA, tuple((16 * i, 16, ch | _F | _S, *_SFLOAT) for i, ch in enumerate((0, 1, 2, 15)))),
    "b10g11r11": (KHR_DF_MODEL_RGBSDA, ((0, 11, CHANNEL_R | _F, *_UFLOAT), (11, 11, CHANNEL_G | _F, *_UFLOAT),
                                        (22, 10, CHANNEL_B | _F, *_UFLOAT))),
    # shared exponent: per channel a 9-bit mantissa sample and the common 5-bit exponent sample (qualifier
    # EXPONENT, sampleLower = the bias 15); value = m / sampleUpper * 2^(e - 15) with sampleUpper = 512, which
    # is the format's m 2^(e - 24)
    "rgb9e5": (KHR_DF_MODEL_RGBSDA, tuple(s for off, ch in ((0, CHANNEL_R), (9, CHANNEL_G), (18, CHANNEL_B))
                                          for s in ((off, 9, ch, 0, 512), (27, 5, ch | _E, 15, 31)))),
    "bc5": (KHR_DF_MODEL_BC5, ((0, 64, 0, 0, 0xFFFFFFFF), (64, 64, 1, 0, 0xFFFFFFFF))),
    "bc7": (KHR_DF_MODEL_BC7, ((0, 128, 0, 0, 0xFFFFFFFF),)),
    "bc6h": (KHR_DF_MODEL_BC6H, ((0, 128, 0 | _F, 0, FLOAT_ONE),)),
}


def data_format_descriptor(fmt: TexelFormat) -> bytes:
    """The DFD for ``fmt``: ``dfdTotalSize`` then one basic descriptor block (24 + 16 per sample bytes).

    Linear transfer, BT.709 primaries, straight alpha. Block dimensions and ``bytesPlane0`` from ``fmt``.
    """
    model, samples = DFD_SAMPLES[fmt.name]
    block_size = 24 + 16 * len(samples)
    dim = fmt.block - 1
    body = struct.pack("<IHH4B4B8B", 0, 2, block_size, model, KHR_DF_PRIMARIES_BT709, KHR_DF_TRANSFER_LINEAR, 0,
                       dim, dim, 0, 0, fmt.block_bytes, 0, 0, 0, 0, 0, 0, 0)
    for bit_offset, bit_length, channel, lower, upper in samples:
        body += struct.pack("<HBB4BII", bit_offset, bit_length - 1, channel, 0, 0, 0, 0, lower, upper)
    return struct.pack("<I", 4 + len(body)) + body


def key_value_data(pairs: dict[str, str]) -> bytes:
    """Key/value entries sorted by key (code points), each ``UInt32 length, key\\0value\\0``, padded to 4."""
    out = b""
    for key in sorted(pairs):
        kv = key.encode() + b"\0" + pairs[key].encode() + b"\0"
        out += struct.pack("<I", len(kv)) + kv + b"\0" * (-len(kv) % 4)
    return out


def ktx2_chunks(fmt: TexelFormat, width: int, height: int, levels: Sequence[bytes], cube: bool = False,
                writer: str = "bakekit") -> list:
    """A whole KTX2 file as the list of bytes-like pieces to write one after the other (the levels are
    not copied).

    ``levels[k]``: level k's bytes (any bytes-like object whose ``len`` is its byte count), rows already in upload order, for a cube map the six faces concatenated
    (+X, -X, +Y, -Y, +Z, -Z). Each must have the length :func:`bakekit.texformats.level_byte_length` gives
    (times 6 for a cube map); ``width x height`` is level 0's size, the levels follow GL's floor rule.
    """
    faces = 6 if cube else 1
    if cube and width != height:
        raise OptionError(f"cube map faces must be square, got {width}x{height}", "width, height")
    full = max(width, height).bit_length()
    if not 1 <= len(levels) <= full:
        raise OptionError(f"{len(levels)} levels: a {width}x{height} texture has 1 to {full}", "levels")
    for k, data in enumerate(levels):
        want = faces * level_byte_length(fmt, max(1, width >> k), max(1, height >> k))
        if len(data) != want:
            raise OptionError(f"level {k} has {len(data)} bytes, expected {want}", "levels")
    dfd = data_format_descriptor(fmt)
    kvd = key_value_data({"KTXorientation": "rd" if cube else "ru", "KTXwriter": writer})
    dfd_offset = HEADER_BYTES + LEVEL_INDEX_ENTRY_BYTES * len(levels)
    kvd_offset = dfd_offset + len(dfd)
    end = kvd_offset + len(kvd)
    align = math.lcm(fmt.block_bytes, 4)
    offsets = [0] * len(levels)
    chunks = []
    for k in reversed(range(len(levels))):  # smallest level first in the file
        pad = -end % align
        chunks.append(b"\0" * pad)
        offsets[k] = end + pad
        chunks.append(levels[k])
        end = offsets[k] + len(levels[k])
    header = IDENTIFIER + struct.pack("<9I", fmt.vk_format, fmt.type_size, width, height, 0, 0, faces, len(levels), 0)
    header += struct.pack("<4I2Q", dfd_offset, len(dfd), kvd_offset if kvd else 0, len(kvd), 0, 0)
    index = b"".join(struct.pack("<3Q", offsets[k], len(levels[k]), len(levels[k])) for k in range(len(levels)))
    return [header + index + dfd + kvd, *chunks]


def ktx2_bytes(fmt: TexelFormat, width: int, height: int, levels: Sequence[bytes], cube: bool = False,
               writer: str = "bakekit") -> bytes:
    """A whole KTX2 file as one ``bytes`` (:func:`ktx2_chunks` joined)."""
    return b"".join(ktx2_chunks(fmt, width, height, levels, cube=cube, writer=writer))


def write_ktx2(path: str | os.PathLike, fmt: TexelFormat, width: int, height: int, levels: Sequence[bytes],
               cube: bool = False, writer: str = "bakekit") -> None:
    """Write the file of :func:`ktx2_chunks` to ``path`` atomically, piece by piece."""
    write_chunks_atomic(path, ktx2_chunks(fmt, width, height, levels, cube=cube, writer=writer))


def write_chunks_atomic(path: str | os.PathLike, chunks) -> None:
    """Write the bytes-like ``chunks`` one after the other to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            for chunk in chunks:
                fh.write(chunk)
