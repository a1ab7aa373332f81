"""GPU texture files (``.ktx2``, ``.dds``): a mip chain of arrays packed to one format and written atomically.

Row order is the container's business (see :mod:`bakekit.io.ktx2` and :mod:`bakekit.io.dds`): a 2-D level
is given as bakekit holds images (row 0 the top, v up) and written bottom row first in KTX2 (first row
t = 0, ``KTXorientation`` "ru") and top row first in DDS (Direct3D's v = 0); cube faces are written row 0
first in both.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import OptionError
from ..texformats import pack_level, texel_format
from .dds import write_dds
from .ktx2 import write_ktx2

CONTAINERS = {".ktx2": "ktx2", ".dds": "dds"}


def container_for(path: str | os.PathLike) -> str | None:
    """``"ktx2"`` or ``"dds"`` from the extension of ``path`` (any case), else None."""
    return CONTAINERS.get(Path(path).suffix.lower())


def stores_bottom_up(path: str | os.PathLike, cube: bool = False) -> bool:
    """Whether :func:`write_texture` stores a level's rows bottom row first (a 2-D level in a KTX2 file), so a
    caller may hold them that way (a row-reversed view) and spare the writer a copy."""
    return container_for(path) == "ktx2" and not cube


def write_texture(path: str | os.PathLike, levels: Sequence[np.ndarray], texture_format: str,
                  cube: bool = False) -> None:
    """Write a mip chain to a KTX2 or DDS file chosen by the extension of ``path``.

    ``levels[k]``: ``(H_k, W_k, C)`` (2-D) or ``(6, N_k, N_k, C)`` (cube map, faces +X -X +Y -Y +Z -Z),
    sizes by GL's floor rule from level 0. Values as :func:`bakekit.texformats.pack_level` takes them:
    [0, 1] for unorm and block formats, linear for float formats.
    """
    container = container_for(path)
    if container is None:
        raise OptionError(f"{path}: a GPU texture needs a .ktx2 or .dds extension", "output")
    fmt = texel_format(texture_format)
    if fmt.compressed:
        from ..blockcompress import check_encoder

        check_encoder(fmt.name)
    arrays = [np.asarray(level) for level in levels]
    if not arrays:
        raise OptionError("no levels to write", "levels")
    face_axis = 1 if cube else 0
    height, width = arrays[0].shape[face_axis:face_axis + 2]
    for k, a in enumerate(arrays):
        want = (max(1, height >> k), max(1, width >> k))
        if a.shape[face_axis:face_axis + 2] != want or (cube and a.shape[0] != 6):
            raise OptionError(f"level {k} has shape {a.shape}, expected {'6 faces of ' if cube else ''}{want}",
                              "levels")
    writer = f"bakekit {__version__}"
    if container == "ktx2":
        if cube:
            data = [b"".join(pack_level(face, fmt) for face in a) for a in arrays]
        else:
            data = [pack_level(a[::-1], fmt) for a in arrays]  # bottom row (t = 0) first (stores_bottom_up)
        write_ktx2(path, fmt, width, height, data, cube=cube, writer=writer)
    else:
        faces = [[pack_level(a[f], fmt) for a in arrays] for f in range(6)] if cube else [[pack_level(a, fmt)
                                                                                          for a in arrays]]
        write_dds(path, fmt, width, height, faces)


def mip_level_paths(path: str | os.PathLike, levels: int) -> list[Path]:
    """One file per level: ``name.ext`` for level 0, then ``name.mip1.ext``, ``name.mip2.ext`` ..."""
    p = Path(path)
    return [p] + [p.with_name(f"{p.stem}.mip{k}{p.suffix}") for k in range(1, levels)]


def write_mipmapped_exr(path: str | os.PathLike, levels: Sequence[np.ndarray], depth: str = "half",
                        compression: str = "zip", channel_names: tuple[str, ...] | None = None) -> dict:
    """A tiled, MIP-mapped OpenEXR file (64x64 tiles, level mode MIPMAP_LEVELS, rounding mode ROUND_DOWN, so
    its level sizes are GL's floor rule) holding ``levels[k]`` ``(H_k, W_k, C)`` as they should be stored.

    Written through OpenImageIO (``textureformat`` "Plain Texture", each level after the first appended with
    ``AppendMIPLevel``), atomically; no time stamp. Returns the output info of level 0 plus ``"levels"``.
    """
    from ..errors import ImageIOError
    from .images import _error_text, _oiio, default_channel_names
    from .paths import atomic_path

    oiio = _oiio()
    arrays = [np.ascontiguousarray(np.asarray(a, dtype=np.float32)) for a in levels]
    arrays = [a[..., None] if a.ndim == 2 else a for a in arrays]
    h, w, c = arrays[0].shape
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.supports("mipmap"):
            raise ImageIOError(f"{path}: OpenImageIO cannot write a MIP-mapped EXR here: {_error_text()}")
        try:
            for k, a in enumerate(arrays):
                spec = oiio.ImageSpec(a.shape[1], a.shape[0], c, {"half": "half", "float": "float"}[depth])
                spec.channelnames = channel_names or default_channel_names(c)
                spec.tile_width = spec.tile_height = 64
                spec.attribute("DateTime", "")
                spec.attribute("compression", compression)
                spec.attribute("textureformat", "Plain Texture")
                spec.attribute("openexr:roundingmode", 0)  # ROUND_DOWN: floor(n / 2^k), as GL
                spec.attribute("oiio:ColorSpace", "raw")
                if not out.open(str(tmp), spec, "create" if k == 0 else "AppendMIPLevel"):
                    raise ImageIOError(f"{path}: cannot open level {k} for writing: {_error_text(out)}")
                if not out.write_image(a):
                    raise ImageIOError(f"{path}: cannot write level {k}: {_error_text(out)}")
        finally:
            closed = out.close()
        if not closed:
            raise ImageIOError(f"{path}: cannot finish writing: {_error_text(out)}")
        del out
        size = tmp.stat().st_size
    return {"path": str(path), "width": w, "height": h, "channels": c, "depth": depth, "bytes": size,
            "levels": len(arrays)}
