"""Reading and writing triangle meshes: OBJ, PLY, STL, OFF through trimesh; glTF/GLB and the writers our own.

In memory a mesh is a :class:`MeshData` of plain float64/int64 arrays, one row per vertex; a vertex is
a unique combination of position, normal, uv (and tangent), so UV seams and hard edges are duplicated
vertices, exactly as a GPU draws them. Reading never merges or welds vertices the file keeps apart
(trimesh is called with ``process=False``); PLY and glTF keep the file's vertex order, OBJ comes out with
one vertex per distinct ``v/vt/vn`` combination in trimesh's order (its order-keeping mode loses the uvs
of quads).

UVs are OpenGL/OBJ v-up in memory (CONVENTIONS.md §1). glTF stores v down: the glTF reader converts
with ``v = 1 - v_gltf`` on load and the writer converts back on save, nowhere else.

Why some of this is our own and not trimesh's:

* **glTF/GLB reading**: trimesh 4.x drops ``TEXCOORD_0`` from a primitive that has no material and
  ignores ``TANGENT``; the reader here parses the JSON and binary chunks itself (accessors with strides,
  normalised integers, the node hierarchy with matrix or TRS transforms, data-URI and external buffers).
  Sparse accessors and Draco/meshopt compression are refused with a :class:`MeshError`.
* **GLB/glTF writing**: trimesh's exporter does not write ``TANGENT`` and its JSON order is not
  guaranteed; the writer here emits one buffer (JSON chunk with sorted keys and no timestamp, then the
  BIN chunk, each 4-byte aligned), so identical input gives identical bytes.
* **PLY writing**: binary little-endian with a fixed header; extra vertex properties ``nx ny nz``,
  ``s t`` (uv), ``tx ty tz tw`` (tangent with sign) and ``red green blue [alpha]`` (uchar, rounded).
  PLY reading: a binary file of triangles is read by numpy directly (``np.fromfile``, tens of
  milliseconds for half a million triangles, and no 0.7 s trimesh import); anything else (ASCII,
  polygons, extra elements) goes through trimesh's parser with ``fix_texture=False``, so file order is
  kept. Both pick those properties, and the other common uv names, from the vertex element.
* **OBJ writing**: ``v`` (with ``r g b`` appended when there are colours, the common extension),
  ``vt``, ``vn`` and ``f a/a/a``, written with 17 significant digits. **OBJ cannot carry tangents**: a
  consumer of an OBJ must regenerate MikkTSpace tangents (they come out identical from the same
  positions, normals and uvs); write GLB when the exact tangents must travel.

Scenes (several objects, glTF nodes) are concatenated into one mesh with each node's world transform
applied: positions by the matrix, normals by its inverse transpose, tangent xyz by its linear part, and a
transform with a negative determinant reverses the winding and negates tangent w.
"""
from __future__ import annotations

import base64
import json
import os
import struct
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..conventions import gl_uv_to_gltf, gltf_uv_to_gl
from ..errors import MeshError
from .paths import atomic_path, check_readable_file

READ_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
WRITE_EXTENSIONS = (".glb", ".gltf", ".ply", ".obj")


@dataclass
class MeshData:
    """A triangle mesh as arrays.

    ``positions``: ``(V, 3) float64``. ``faces``: ``(F, 3) int64``, counter-clockwise is the front.
    ``normals``: ``(V, 3) float64`` or None. ``uvs``: ``(V, 2) float64`` or None, OpenGL v-up (§1).
    ``tangents``: ``(V, 4) float64`` or None, xyz unit, w = +1 or -1 (§7). ``colors``: ``(V, 3|4) float64``
    in [0, 1] or None. ``path``: the file it came from, if any.
    """

    positions: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None
    tangents: np.ndarray | None = None
    colors: np.ndarray | None = None
    path: Path | None = None

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64).reshape(-1, 3)
        n = len(self.positions)
        for name, width in (("normals", (3,)), ("uvs", (2,)), ("tangents", (4,)), ("colors", (3, 4))):
            value = getattr(self, name)
            if value is None:
                continue
            value = np.ascontiguousarray(value, dtype=np.float64)
            if value.ndim != 2 or value.shape[0] != n or value.shape[1] not in width:
                raise MeshError(f"{self.path or 'mesh'}: {name} have shape {value.shape}, expected ({n}, "
                                f"{'|'.join(map(str, width))})")
            setattr(self, name, value)

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def corner(self, name: str) -> np.ndarray:
        """A per-vertex attribute gathered per corner: ``(F, 3, K)``."""
        return getattr(self, name)[self.faces]


