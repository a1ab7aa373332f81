"""Reading and writing triangle meshes: the in-memory form and the dispatch by file format.

In memory a mesh is a :class:`MeshData` of plain float64/int64 arrays, one row per vertex; a vertex is
a unique combination of position, normal, uv (and tangent), so UV seams and hard edges are duplicated
vertices, exactly as a GPU draws them. Reading never merges or welds vertices the file keeps apart
(trimesh is called with ``process=False``); PLY and glTF keep the file's vertex order, OBJ comes out with
one vertex per distinct ``v/vt/vn`` combination in trimesh's order (its order-keeping mode loses the uvs
of quads).

UVs are OpenGL/OBJ v-up in memory (CONVENTIONS.md §1). glTF stores v down: the glTF reader converts
with ``v = 1 - v_gltf`` on load and the writer converts back on save, nowhere else.

Formats live one per module: :mod:`bakekit.io.gltf` (GLB/glTF, bakekit's own reader and writer),
:mod:`bakekit.io.ply`, :mod:`bakekit.io.obj` (OBJ and ASCII PLY numbers through the compiled byte scan
:mod:`bakekit._objparse` where it applies); STL and OFF go through trimesh here, the only formats that
import it. This module keeps
:class:`MeshData` (defined in :mod:`bakekit.io.meshdata`, so the format modules share it without an import
cycle), the dispatch by extension (:func:`read_mesh`, :func:`write_mesh`) and validation.
Mesh geometry (normals, vertex splitting) is :mod:`bakekit.geometry`, re-exported here.

Scenes (several objects, glTF nodes) are concatenated into one mesh with each node's world transform
applied: positions by the matrix, normals by its inverse transpose, tangent xyz by its linear part, and a
transform with a negative determinant reverses the winding and negates tangent w.
"""
from __future__ import annotations


import os
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import MeshError
from ..geometry import face_normals, smooth_normals, split_vertices_by_corner  # noqa: F401 (re-exported)
from .meshdata import MeshData, _Part
from .paths import atomic_path, check_readable_file

READ_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
WRITE_EXTENSIONS = (".glb", ".gltf", ".ply", ".obj")


# ---------------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------------
def read_mesh(path: str | os.PathLike, allow_external_uris: bool = False) -> MeshData:
    """Read a triangle mesh (OBJ, PLY, STL, OFF, GLB, glTF) into :class:`MeshData`.

    Raises :class:`MeshError` naming the file when it cannot be read, has no triangles, has non-finite
    vertex positions (NaN, inf) or face indices out of range. Quads and polygons are triangulated by the
    loader. Attributes absent from the file are None; where a scene's parts disagree (one has uvs,
    another not) the attribute is dropped for the whole mesh, except colours (missing ones are white).
    A glTF's external buffers and images must lie in its folder unless ``allow_external_uris``; the
    buffers read are listed in ``sources``.
    """
    p = check_readable_file(path, "mesh")
    ext = p.suffix.lower()
    if ext not in READ_EXTENSIONS:
        raise MeshError(f"{p}: unknown mesh format {ext or '(no extension)'}; "
                        f"expected one of {', '.join(READ_EXTENSIONS)}")
    if p.stat().st_size == 0:
        raise MeshError(f"{p}: empty file")
    sources: list[Path] = []
    try:
        with warnings.catch_warnings():  # trimesh's own RuntimeWarnings are not the user's business
            warnings.simplefilter("ignore")
            if ext in (".glb", ".gltf"):
                from . import gltf

                parts = gltf.read_parts(p, allow_external_uris, sources)
            elif ext == ".ply":
                from . import ply

                parts = ply.read_parts(p)
            elif ext == ".obj":
                from . import obj

                parts = obj.read_parts(p)
            else:
                parts = _read_trimesh_parts(p)
    except MeshError:
        raise
    except Exception as exc:  # noqa: BLE001 - a parser's failure of any kind is an unreadable file
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MeshError(f"{p}: cannot read mesh: {text}") from None
    mesh = _concatenate(parts, p)
    mesh.sources = tuple(dict.fromkeys(sources))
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


def _concatenate(parts: list[_Part], path: Path) -> MeshData:
    parts = [q for q in parts if q.mesh.n_faces > 0]
    if not parts:
        raise MeshError(f"{path}: mesh has no triangles")
    meshes = [_transformed(q.mesh, q.matrix) for q in parts]
    if len(meshes) == 1:  # one part (every OBJ and PLY): its arrays as they are, copied only to own them
        face_parts, part_names = _named_parts(parts)
        m = meshes[0]
        return MeshData(positions=_owned(m.positions), faces=_owned(m.faces), normals=_owned(m.normals),
                        uvs=_owned(m.uvs), tangents=_owned(m.tangents), colors=_owned(m.colors), path=path,
                        face_parts=face_parts, part_names=part_names)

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
    face_parts, part_names = _named_parts(parts)
    return MeshData(
        positions=np.vstack([m.positions for m in meshes]),
        faces=np.vstack([m.faces + o for m, o in zip(meshes, offsets)]),
        normals=stack("normals"), uvs=stack("uvs"), tangents=stack("tangents"), colors=stack("colors", 1.0),
        path=path, face_parts=face_parts, part_names=part_names,
    )


def _owned(a: np.ndarray | None) -> np.ndarray | None:
    """``a`` when it is a writable C-contiguous array, else a copy that is (a reader's view of its scan's
    read-only buffer, say): what :func:`_concatenate`'s stacking gave, without copying a fresh array."""
    if a is None or (a.flags.writeable and a.flags.c_contiguous):
        return a
    return np.array(a, order="C")  # a copy


def _named_parts(parts: list[_Part]) -> tuple[np.ndarray | None, tuple[str, ...] | None]:
    """Each face's part index and the part names, in first-appearance order; equal names share a part.

    A part's faces take its mesh's own ``face_parts`` (OBJ groups) or else the part's ``name``; None when
    no part is named."""
    if all(q.name is None and q.mesh.face_parts is None for q in parts):
        return None, None
    names: dict[str, int] = {}
    out = []
    for i, q in enumerate(parts):
        if q.mesh.face_parts is not None:
            ids = np.array([names.setdefault(n, len(names)) for n in q.mesh.part_names], dtype=np.int64)
            out.append(ids[q.mesh.face_parts])
        else:
            name = q.name if q.name is not None else f"part{i}"
            out.append(np.full(q.mesh.n_faces, names.setdefault(name, len(names)), dtype=np.int64))
    return np.concatenate(out), tuple(names)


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
    """STL, OFF through trimesh, scene graph flattened with world transforms."""
    import trimesh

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
    from . import gltf, obj, ply

    if ext == ".glb":
        data = gltf.mesh_bytes(mesh, binary=True)
    elif ext == ".gltf":
        data = gltf.mesh_bytes(mesh, binary=False)
    elif ext == ".ply":
        data = ply.mesh_bytes(mesh)
    else:
        data = obj.mesh_bytes(mesh)
    with atomic_path(p) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    return {"path": str(p), "vertices": mesh.n_vertices, "faces": mesh.n_faces, "bytes": len(data)}
