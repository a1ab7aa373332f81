"""PLY reading and writing, no trimesh.

Reading: the header's elements and properties (ASCII, binary little- and big-endian); the ``vertex``
element's scalar properties give positions ``x y z``, normals ``nx ny nz``, uvs (``s t``, ``u v``,
``texture_u texture_v``, ``texture_s texture_t``), tangents ``tx ty tz tw`` and colours ``red green blue
[alpha]``; the ``face`` element's ``vertex_indices`` (or ``vertex_index``) list gives polygons of any
size (0 and 255 corners included), triangulated as a fan ``(0, i, i + 1)`` from the first corner, in file
order; a per-face ``texcoord`` list (6 values a triangle) gives uvs when the vertices have none. Other
elements and properties are skipped. Binary records of fixed size are read by one ``np.frombuffer``; an
element with list properties is walked record by record by the compiled scan (:mod:`bakekit._objparse`:
each record's offset and list lengths), then read as one strided view when every record is alike, or
gathered property by property when list lengths vary (a mesh of triangles and quads); without the scan,
run by run (consecutive records with the same list lengths in one strided view). ASCII: one record per
line, each element's lines parsed at once (numbers by the compiled scan where it reads them, else numpy).
Errors name the file and the element (and record) at fault.

Writing: binary little-endian with a fixed header; extra vertex properties ``nx ny nz``, ``s t`` (uv),
``tx ty tz tw`` (tangent with sign) and ``red green blue [alpha]`` (uchar, rounded).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import MeshError
from ..geometry import fan_triangles
from .meshdata import MeshData, _Part
from .obj import _objparse, first_bad_line, numbers_per_line, parse_numbers

_PLY_UV_NAMES = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))
_INDEX_NAMES = ("vertex_indices", "vertex_index")
MAX_HEADER = 1 << 20


@dataclass
class _Property:
    name: str
    type: str  # numpy type code of the value (list items for a list)
    count_type: str | None = None  # numpy type code of a list's length; None for a scalar


@dataclass
class _Element:
    name: str
    count: int
    properties: list


def read_parts(p: Path) -> list[_Part]:
    """The PLY file ``p`` as one part."""
    return [_Part(read_ply(p), np.eye(4))]


def read_ply(p: Path) -> MeshData:
    """Parse a PLY file (the module docstring's rules) into a :class:`MeshData`."""
    data = p.read_bytes()
    fmt, elements, body = _header(p, data)
    vertex = face = None
    offset = body
    text_lines = None
    if fmt == "ascii":
        text_lines = _AsciiBody(p, data, body)
    for element in elements:
        want = element.name in ("vertex", "face")
        if fmt == "ascii":
            columns = text_lines.element(element, want)
        else:
            columns, offset = _binary_element(p, data, offset, element, fmt, want)
        if element.name == "vertex" and vertex is None:
            vertex = columns
        elif element.name == "face" and face is None:
            face = columns
    if vertex is None:
        raise MeshError(f"{p}: PLY file has no vertex element")
    if face is None:
        raise MeshError(f"{p}: PLY file has no faces")
    if not {"x", "y", "z"} <= set(vertex):
        raise MeshError(f"{p}: PLY vertices have no x, y, z")
    index_name = next((k for k in _INDEX_NAMES if k in face), None)
    if index_name is None:
        raise MeshError(f"{p}: PLY element 'face' has no vertex_indices list")
    corners, counts = face[index_name]
    faces, polygon = fan_triangles(corners.astype(np.int64), counts)
    positions = np.column_stack([vertex["x"], vertex["y"], vertex["z"]]).astype(np.float64)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(positions)):
        bad = int(polygon[np.flatnonzero((faces < 0) | (faces >= len(positions)))[0] // 3])
        raise MeshError(f"{p}: PLY element 'face' record {bad}: a vertex index is outside the "
                        f"{len(positions)} vertices")
    mesh = _ply_mesh(vertex, positions, faces, p)
    if mesh.uvs is None and "texcoord" in face:
        values, n = face["texcoord"]
        if np.array_equal(n, 2 * counts):  # per-corner uvs, scattered to the vertices (a vertex on a uv
            uvs = np.zeros((mesh.n_vertices, 2))  # seam keeps the uv of its last corner in the file)
            uvs[corners.astype(np.int64)] = values.reshape(-1, 2)
            mesh = replace(mesh, uvs=uvs)
    return mesh


def _header(p: Path, data: bytes) -> tuple[str, list, int]:
    if not data.startswith(b"ply"):
        raise MeshError(f"{p}: not a PLY file (no 'ply' magic)")
    end = data.find(b"end_header", 0, MAX_HEADER)
    if end < 0:
        raise MeshError(f"{p}: PLY header has no end_header")
    newline = data.find(b"\n", end)
    body = len(data) if newline < 0 else newline + 1
    fmt = None
    elements: list[_Element] = []
    for number, line in enumerate(data[:end].decode("ascii", "replace").splitlines()[1:], start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        try:
            if words[0] == "format":
                fmt = {"ascii": "ascii", "binary_little_endian": "<", "binary_big_endian": ">"}[words[1]]
            elif words[0] == "element":
                count = int(words[2])
                if count < 0:
                    raise ValueError(count)
                if count > len(data):  # a record takes at least a byte, in either format
                    raise MeshError(f"{p}: PLY element '{words[1]}' declares {count} records, more than the "
                                    f"file's {len(data)} bytes could hold (truncated or corrupt)")
                elements.append(_Element(words[1], count, []))
            elif words[0] == "property" and elements:
                if words[1] == "list":
                    elements[-1].properties.append(_Property(words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]]))
                else:
                    elements[-1].properties.append(_Property(words[2], _PLY_TYPES[words[1]]))
            else:
                raise ValueError(words[0])
        except (KeyError, IndexError, ValueError):
            raise MeshError(f"{p}: PLY header line {number} is not valid: {line.strip()[:80]!r}") from None
    if fmt is None:
        raise MeshError(f"{p}: PLY header has no format line")
    return fmt, elements, body


def _binary_element(p: Path, data: bytes, offset: int, element: _Element, order: str, want: bool):
    """Read (or skip) one binary element from ``offset``: ``({name: values}, the offset after it)``.

    Scalars come as ``(N,)`` arrays, lists as ``(items (sum of lengths,), lengths (N,))``."""
    props = element.properties
    n = element.count
    if all(q.count_type is None for q in props):
        dtype = np.dtype([(q.name, order + q.type) for q in props])
        need = offset + dtype.itemsize * n
        if need > len(data):
            raise MeshError(f"{p}: PLY file is truncated in element '{element.name}' ({len(data)} bytes, the "
                            f"header describes {need})")
        if not want:
            return None, need
        records = np.frombuffer(data, dtype=dtype, count=n, offset=offset)
        return {q.name: records[q.name] for q in props}, need
    if n == 0:
        return ({q.name: np.zeros(0) if q.count_type is None else (np.zeros(0), np.zeros(0, np.int64))
                 for q in props} if want else None), offset
    # every record holds at least its scalars and its lists' lengths: a count the rest of the file cannot
    # hold is a truncated (or hostile) file, refused before anything is sized by it
    least = sum(np.dtype(q.type if q.count_type is None else q.count_type).itemsize for q in props)
    if least * n > len(data) - offset:
        raise MeshError(f"{p}: PLY file is truncated in element '{element.name}' ({len(data)} bytes; its {n} "
                        f"records need at least {offset + least * n})")
    walked = _walk_records(p, data, offset, element, order)
    if walked is not None and not want:
        return None, walked[2]
    if walked is not None and not (walked[1] == walked[1][0]).all():  # lists of several lengths
        return _gather_records(data, *walked[:2], props, order), walked[2]
    if walked is not None:  # every record alike: one run, one strided view
        per_record = iter(walked[1][0].tolist())
        runs = [(offset, n, [None if q.count_type is None else next(per_record) for q in props],
                 (walked[2] - offset) // n)]
        offset = walked[2]
    else:
        runs, offset = _runs(p, data, offset, props, order, element)
        if not want:
            return None, offset
    out: dict[str, object] = {}
    for q in props:
        parts, lengths_of = [], []
        for start, run, lengths, size in runs:
            fields = []
            for r, k in zip(props, lengths):
                if r.count_type is None:
                    fields.append((r.name, order + r.type))
                else:
                    fields.append((r.name + "\0n", order + r.count_type))
                    if k:
                        fields.append((r.name, order + r.type, (k,)))
            dtype = np.dtype(fields)
            records = np.frombuffer(data, dtype=dtype, count=run, offset=start)
            k = lengths[props.index(q)]
            if q.count_type is None:
                parts.append(records[q.name])
            else:
                parts.append(records[q.name].reshape(-1) if k else np.zeros(0, dtype=q.type))
                lengths_of.append(np.full(run, k, dtype=np.int64))
        if q.count_type is None:
            out[q.name] = np.concatenate(parts)
        else:
            out[q.name] = (np.concatenate(parts), np.concatenate(lengths_of))
    return out, offset


def _runs(p: Path, data: bytes, offset: int, props: list, order: str, element: _Element) -> tuple[list, int]:
    """Without the compiled scan: the records of a binary element with lists as runs of records whose
    lists have equal lengths, ``([(offset, record count, list lengths (None: a scalar), record size)], the
    offset after the element)``."""
    n = element.count
    runs = []  # (offset, record count, list lengths) of records whose lists have equal lengths
    done = 0
    window = 64
    while done < n:
        lengths, size = _record_layout(p, data, offset, props, order, element, done)
        # how many of the following records have the same list lengths: check a window of them at once
        limit = min(n - done, window, max(1, (len(data) - offset) // size))
        starts = offset + size * np.arange(limit)
        same = np.ones(limit, dtype=bool)
        position = 0
        for q, k in zip(props, lengths):
            width = np.dtype(q.type if q.count_type is None else q.count_type).itemsize
            if q.count_type is not None:
                counts = _read_scalars(data, starts + position, order + q.count_type)
                same &= counts == k
                position += width + k * np.dtype(q.type).itemsize
            else:
                position += width
        run = int(limit if same.all() else np.argmin(same))
        runs.append((offset, run, lengths, size))
        offset += run * size
        done += run
        window = min(window * 2, 1 << 20) if run == limit else 64
    return runs, offset


_COUNT_CODES = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I"}


def _walk_records(p: Path, data: bytes, offset: int, element: _Element, order: str):
    """The records of a binary element with list properties, walked by the compiled scan: ``(record
    offsets (N,) int64, list lengths (N, lists) int64, the offset after the element)``, or None when the
    scan is not built or a list length is not an integer type (the run-by-run reader then reads it)."""
    if _objparse is None or any(q.count_type is not None and q.count_type not in _COUNT_CODES
                                for q in element.properties):
        return None
    layout = [("", np.dtype(q.type).itemsize) if q.count_type is None else
              (_COUNT_CODES[q.count_type], np.dtype(q.type).itemsize) for q in element.properties]
    walked = _objparse.ply_records(data, offset, element.count, layout, order == ">")
    if walked is None:
        return None
    if walked[0] == 1:
        raise MeshError(f"{p}: PLY file is truncated in element '{element.name}' at record {walked[1]}")
    if walked[0] == 2:
        _, record, prop, k = walked
        raise MeshError(f"{p}: PLY element '{element.name}' record {record}: list "
                        f"'{element.properties[prop].name}' has length {k}")
    _, end, record_offsets, lengths = walked
    return (np.frombuffer(record_offsets, dtype=np.int64),
            np.frombuffer(lengths, dtype=np.int64).reshape(element.count, -1), end)


def _gather_records(data: bytes, record_offsets: np.ndarray, lengths: np.ndarray, props: list, order: str):
    """Every property of walked records: scalars ``(N,)``, lists ``(items (sum of lengths,), lengths (N,))``,
    in the file's byte order."""
    out: dict[str, object] = {}
    position = record_offsets.copy()  # each record's next property
    lists = iter(range(lengths.shape[1]))
    for q in props:
        width = np.dtype(q.type).itemsize
        if q.count_type is None:
            out[q.name] = _read_scalars(data, position, order + q.type)
            position += width
            continue
        k = np.ascontiguousarray(lengths[:, next(lists)])
        first_item = position + np.dtype(q.count_type).itemsize
        item_starts = np.repeat(first_item - (np.cumsum(k) - k) * width, k) + np.arange(int(k.sum())) * width
        out[q.name] = (_read_scalars(data, item_starts, order + q.type), k)
        position = first_item + k * width
    return out


def _read_scalars(data: bytes, positions: np.ndarray, dtype: str) -> np.ndarray:
    width = np.dtype(dtype).itemsize
    raw = np.frombuffer(data, dtype=np.uint8)
    index = positions[:, None] + np.arange(width)
    return raw[index].reshape(-1).view(dtype) if width > 1 else raw[positions].view(dtype)


def _record_layout(p, data, offset, props, order, element, record):
    """The list lengths and the byte size of the record at ``offset``."""
    lengths, position = [], offset
    for q in props:
        if q.count_type is None:
            lengths.append(None)
            position += np.dtype(q.type).itemsize
            continue
        width = np.dtype(q.count_type).itemsize
        if position + width > len(data):
            raise MeshError(f"{p}: PLY file is truncated in element '{element.name}' at record {record}")
        k = np.frombuffer(data, dtype=order + q.count_type, count=1, offset=position)[0]
        if k < 0:
            raise MeshError(f"{p}: PLY element '{element.name}' record {record}: list '{q.name}' has length {k}")
        lengths.append(int(k))
        position += width + int(k) * np.dtype(q.type).itemsize
    if position > len(data):
        raise MeshError(f"{p}: PLY file is truncated in element '{element.name}' at record {record}")
    return lengths, max(position - offset, 1)


class _AsciiBody:
    """The lines of an ASCII PLY body, handed out element by element (one record a line)."""

    def __init__(self, p: Path, data: bytes, body: int):
        self.p = p
        self.text = data[body:]
        arr = np.frombuffer(self.text, dtype=np.uint8)
        self.ends = np.flatnonzero(arr == 10)
        if len(self.text) and not self.text.endswith(b"\n"):
            self.ends = np.r_[self.ends, len(self.text)]
        self.line = 0

    def element(self, element: _Element, want: bool):
        n = element.count
        first, stop = self.line, self.line + n
        if stop > len(self.ends):
            raise MeshError(f"{self.p}: PLY file is truncated in element '{element.name}' "
                            f"({len(self.ends) - first} of {n} lines)")
        self.line = stop
        if not want or n == 0:
            return {q.name: (np.zeros(0), np.zeros(0, np.int64)) if q.count_type else np.zeros(0)
                    for q in element.properties} if want else None
        start = 0 if first == 0 else int(self.ends[first - 1]) + 1
        block = self.text[start:int(self.ends[stop - 1]) + 1]
        values, counts = _numbers(block, n)
        if values is None or len(values) != int(counts.sum()):
            row = first_bad_line(block, float)
            raise MeshError(f"{self.p}: PLY element '{element.name}' record {row}: a value is not a number")
        cursor = np.cumsum(counts) - counts
        out = {}
        for q in element.properties:
            if q.count_type is None:
                out[q.name] = values[np.minimum(cursor, len(values) - 1)]
                cursor = cursor + 1
            else:
                k = values[np.minimum(cursor, len(values) - 1)]
                if not (np.all(k >= 0) and np.all(k == np.floor(k))):
                    row = int(np.flatnonzero(~((k >= 0) & (k == np.floor(k))))[0])
                    raise MeshError(f"{self.p}: PLY element '{element.name}' record {row}: list '{q.name}' has a "
                                    "bad length")
                k = k.astype(np.int64)
                items = np.repeat(cursor + 1 - (np.cumsum(k) - k), k) + np.arange(int(k.sum()))
                if len(items) and items.max() >= len(values):
                    items = np.minimum(items, len(values) - 1)
                out[q.name] = (values[items], k)
                cursor = cursor + 1 + k
        wrong = np.flatnonzero(cursor - (np.cumsum(counts) - counts) != counts)
        if len(wrong):
            raise MeshError(f"{self.p}: PLY element '{element.name}' record {int(wrong[0])}: "
                            f"{int(counts[wrong[0]])} values where the header describes "
                            f"{int(cursor[wrong[0]] - (np.cumsum(counts) - counts)[wrong[0]])}")
        return out


def _numbers(block: bytes, n: int) -> tuple[np.ndarray | None, np.ndarray]:
    """The numbers of an ASCII element's ``n`` lines ``block``: ``(values (K,) float64 or None when one is
    not a number, numbers on each line (n,) int64)``; the compiled scan where it reads every token, else
    numpy's parser (the same values: both round correctly)."""
    fast = numbers_per_line(block)
    if fast is not None and len(fast[1]) == n:
        return fast
    arr = np.frombuffer(block + b"\n", dtype=np.uint8)
    blank = arr <= 32
    token_starts = np.flatnonzero(np.r_[True, blank[:-1]] & ~blank)
    line_ends = np.flatnonzero(arr == 10)[:n]
    counts = np.diff(np.searchsorted(token_starts, np.r_[0, line_ends]))
    return parse_numbers(block, np.float64), counts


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
