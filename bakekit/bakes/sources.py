"""Mesh sources of the mesh commands: a mesh file (:func:`bakekit.io.meshes.read_mesh`) or a built-in surface
(the teapot, :mod:`bakekit.surfaces`)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import OptionError


BUILTIN_TEAPOT = "teapot"


def builtin_names() -> tuple[str, ...]:
    """Names a source may be instead of a file: the teapot and :mod:`bakekit.surfaces`' surfaces."""
    names = [BUILTIN_TEAPOT]
    try:
        from .. import surfaces

        names += [n for n in getattr(surfaces, "SURFACES", {}) if n not in names]
    except ImportError:
        pass
    return tuple(names)


def load_source(source: str | os.PathLike, segments: tuple[int, int] | None = None, uv_scale=None):
    """A :class:`bakekit.io.meshes.MeshData` from a mesh file or a built-in surface name.

    ``segments``: tessellation ``(nu, nv)`` of a built-in surface (the teapot uses ``nu`` per patch side;
    default 8 for the teapot, 64 x 32 for surfaces). Files are read by :func:`bakekit.io.meshes.read_mesh`.
    ``uv_scale``: ``(su, sv)``, both positive: UVs are multiplied by them (a texture repeats su x sv times;
    tangents keep their directions).
    """
    mesh = _load_source(source, segments)
    if uv_scale is not None:
        su, sv = (float(x) for x in uv_scale)
        if not (su > 0 and sv > 0 and np.isfinite(su) and np.isfinite(sv)):
            raise OptionError(f"UV scales must be positive and finite, not {su:g},{sv:g}", "uv_scale")
        if mesh.uvs is not None:
            from dataclasses import replace

            mesh = replace(mesh, uvs=mesh.uvs * [su, sv])
    return mesh


def _load_source(source, segments):
    from ..io.meshes import MeshData, read_mesh

    text = str(source)
    if text == BUILTIN_TEAPOT:
        from ..teapot import teapot

        data = teapot(segments[0] if segments else 8)
        return MeshData(**data, path=Path("teapot"))
    path = Path(text)
    if path.exists() or path.suffix:
        return read_mesh(path)
    try:
        from ..surfaces import make_surface
    except ImportError:
        raise OptionError(f"{text!r} is not a mesh file, and built-in surfaces other than the teapot are not "
                          f"available", "SOURCE") from None
    try:
        surface = make_surface(text)
    except OptionError:
        raise OptionError(f"{text!r} is neither a mesh file nor a built-in surface "
                          f"({', '.join(builtin_names())})", "SOURCE") from None
    nu, nv = segments or (64, 32)
    data = surface.tessellate(nu, nv)
    return MeshData(positions=data["positions"], faces=data["faces"], normals=data.get("normals"),
                    uvs=data.get("uvs"), tangents=data.get("tangents"), path=Path(text))
