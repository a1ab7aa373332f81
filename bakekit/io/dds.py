"""DDS files with the DX10 header (Microsoft "DDS" programming guide: DDS_HEADER, DDS_HEADER_DXT10).

Layout: ``"DDS "``, the 124-byte ``DDS_HEADER`` (flags CAPS|HEIGHT|WIDTH|PIXELFORMAT|MIPMAPCOUNT and
LINEARSIZE for block formats or PITCH otherwise; pixel format FOURCC ``"DX10"``; caps TEXTURE, plus
COMPLEX|MIPMAP with several levels, COMPLEX and caps2 CUBEMAP with all six faces for a cube map), the
20-byte ``DDS_HEADER_DXT10`` (dxgiFormat, TEXTURE2D, TEXTURECUBE for a cube map, arraySize 1), then the data
**face by face, each face's levels largest first** (the DDS order, unlike KTX2's).

Rows: Direct3D's texture origin is the top-left, and its first row is v = 0 at the top, so 2-D images are
stored top row first, as bakekit holds them (CONVENTIONS.md §1); a GL consumer of a DDS flips t or the
rows. Cube faces are stored as GL uploads them (row 0 first, CONVENTIONS.md §4), the same face data
Direct3D's cube convention expects.
"""
from __future__ import annotations

import os
import struct
from collections.abc import Sequence

from ..errors import OptionError
from ..texformats import TexelFormat, level_byte_length
from .ktx2 import write_chunks_atomic

MAGIC = b"DDS "
DDSD_CAPS, DDSD_HEIGHT, DDSD_WIDTH, DDSD_PITCH = 0x1, 0x2, 0x4, 0x8
DDSD_PIXELFORMAT, DDSD_MIPMAPCOUNT, DDSD_LINEARSIZE = 0x1000, 0x20000, 0x80000
DDPF_FOURCC = 0x4
DDSCAPS_COMPLEX, DDSCAPS_TEXTURE, DDSCAPS_MIPMAP = 0x8, 0x1000, 0x400000
DDSCAPS2_CUBEMAP, DDSCAPS2_CUBEMAP_ALLFACES = 0x200, 0xFC00
D3D10_RESOURCE_DIMENSION_TEXTURE2D = 3
D3D10_RESOURCE_MISC_TEXTURECUBE = 0x4


def dds_chunks(fmt: TexelFormat, width: int, height: int, faces: Sequence[Sequence[bytes]]) -> list:
    """A whole DDS file as the list of bytes-like pieces to write one after the other. ``faces[f][k]``: face f's level k bytes (one face for a 2-D texture, six for a cube
    map in the order +X, -X, +Y, -Y, +Z, -Z), rows already in the order to store."""
    cube = len(faces) == 6
    if len(faces) not in (1, 6):
        raise OptionError(f"{len(faces)} faces: expected 1 or 6", "faces")
    if cube and width != height:
        raise OptionError(f"cube map faces must be square, got {width}x{height}", "width, height")
    levels = len(faces[0])
    for face in faces:
        if len(face) != levels:
            raise OptionError("every face needs the same number of levels", "faces")
        for k, data in enumerate(face):
            want = level_byte_length(fmt, max(1, width >> k), max(1, height >> k))
            if len(data) != want:
                raise OptionError(f"level {k} has {len(data)} bytes, expected {want}", "faces")
    flags = DDSD_CAPS | DDSD_HEIGHT | DDSD_WIDTH | DDSD_PIXELFORMAT | DDSD_MIPMAPCOUNT
    if fmt.compressed:
        flags |= DDSD_LINEARSIZE
        pitch = level_byte_length(fmt, width, height)
    else:
        flags |= DDSD_PITCH
        pitch = width * fmt.block_bytes
    caps = DDSCAPS_TEXTURE | (DDSCAPS_COMPLEX | DDSCAPS_MIPMAP if levels > 1 else 0) | (DDSCAPS_COMPLEX if cube else 0)
    caps2 = DDSCAPS2_CUBEMAP | DDSCAPS2_CUBEMAP_ALLFACES if cube else 0
    pixel_format = struct.pack("<II4s5I", 32, DDPF_FOURCC, b"DX10", 0, 0, 0, 0, 0)
    header = struct.pack("<7I11I", 124, flags, height, width, pitch, 0, levels, *([0] * 11))
    header += pixel_format + struct.pack("<5I", caps, caps2, 0, 0, 0)
    dx10 = struct.pack("<5I", fmt.dxgi_format, D3D10_RESOURCE_DIMENSION_TEXTURE2D,
                       D3D10_RESOURCE_MISC_TEXTURECUBE if cube else 0, 1, 0)
    return [MAGIC + header + dx10, *(level for face in faces for level in face)]


def dds_bytes(fmt: TexelFormat, width: int, height: int, faces: Sequence[Sequence[bytes]]) -> bytes:
    """A whole DDS file as one ``bytes`` (:func:`dds_chunks` joined)."""
    return b"".join(dds_chunks(fmt, width, height, faces))


def write_dds(path: str | os.PathLike, fmt: TexelFormat, width: int, height: int,
              faces: Sequence[Sequence[bytes]]) -> None:
    """Write the file of :func:`dds_chunks` to ``path`` atomically, piece by piece."""
    write_chunks_atomic(path, dds_chunks(fmt, width, height, faces))
