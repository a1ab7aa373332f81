"""PLY reading and writing.

Writing: binary little-endian with a fixed header; extra vertex properties ``nx ny nz``, ``s t`` (uv),
``tx ty tz tw`` (tangent with sign) and ``red green blue [alpha]`` (uchar, rounded). Reading: a binary
file of triangles is read by numpy directly (``np.fromfile``); anything else (ASCII, polygons, extra
elements) goes through trimesh's parser with ``fix_texture=False``, so file order is kept. Both pick those
properties, and the other common uv names, from the vertex element.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .meshes import MeshData, _Part


_PLY_UV_NAMES = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))


def read_parts(p: Path) -> list[_Part]:
    """PLY: a fast numpy path for binary triangle files, else trimesh's parser, both in file order."""
    fast = _read_ply_binary_triangles(p)
    if fast is not None:
        return [_Part(fast, np.eye(4))]
    import trimesh

    with open(p, "rb") as fh:
        kwargs = trimesh.exchange.ply.load_ply(fh, fix_texture=False)
    if kwargs.get("faces") is None or "vertices" not in kwargs:
        raise MeshError(f"{p}: PLY file has no faces")
    vertex = kwargs["metadata"]["_ply_raw"]["vertex"]["data"]
    faces = kwargs["faces"]
    if not (isinstance(faces, np.ndarray) and faces.ndim == 2 and faces.shape[1] == 3):
        faces = trimesh.geometry.triangulate_quads(faces)  # quads and polygons to a fan of triangles
    mesh = _ply_mesh(vertex, np.asarray(kwargs["vertices"], dtype=np.float64), np.asarray(faces), p)
    if mesh.uvs is None and getattr(kwargs.get("visual"), "uv", None) is not None:
        # per-face "texcoord" lists, scattered to vertices by trimesh (a vertex shared across a uv seam
        # keeps one of its uvs: such files should be written with per-vertex uvs)
        corner_uv = np.asarray(kwargs["visual"].uv)
        if len(corner_uv) == mesh.n_vertices:
            mesh = replace(mesh, uvs=corner_uv)
    return [_Part(mesh, np.eye(4))]


def _ply_mesh(vertex: np.ndarray, positions: np.ndarray, faces: np.ndarray, p: Path) -> MeshData:
    """A MeshData from a PLY vertex element (structured array or dict of columns) and triangle indices."""
    names = set(vertex.keys()) if isinstance(vertex, dict) else set(vertex.dtype.names or ())

    def columns(*keys):
        return np.column_stack([np.asarray(vertex[k], dtype=np.float64) for k in keys])

    normals = columns("nx", "ny", "nz") if {"nx", "ny", "nz"} <= names else None
    uvs = next((columns(*k) for k in _PLY_UV_NAMES if set(k) <= names), None)
    tangents = columns("tx", "ty", "tz", "tw") if {"tx", "ty", "tz", "tw"} <= names else None
    colors = None
    rgb = [k for k in ("red", "green", "blue", "alpha") if k in names]
    if len(rgb) >= 3:
        colors = columns(*rgb)
        kind = np.asarray(vertex[rgb[0]]).dtype
        if np.issubdtype(kind, np.integer):
            colors /= float(np.iinfo(kind).max)
    return MeshData(positions=positions, faces=faces, normals=normals, uvs=uvs, tangents=tangents,
                    colors=colors, path=p)


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _read_ply_binary_triangles(p: Path) -> MeshData | None:
    """Read a binary PLY of scalar vertex properties and triangle faces with numpy alone (no trimesh).

    Returns None for anything else (ASCII, polygons, extra elements or face properties), which the
    trimesh path then reads. A file shorter than its header promises is a :class:`MeshError`.
    """
    with open(p, "rb") as fh:
        head = fh.read(65536)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return None
    body_start = head.index(b"\n", end) + 1
    lines = head[:end].decode("ascii", "replace").splitlines()
    order = None
    elements: list[list] = []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(words[1])
        elif words[0] == "element":
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
    if order is None or [e[0] for e in elements] != ["vertex", "face"]:
        return None
    (_, n_vertices, vprops), (_, n_faces, fprops) = elements
    if any(prop[0] == "list" or prop[0] not in _PLY_TYPES for prop in vprops):
        return None
    if len(fprops) != 1 or fprops[0][0] != "list" or fprops[0][1] not in _PLY_TYPES or fprops[0][2] not in _PLY_TYPES:
        return None
    vdtype = np.dtype([(prop[1], order + _PLY_TYPES[prop[0]]) for prop in vprops])
    fdtype = np.dtype([("n", order + _PLY_TYPES[fprops[0][1]]), ("i", order + _PLY_TYPES[fprops[0][2]], (3,))])
    need = body_start + vdtype.itemsize * n_vertices + fdtype.itemsize * n_faces
    size = p.stat().st_size
    if size < need:
        raise MeshError(f"{p}: PLY file is truncated ({size} bytes, the header describes {need})")
    with open(p, "rb") as fh:
        fh.seek(body_start)
        vertex = np.fromfile(fh, dtype=vdtype, count=n_vertices)
        face = np.fromfile(fh, dtype=fdtype, count=n_faces)
    if n_faces and not (face["n"] == 3).all():
        return None  # polygons: trimesh triangulates
    if not {"x", "y", "z"} <= set(vdtype.names):
        raise MeshError(f"{p}: PLY vertices have no x, y, z")
    positions = np.column_stack([vertex["x"], vertex["y"], vertex["z"]]).astype(np.float64)
    return _ply_mesh(vertex, positions, face["i"].astype(np.int64), p)


def mesh_bytes(mesh: MeshData) -> bytes:
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    columns = [mesh.positions]
    if mesh.normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
        columns.append(mesh.normals)
    if mesh.uvs is not None:
        fields += [("s", "<f4"), ("t", "<f4")]
        columns.append(mesh.uvs)
    if mesh.tangents is not None:
        fields += [("tx", "<f4"), ("ty", "<f4"), ("tz", "<f4"), ("tw", "<f4")]
        columns.append(mesh.tangents)
    names = [f for f, _ in fields]
    vertex = np.zeros(mesh.n_vertices, dtype=fields + ([("red", "u1"), ("green", "u1"), ("blue", "u1")]
                                                       + ([("alpha", "u1")] if mesh.colors is not None
                                                          and mesh.colors.shape[1] == 4 else [])
                                                       if mesh.colors is not None else []))
    values = np.hstack(columns)
    for i, name in enumerate(names):
        vertex[name] = values[:, i]
    if mesh.colors is not None:
        q = np.clip(np.floor(np.clip(mesh.colors, 0.0, 1.0) * 255.0 + 0.5), 0, 255).astype(np.uint8)
        for i, name in enumerate(("red", "green", "blue", "alpha")[: mesh.colors.shape[1]]):
            vertex[name] = q[:, i]
    face = np.zeros(mesh.n_faces, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = mesh.faces
    ply_types = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", "comment written by bakekit",
              f"element vertex {mesh.n_vertices}"]
    header += [f"property {ply_types[vertex.dtype[name].str.replace('|', '')]} {name}"
               for name in vertex.dtype.names]
    header += [f"element face {mesh.n_faces}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vertex.tobytes() + face.tobytes()