# ---------------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------------
def read_mesh(path: str | os.PathLike) -> MeshData:
    """Read a triangle mesh (OBJ, PLY, STL, OFF, GLB, glTF) into :class:`MeshData`.

    Raises :class:`MeshError` naming the file when it cannot be read, has no triangles, has non-finite
    vertex positions (NaN, inf) or face indices out of range. Quads and polygons are triangulated by the
    loader. Attributes absent from the file are None; where a scene's parts disagree (one has uvs,
    another not) the attribute is dropped for the whole mesh, except colours (missing ones are white).
    """
    p = check_readable_file(path, "mesh")
    ext = p.suffix.lower()
    if ext not in READ_EXTENSIONS:
        raise MeshError(f"{p}: unknown mesh format {ext or '(no extension)'}; "
                        f"expected one of {', '.join(READ_EXTENSIONS)}")
    if p.stat().st_size == 0:
        raise MeshError(f"{p}: empty file")
    try:
        with warnings.catch_warnings():  # trimesh's own RuntimeWarnings are not the user's business
            warnings.simplefilter("ignore")
            if ext in (".glb", ".gltf"):
                parts = _read_gltf_parts(p)
            elif ext == ".ply":
                parts = _read_ply_parts(p)
            else:
                parts = _read_trimesh_parts(p)
    except MeshError:
        raise
    except Exception as exc:  # noqa: BLE001 - a parser's failure of any kind is an unreadable file
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MeshError(f"{p}: cannot read mesh: {text}") from None
    mesh = _concatenate(parts, p)
    return validate_mesh(mesh, p)


def validate_mesh(mesh: MeshData, where=None) -> MeshData:
    """Raise :class:`MeshError` for a mesh with no faces, non-finite positions or bad indices."""
    where = where or mesh.path or "mesh"
    if mesh.n_faces == 0 or mesh.n_vertices == 0:
        raise MeshError(f"{where}: mesh has no triangles")
    bad = ~np.isfinite(mesh.positions).all(axis=1)
    if bad.any():
        raise MeshError(f"{where}: {int(bad.sum())} vertices have non-finite (NaN or inf) positions, "
                        f"the first is vertex {int(np.flatnonzero(bad)[0])}")
    if mesh.faces.min() < 0 or mesh.faces.max() >= mesh.n_vertices:
        raise MeshError(f"{where}: face indices run outside the {mesh.n_vertices} vertices")
    for name in ("normals", "uvs", "tangents", "colors"):
        value = getattr(mesh, name)
        if value is not None and not np.isfinite(value).all():
            raise MeshError(f"{where}: non-finite {name[:-1]} values")
    return mesh


@dataclass
class _Part:
    mesh: MeshData
    matrix: np.ndarray  # (4, 4) world transform


def _concatenate(parts: list[_Part], path: Path) -> MeshData:
    parts = [q for q in parts if q.mesh.n_faces > 0]
    if not parts:
        raise MeshError(f"{path}: mesh has no triangles")
    meshes = [_transformed(q.mesh, q.matrix) for q in parts]

    def stack(name, fill=None):
        values = [getattr(m, name) for m in meshes]
        if all(v is None for v in values):
            return None
        if fill is None and any(v is None for v in values):
            return None
        width = max(v.shape[1] for v in values if v is not None)
        out = []
        for m, v in zip(meshes, values):
            if v is None:
                v = np.full((m.n_vertices, width), fill)
            elif v.shape[1] < width:  # RGB beside RGBA: opaque alpha
                v = np.hstack([v, np.ones((len(v), width - v.shape[1]))])
            out.append(v)
        return np.vstack(out)

    offsets = np.cumsum([0] + [m.n_vertices for m in meshes[:-1]])
    return MeshData(
        positions=np.vstack([m.positions for m in meshes]),
        faces=np.vstack([m.faces + o for m, o in zip(meshes, offsets)]),
        normals=stack("normals"), uvs=stack("uvs"), tangents=stack("tangents"), colors=stack("colors", 1.0),
        path=path,
    )


