"""Wavefront OBJ reading and writing.

Writing: ``v`` (with ``r g b`` appended when there are colours, the common extension), ``vt``, ``vn`` and
``f a/a/a``, written with 17 significant digits. **OBJ cannot carry tangents**: a consumer of an OBJ must
regenerate MikkTSpace tangents (they come out identical from the same positions, normals and uvs); write
GLB when the exact tangents must travel.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .meshes import MeshData, _Part


def read_parts(p: Path) -> list[_Part]:
    """OBJ through trimesh's loader (its own keywords keep "v r g b" colours beside uvs)."""
    import trimesh

    with open(p, "rb") as fh:
        loaded = trimesh.exchange.obj.load_obj(fh, resolver=None)  # maintain_order=True drops quads' uvs
    parts = []
    for kwargs in loaded.get("geometry", {}).values():
        if kwargs.get("faces") is None or len(kwargs.get("faces", [])) == 0:
            continue
        uvs = getattr(kwargs.get("visual"), "uv", None)
        colors = kwargs.get("vertex_colors")
        if colors is not None:
            colors = np.asarray(colors)
            colors = colors / 255.0 if np.issubdtype(colors.dtype, np.integer) else colors.astype(np.float64)
            if len(colors) != len(kwargs["vertices"]):
                colors = None
        faces = kwargs["faces"]
        if not (isinstance(faces, np.ndarray) and faces.ndim == 2 and faces.shape[1] == 3):
            faces = trimesh.geometry.triangulate_quads(faces)  # quads (and mixed) to triangles
        mesh = MeshData(positions=kwargs["vertices"], faces=faces, normals=kwargs.get("vertex_normals"),
                        uvs=None if uvs is None or len(uvs) != len(kwargs["vertices"]) else uvs,
                        colors=colors, path=p)
        parts.append(_Part(mesh, np.eye(4)))
    return parts


def mesh_bytes(mesh: MeshData) -> bytes:
    lines = ["# written by bakekit: OBJ carries no tangents; regenerate MikkTSpace tangents from v/vt/vn"]
    v = mesh.positions if mesh.colors is None else np.hstack([mesh.positions, mesh.colors[:, :3]])
    lines.append(_rows("v", v))
    if mesh.uvs is not None:
        lines.append(_rows("vt", mesh.uvs))
    if mesh.normals is not None:
        lines.append(_rows("vn", mesh.normals))
    f = mesh.faces + 1
    if mesh.uvs is not None and mesh.normals is not None:
        pattern, cols = "f {0}/{0}/{0} {1}/{1}/{1} {2}/{2}/{2}", f
    elif mesh.uvs is not None:
        pattern, cols = "f {0}/{0} {1}/{1} {2}/{2}", f
    elif mesh.normals is not None:
        pattern, cols = "f {0}//{0} {1}//{1} {2}//{2}", f
    else:
        pattern, cols = "f {0} {1} {2}", f
    lines.append("\n".join(pattern.format(*row) for row in cols.tolist()))
    return ("\n".join(line for line in lines if line) + "\n").encode("ascii")


def _rows(tag: str, values: np.ndarray) -> str:
    return "\n".join(tag + " " + " ".join(repr(float(x)) for x in row) for row in values.tolist()) if len(values) \
        else ""