def _transformed(mesh: MeshData, matrix: np.ndarray) -> MeshData:
    if np.array_equal(matrix, np.eye(4)):
        return mesh
    linear = matrix[:3, :3]
    positions = mesh.positions @ linear.T + matrix[:3, 3]
    normals = tangents = None
    det = np.linalg.det(linear)
    if mesh.normals is not None:
        normals = _unit_rows(mesh.normals @ np.linalg.inv(linear))  # n' = M^-T n, as rows: n M^-1
    if mesh.tangents is not None:
        tangents = np.hstack([_unit_rows(mesh.tangents[:, :3] @ linear.T),
                              mesh.tangents[:, 3:] * (1.0 if det >= 0 else -1.0)])
    faces = mesh.faces if det >= 0 else mesh.faces[:, ::-1]
    return replace(mesh, positions=positions, faces=faces, normals=normals, tangents=tangents)


def _unit_rows(v: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def _read_trimesh_parts(p: Path) -> list[_Part]:
    """OBJ, STL, OFF through trimesh, scene graph flattened with world transforms."""
    import trimesh

    if p.suffix.lower() == ".obj":  # the loader's own keywords keep "v r g b" colours beside uvs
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

    scene = trimesh.load(str(p), process=False, force="scene")
    parts = []
    for node in scene.graph.nodes_geometry:
        matrix, name = scene.graph[node]
        geom = scene.geometry[name]
        if not isinstance(geom, trimesh.Trimesh):
            continue
        parts.append(_Part(_from_trimesh(geom, p), np.asarray(matrix, dtype=np.float64)))
    return parts


def _from_trimesh(geom, p: Path) -> MeshData:
    normals = np.asarray(geom.vertex_normals) if "vertex_normals" in geom._cache else None
    uvs = getattr(geom.visual, "uv", None)
    colors = None
    if geom.visual.kind == "vertex":
        colors = np.asarray(geom.visual.vertex_colors, dtype=np.float64) / 255.0
    elif geom.visual.kind == "texture" and "color" in getattr(geom.visual, "vertex_attributes", {}):
        colors = np.asarray(geom.visual.vertex_attributes["color"], dtype=np.float64) / 255.0
    if uvs is not None and len(uvs) != len(geom.vertices):
        uvs = None
    return MeshData(positions=np.asarray(geom.vertices), faces=np.asarray(geom.faces), normals=normals,
                    uvs=None if uvs is None else np.asarray(uvs), colors=colors, path=p)


_PLY_UV_NAMES = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))


def _read_ply_parts(p: Path) -> list[_Part]:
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


# glTF -----------------------------------------------------------------------------------------------
_GLTF_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
                    5126: np.float32}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC, _CHUNK_JSON, _CHUNK_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942


def _read_gltf_parts(p: Path) -> list[_Part]:
    data = p.read_bytes()
    glb_bin = None
    if data[:4] == b"glTF":
        magic, version, length = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise MeshError(f"{p}: GLB version {version}, only glTF 2.0 is supported")
        offset, doc = 12, None
        while offset + 8 <= min(length, len(data)):
            chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
            chunk = data[offset + 8: offset + 8 + chunk_len]
            if chunk_type == _CHUNK_JSON:
                doc = json.loads(chunk.decode("utf-8"))
            elif chunk_type == _CHUNK_BIN and glb_bin is None:
                glb_bin = chunk
            offset += 8 + chunk_len
        if doc is None:
            raise MeshError(f"{p}: GLB file has no JSON chunk")
    else:
        doc = json.loads(data.decode("utf-8"))
    required = set(doc.get("extensionsRequired", []))
    if required:
        raise MeshError(f"{p}: glTF needs unsupported extensions {', '.join(sorted(required))}")

    buffers = []
    for i, buf in enumerate(doc.get("buffers", [])):
        uri = buf.get("uri")
        if uri is None:
            if glb_bin is None:
                raise MeshError(f"{p}: glTF buffer {i} has no data")
            buffers.append(glb_bin)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            from urllib.parse import unquote

            buffers.append((p.parent / unquote(uri)).read_bytes())

    cache: dict[int, np.ndarray] = {}

    def accessor(index: int) -> np.ndarray:
        if index in cache:
            return cache[index]
        acc = doc["accessors"][index]
        if "sparse" in acc:
            raise MeshError(f"{p}: sparse glTF accessors are not supported")
        dtype = np.dtype(_GLTF_COMPONENTS[acc["componentType"]]).newbyteorder("<")
        width, count = _GLTF_WIDTH[acc["type"]], acc["count"]
        if "bufferView" not in acc:
            out = np.zeros((count, width), dtype=np.float64)
        else:
            view = doc["bufferViews"][acc["bufferView"]]
            raw = buffers[view["buffer"]]
            start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
            item = dtype.itemsize * width
            stride = view.get("byteStride", item)
            if count and start + stride * (count - 1) + item > len(raw):
                raise MeshError(f"{p}: glTF accessor {index} runs past the end of its buffer")
            flat = np.frombuffer(raw, dtype=np.uint8, count=stride * (count - 1) + item if count else 0,
                                 offset=start)
            rows = np.lib.stride_tricks.as_strided(flat, shape=(count, item), strides=(stride, 1)) if count \
                else np.zeros((0, item), np.uint8)
            out = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
            if acc.get("normalized") and np.issubdtype(dtype, np.integer):
                out = np.maximum(out.astype(np.float64) / np.iinfo(dtype).max, -1.0)
            else:
                out = out.astype(np.float64) if dtype.kind == "f" else out.astype(np.int64)
        cache[index] = out
        return out

    def primitive_mesh(prim) -> MeshData | None:
        mode = prim.get("mode", 4)
        attrs = prim["attributes"]
        if "POSITION" not in attrs or mode not in (4, 5, 6):
            return None
        positions = accessor(attrs["POSITION"]).astype(np.float64)
        n = len(positions)
        index = accessor(prim["indices"]).reshape(-1).astype(np.int64) if "indices" in prim \
            else np.arange(n, dtype=np.int64)
        if mode == 4:
            faces = index[: len(index) // 3 * 3].reshape(-1, 3)
        elif mode == 5:  # strip: alternate winding
            k = np.arange(max(len(index) - 2, 0))
            faces = np.column_stack([index[k], index[k + 1 + (k % 2)], index[k + 2 - (k % 2)]])
        else:  # fan
            k = np.arange(1, max(len(index) - 1, 1))
            faces = np.column_stack([np.full(len(k), index[0]), index[k], index[k + 1]])
        uvs = None
        if "TEXCOORD_0" in attrs:
            uvs = gltf_uv_to_gl(accessor(attrs["TEXCOORD_0"]))  # glTF v-down to OpenGL v-up (§1)
        colors = accessor(attrs["COLOR_0"]).astype(np.float64) if "COLOR_0" in attrs else None
        return MeshData(positions=positions, faces=faces,
                        normals=accessor(attrs["NORMAL"]).astype(np.float64) if "NORMAL" in attrs else None,
                        uvs=uvs,
                        tangents=accessor(attrs["TANGENT"]).astype(np.float64) if "TANGENT" in attrs else None,
                        colors=colors, path=p)

    nodes = doc.get("nodes", [])
    parts: list[_Part] = []

    def visit(node_index: int, parent: np.ndarray, depth: int):
        if depth > 256:
            raise MeshError(f"{p}: glTF node hierarchy is cyclic or too deep")
        node = nodes[node_index]
        world = parent @ _node_matrix(node)
        if "mesh" in node:
            for prim in doc["meshes"][node["mesh"]].get("primitives", []):
                m = primitive_mesh(prim)
                if m is not None:
                    parts.append(_Part(m, world))
        for child in node.get("children", []):
            visit(child, world, depth + 1)

    scenes = doc.get("scenes")
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
    else:
        children = {c for node in nodes for c in node.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    for root in roots:
        visit(root, np.eye(4), 0)
    if not nodes and doc.get("meshes"):  # meshes without nodes: take them as they are
        for mesh in doc["meshes"]:
            for prim in mesh.get("primitives", []):
                m = primitive_mesh(prim)
                if m is not None:
                    parts.append(_Part(m, np.eye(4)))
    return parts


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major in glTF
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    rotation = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = rotation * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)[None, :]
    m[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return m


# ---------------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------------
def write_mesh(path: str | os.PathLike, mesh: MeshData) -> dict:
    """Write ``mesh`` atomically and deterministically; the format comes from the extension.

    ``.glb`` / ``.gltf`` (embedded base64 buffer): POSITION, NORMAL, TEXCOORD_0 (v flipped to glTF's
    v-down), TANGENT (vec4) and COLOR_0 when present, float32, uint32 indices. ``.ply``: binary
    little-endian with normals, uvs (``s t``), tangents (``tx ty tz tw``) and colours (uchar).
    ``.obj``: positions (with colours appended), uvs, normals; OBJ cannot carry tangents.

    Returns ``{"path", "vertices", "faces", "bytes"}``.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in WRITE_EXTENSIONS:
        from ..errors import OptionError

        raise OptionError(f"{p}: cannot write mesh format {ext or '(no extension)'}; "
                          f"expected one of {', '.join(WRITE_EXTENSIONS)}")
    validate_mesh(mesh, p)
    if ext == ".glb":
        data = _gltf_bytes(mesh, binary=True)
    elif ext == ".gltf":
        data = _gltf_bytes(mesh, binary=False)
    elif ext == ".ply":
        data = _ply_bytes(mesh)
    else:
        data = _obj_bytes(mesh)
    with atomic_path(p) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    return {"path": str(p), "vertices": mesh.n_vertices, "faces": mesh.n_faces, "bytes": len(data)}


def _gltf_bytes(mesh: MeshData, binary: bool) -> bytes:
    blobs: list[bytes] = []
    views: list[dict] = []
    accessors: list[dict] = []
    offset = 0

    def add(array: np.ndarray, kind: str, component: int, target: int, minmax: bool = False) -> int:
        nonlocal offset
        raw = np.ascontiguousarray(array).tobytes()
        views.append({"buffer": 0, "byteLength": len(raw), "byteOffset": offset, "target": target})
        pad = (-len(raw)) % 4
        blobs.append(raw + b"\x00" * pad)
        offset += len(raw) + pad
        acc = {"bufferView": len(views) - 1, "componentType": component, "count": int(len(array)), "type": kind}
        if minmax:
            acc["min"] = [float(x) for x in array.min(axis=0)]
            acc["max"] = [float(x) for x in array.max(axis=0)]
        accessors.append(acc)
        return len(accessors) - 1

    f32 = np.float32
    attributes = {"POSITION": add(mesh.positions.astype("<f4"), "VEC3", 5126, 34962, minmax=True)}
    if mesh.normals is not None:
        attributes["NORMAL"] = add(mesh.normals.astype("<f4"), "VEC3", 5126, 34962)
    if mesh.uvs is not None:
        uv = gl_uv_to_gltf(mesh.uvs)  # OpenGL v-up to glTF v-down (§1)
        attributes["TEXCOORD_0"] = add(uv.astype("<f4"), "VEC2", 5126, 34962)
    if mesh.tangents is not None:
        attributes["TANGENT"] = add(mesh.tangents.astype("<f4"), "VEC4", 5126, 34962)
    if mesh.colors is not None:
        colors = np.clip(mesh.colors, 0.0, 1.0).astype(f32)
        attributes["COLOR_0"] = add(colors.astype("<f4"), "VEC3" if colors.shape[1] == 3 else "VEC4", 5126, 34962)
    indices = add(mesh.faces.reshape(-1).astype("<u4"), "SCALAR", 5125, 34963)
    body = b"".join(blobs)
    buffer = {"byteLength": len(body)}
    if not binary:
        buffer["uri"] = "data:application/octet-stream;base64," + base64.b64encode(body).decode("ascii")
    doc = {
        "asset": {"generator": "bakekit", "version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": attributes, "indices": indices, "mode": 4, "material": 0}]}],
        # a plain material: glTF readers (trimesh among them) read TEXCOORD_0 only for a primitive with one
        "materials": [{"doubleSided": False, "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                                                      "metallicFactor": 0.0,
                                                                      "roughnessFactor": 1.0}}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [buffer],
    }
    text = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode("utf-8")
    if not binary:
        return text + b"\n"
    text += b" " * ((-len(text)) % 4)
    total = 12 + 8 + len(text) + 8 + len(body)
    return b"".join([
        struct.pack("<III", _GLB_MAGIC, 2, total),
        struct.pack("<II", len(text), _CHUNK_JSON), text,
        struct.pack("<II", len(body), _CHUNK_BIN), body,
    ])


def _ply_bytes(mesh: MeshData) -> bytes:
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


def _obj_bytes(mesh: MeshData) -> bytes:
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


# ---------------------------------------------------------------------------------------------------
# Helpers the bakes share
# ---------------------------------------------------------------------------------------------------
def split_vertices_by_corner(mesh: MeshData, corner_tangents: np.ndarray) -> MeshData:
    """Duplicate vertices whose corners carry different tangents, so a per-vertex tangent is exact.

    ``corner_tangents``: ``(F, 3, 4)`` per-corner tangents (MikkTSpace's output, §7). Returns a new mesh
    whose ``tangents`` hold them per vertex; each new vertex copies its original's other attributes.
    Vertices come out ordered by original index, then by tangent value (deterministic); a vertex whose
    corners all agree keeps a single copy.
    """
    corner_tangents = np.asarray(corner_tangents, dtype=np.float64).reshape(-1, 3, 4)
    if corner_tangents.shape[0] != mesh.n_faces:
        raise MeshError(f"{mesh.path or 'mesh'}: {corner_tangents.shape[0]} faces of tangents for "
                        f"{mesh.n_faces} faces")
    vid = mesh.faces.reshape(-1)
    t = corner_tangents.reshape(-1, 4)
    keys = np.column_stack([vid.astype(np.float64), t])
    keys = keys + 0.0  # -0.0 and 0.0 are the same tangent
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    source = unique[:, 0].astype(np.int64)

    def take(a):
        return None if a is None else a[source]

    return MeshData(positions=mesh.positions[source], faces=inverse.reshape(-1, 3), normals=take(mesh.normals),
                    uvs=take(mesh.uvs), tangents=unique[:, 1:], colors=take(mesh.colors), path=mesh.path)


def face_normals(positions: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals ``(F, 3)`` and face areas ``(F,)``; a degenerate face gets (0, 0, 0) and area 0."""
    p = np.asarray(positions, dtype=np.float64)[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    n = np.divide(cross, double_area[:, None], out=np.zeros_like(cross), where=double_area[:, None] > 0)
    return n, 0.5 * double_area


def smooth_normals(positions: np.ndarray, faces: np.ndarray,
                   fallback: tuple[float, float, float] | None = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Area-weighted vertex normals ``(V, 3)``, welded across vertices with exactly equal positions.

    Welding by position means a UV seam (duplicated vertices) is not a hard edge. A vertex touched only
    by degenerate faces gets ``fallback``, (0, 0, 1) by default so nothing downstream sees NaN;
    ``fallback=None`` leaves it (0, 0, 0), for callers that define their own result there.
    """
    positions = np.asarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    _, weld = np.unique(positions + 0.0, axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    p = positions[faces]
    area_normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # |.| = 2 area: area weighting
    corner_vertex = weld[faces].reshape(-1)
    corner_normal = np.repeat(area_normal, 3, axis=0)
    total = np.column_stack([np.bincount(corner_vertex, weights=corner_normal[:, k], minlength=weld.max() + 1)
                             for k in range(3)])
    n = total[weld]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    if fallback is not None:
        out[length[:, 0] == 0] = fallback
    return out
