"""Wavefront OBJ reading and writing.

Reading, no trimesh and no per-line Python loop, in two passes. The **scan** finds the lines and their
numbers: lines are classified by their first bytes (``v``, ``vt``, ``vn``, ``f``, ``o``, ``g``; everything
else, ``usemtl``, ``mtllib``, ``s``, ``l``, comments, is ignored); CR/CRLF line ends, backslash
continuations and indented lines are normalised first. The compiled scan (:mod:`bakekit._objparse`, one C
file) reads a file in one pass at I/O speed when it can prove it reads it exactly as the **reference
scan** does (numpy over the byte buffer, ``np.fromstring`` for the numbers); for any other file (a token
that is not a plain decimal number, a control byte, a corner or a count out of the rules, so every
malformed file) the reference scan reads it and names the faulty line. Both give correctly rounded floats
(the value of Python's ``float(token)``); ``tests/test_obj_fast.py`` compares them on generated and
hostile files. The **assembly** (shared) then builds the mesh: faces take ``v``, ``v/vt``, ``v//vn`` or
``v/vt/vn`` corners, 1-based or negative (relative to the lines read so far), one form within a face
(faces may differ: an attribute some corners lack is dropped for the whole mesh); quads and n-gons are
triangulated as a fan from their first corner, ``(0, i, i + 1)``, the way MikkTSpace consumers do. ``v``
lines may carry ``w`` (ignored) and ``r g b`` colours, ``vt`` lines 1 to 3 numbers. A vertex of the mesh is
one distinct ``v/vt/vn`` combination; they are numbered by position index as trimesh 4/5 numbered them
(``process=False``), the vertices of one position in a stable order (trimesh's depends on the CPU: see
:func:`_distinct_vertices`). ``o`` and ``g`` statements name the faces that follow (the latest of either wins): they
become the mesh's named parts (:attr:`MeshData.face_parts`). Malformed lines raise one :class:`MeshError`
naming the file and line number.

Writing: ``v`` (with ``r g b`` appended when there are colours, the common extension), ``vt``, ``vn`` and
``f a/a/a``, written with 17 significant digits. **OBJ cannot carry tangents**: a consumer of an OBJ must
regenerate MikkTSpace tangents (they come out identical from the same positions, normals and uvs); write
GLB when the exact tangents must travel.
"""
from __future__ import annotations

import os
import stat
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import MeshError
from ..geometry import fan_triangles
from ..parallel import available_cpus
from .meshdata import MeshData, _Part
from .readahead import normalised_lines, set_assembler, take

_V, _VT, _VN, _F, _NAME = 1, 2, 3, 4, 5
_SPACE, _TAB, _NL, _SLASH = 32, 9, 10, 47


def read_parts(p: Path) -> list[_Part]:
    """The OBJ file ``p`` as one part (its ``o``/``g`` groups in ``face_parts``)."""
    return [_Part(read_obj(p), np.eye(4))]


def read_obj(p: Path, data: bytes | None = None, compiled: bool = True) -> MeshData:
    """Parse an OBJ file (the module docstring's rules) into a :class:`MeshData`.

    ``compiled``: scan the bytes with :mod:`bakekit._objparse` (when built) and fall back to the numpy
    reference scan for any file it cannot prove it reads the same way; False: the reference scan only
    (the property tests compare the two)."""
    ahead = take(p) if data is None and compiled else None  # read while the interpreter started (readahead)
    if ahead is not None:
        buf, result, mesh = ahead
        if mesh is not None:
            return replace(mesh, path=p)
        scan = _as_scan(buf, result)
    else:
        streamed = None
        if data is None:
            data, streamed = _read_or_stream(p, compiled and _objparse is not None)
        if streamed is not None:
            return _mesh(p, _as_scan(*streamed))
        buf = normalised_lines(data)
        scan = _compiled_scan(buf) if compiled and _objparse is not None else None
    if scan is _INDENTED:
        return read_obj(p, _stripped(buf), compiled)
    if scan is None:
        scan = _reference_scan(p, buf)
        if scan is _INDENTED:
            return read_obj(p, _stripped(buf), False)
    return _mesh(p, scan)


def _stripped(buf: bytes) -> bytes:
    """Every line of ``buf`` stripped of its surrounding whitespace (a file with indented lines)."""
    return b"\n".join(line.strip() for line in bytes(buf).split(b"\n"))


@dataclass
class _Rows:
    """The numbers of every ``v``, ``vt`` or ``vn`` line: ``values (K,) float64``, ``counts (L,) int64``
    (numbers on each line), ``lines (L,) int64`` (their 0-based line indices, ascending)."""

    values: np.ndarray
    counts: np.ndarray
    lines: np.ndarray

    @property
    def offsets(self) -> np.ndarray:
        return np.cumsum(self.counts) - self.counts


@dataclass
class _Scan:
    """What one pass over an OBJ file's lines finds, before the mesh is assembled.

    ``corners``: three ``(C,) int64`` columns, the v, vt, vn numbers of every face corner as written (zero
    where absent), or with ``resolved`` 0-based and checked in range (the compiled scan's);
    ``fields``: which of (v, vt, vn) every corner carries; ``corner_counts (F,)``; ``f_lines (F,)``;
    ``name_lines (N,)`` and ``name_texts``: the ``o``/``g`` statements."""

    v: _Rows
    vt: _Rows
    vn: _Rows
    f_lines: np.ndarray
    corners: list
    fields: tuple
    corner_counts: np.ndarray
    name_lines: np.ndarray
    name_texts: list
    resolved: bool = False


_INDENTED = object()  # a scan's answer for a file with indented lines: strip them, scan again

try:
    from .. import _objparse
except ImportError:  # not built (a source tree without `pip install`): the reference scan reads every file
    _objparse = None


def _compiled_scan(buf: bytes):
    """The compiled scan of ``buf`` (:mod:`bakekit._objparse`) as a :class:`_Scan`, ``_INDENTED``, or None
    when the reference scan must read the file (a token, corner or count it does not prove it reads the
    same way; every malformed file is one)."""
    return _as_scan(buf, _objparse.scan_obj(buf, available_cpus()))


def _read_or_stream(p: Path, stream: bool) -> tuple[bytes | None, tuple | None]:
    """The file ``p``, opened once: ``(None, (o/g lines' bytes, result))`` from the compiled scan as it is
    read (``_objparse.scan_obj_fd``, with ``stream``: the text takes no memory of its own), or ``(its bytes,
    None)`` when it must be read whole: text to normalise, a file the scan hands over, or one that is not a
    regular file (a FIFO is read to its end through the same open, never opened twice)."""
    with open(p, "rb") as f:
        st = os.fstat(f.fileno())
        if stream and stat.S_ISREG(st.st_mode) and st.st_size > 0:
            streamed = _objparse.scan_obj_fd(f.fileno(), st.st_size, available_cpus())
            if streamed is not None:
                result, names = streamed
                return None, (names, result)
            f.seek(0)
        return f.read(), None


def _as_scan(buf: bytes, result):
    """:func:`_compiled_scan`'s answer from ``result``, what ``_objparse.scan_obj(buf, ...)`` returned."""
    if result == 1:
        return _INDENTED
    if result == 2:
        return None
    (v_values, v_counts, v_lines, vt_values, vt_counts, vt_lines, vn_values, vn_counts, vn_lines,
     f_lines, corner_counts, codes, v_index, vt_index, vn_index, name_lines, name_starts, name_ends) = result

    def rows(values, counts, lines):
        return _Rows(np.frombuffer(values, dtype=np.float64), np.frombuffer(counts, dtype=np.uint8).astype(np.int64),
                     np.frombuffer(lines, dtype=np.int64))

    codes = np.frombuffer(codes, dtype=np.uint8)
    fields = (True, True, True)
    for c in np.flatnonzero(np.bincount(codes, minlength=len(_FORMS))).tolist():
        fields = tuple(a and b for a, b in zip(fields, _FORMS[c]))
    starts, ends = np.frombuffer(name_starts, dtype=np.int64), np.frombuffer(name_ends, dtype=np.int64)
    v_column = np.frombuffer(v_index, dtype=np.int64)  # vt's or vn's is v's own when every corner agrees
    columns = [v_column] + [v_column if c is v_index else np.frombuffer(c, dtype=np.int64) for c in (vt_index, vn_index)]
    return _Scan(rows(v_values, v_counts, v_lines), rows(vt_values, vt_counts, vt_lines),
                 rows(vn_values, vn_counts, vn_lines), np.frombuffer(f_lines, dtype=np.int64), columns, fields,
                 np.frombuffer(corner_counts, dtype=np.int64), np.frombuffer(name_lines, dtype=np.int64),
                 _name_texts(buf, starts.tolist(), ends.tolist()), resolved=True)


def _name_texts(buf: bytes, starts: list, ends: list) -> list:
    view = memoryview(buf)  # bytes, or a read-ahead's buffer
    return [bytes(view[a + 1:b]).strip().decode("utf-8", "replace") for a, b in zip(starts, ends)]


def _reference_scan(p: Path, buf: bytes):
    """The numpy scan of ``buf`` (every file, every error): a :class:`_Scan`, or ``_INDENTED``."""
    arr = np.frombuffer(buf, dtype=np.uint8).copy()  # the keywords are blanked below
    ends = np.flatnonzero(arr == _NL)
    starts = np.empty_like(ends)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    first = _at(arr, starts)
    if np.any(((first == _SPACE) | (first == _TAB)) & (ends - starts > 1)):  # indented lines: strip them
        return _INDENTED
    second, third = _at(arr, starts + 1), _at(arr, starts + 2)
    ws2, ws3 = _is_blank(second), _is_blank(third)
    kind = np.zeros(len(starts), dtype=np.int8)
    kind[(first == ord("v")) & ws2] = _V
    kind[(first == ord("v")) & (second == ord("t")) & ws3] = _VT
    kind[(first == ord("v")) & (second == ord("n")) & ws3] = _VN
    kind[(first == ord("f")) & ws2] = _F
    kind[((first == ord("o")) | (first == ord("g"))) & ws2] = _NAME
    # blank the keywords so each block is bare numbers
    arr[starts[kind != 0]] = _SPACE
    arr[starts[(kind == _VT) | (kind == _VN)] + 1] = _SPACE

    def fail(line_index: int, message: str):
        raise MeshError(f"{p}: line {int(line_index) + 1}: {message}")

    v_lines = np.flatnonzero(kind == _V)
    v_values, v_width, _ = _floats(arr, starts, ends, v_lines, fail, "v", (3, 7))
    vt_lines = np.flatnonzero(kind == _VT)
    vt_values, vt_width, _ = _floats(arr, starts, ends, vt_lines, fail, "vt", (1, 3))
    vn_lines = np.flatnonzero(kind == _VN)
    vn_values, vn_width, _ = _floats(arr, starts, ends, vn_lines, fail, "vn", (3, 3))
    f_lines = np.flatnonzero(kind == _F)
    if not len(f_lines):
        raise MeshError(f"{p}: mesh has no triangles")
    corners, fields, corner_counts = _face_corners(arr, starts, ends, f_lines, fail)
    name_lines = np.flatnonzero(kind == _NAME)
    return _Scan(_Rows(v_values, v_width, v_lines), _Rows(vt_values, vt_width, vt_lines),
                 _Rows(vn_values, vn_width, vn_lines), f_lines, list(corners.T), fields, corner_counts, name_lines,
                 _name_texts(buf, starts[name_lines].tolist(), ends[name_lines].tolist()))


def _mesh(p: Path, scan: _Scan) -> MeshData:
    """The :class:`MeshData` of a scanned OBJ file: tables, resolved indices, distinct vertices, fans, parts."""
    def fail(line_index: int, message: str):
        raise MeshError(f"{p}: line {int(line_index) + 1}: {message}")

    v, vt, vn = scan.v, scan.vt, scan.vn
    positions = _columns(v.values, v.offsets, 3)
    colors = None
    if len(v.counts) and np.all(v.counts == v.counts[0]) and v.counts[0] in (6, 7):
        colors = _columns(v.values, v.offsets + v.counts[0] - 3, 3)
    uv_table = None
    if len(vt.lines) and len(vt.values) == 2 * len(vt.lines):  # u v on every line: the numbers as they are
        uv_table = vt.values.reshape(-1, 2)
    elif len(vt.lines):
        uv_table = np.zeros((len(vt.lines), 2))
        offsets = vt.offsets
        uv_table[:, 0] = vt.values[offsets]
        has_v = vt.counts >= 2
        uv_table[has_v, 1] = vt.values[offsets[has_v] + 1]
    normal_table = _columns(vn.values, vn.offsets, 3)

    f_lines, corners, corner_counts = scan.f_lines, scan.corners, scan.corner_counts
    if not len(f_lines):
        raise MeshError(f"{p}: mesh has no triangles")
    short = np.flatnonzero(corner_counts < 3)
    if len(short):
        fail(f_lines[short[0]], f"a face needs at least 3 vertices, this one has {int(corner_counts[short[0]])}")

    def resolve(column: int, table_lines: np.ndarray, what: str) -> np.ndarray:
        """0-based indices of one corner field; negative ones count back from the lines read so far."""
        if scan.resolved:
            return corners[column]
        index = corners[column]
        n = len(table_lines)
        out = index - 1
        if len(index) and index.min() > 0 and index.max() <= n:  # the usual file: 1-based, all in range
            return out
        face_of_corner = np.repeat(np.arange(len(f_lines)), corner_counts)
        negative = index < 0
        if negative.any():
            before = np.searchsorted(table_lines, f_lines[face_of_corner[negative]])  # lines read so far
            out[negative] = before + index[negative]
        bad = np.flatnonzero((index == 0) | (out < 0) | (out >= n))
        if len(bad):
            fail(f_lines[face_of_corner[bad[0]]],
                 f"face {what} index {int(index[bad[0]])} is out of range ({n} {what} lines)")
        return out

    fields = scan.fields
    v_index = resolve(0, v.lines, "v")
    columns = [v_index]
    vt_index = vn_index = None
    if fields[1]:
        vt_index = resolve(1, vt.lines, "vt")
        columns.append(vt_index)
    if fields[2]:
        vn_index = resolve(2, vn.lines, "vn")
        columns.append(vn_index)
    vertex_of_corner, rows = _distinct_vertices(columns, len(positions))
    n = len(positions)
    mesh_positions = _table_rows(positions, rows[0], n)
    uvs = None if vt_index is None else _table_rows(uv_table, rows[1], n)
    normals = None if vn_index is None else _table_rows(normal_table, rows[-1], n)
    faces, face_of_triangle = fan_triangles(vertex_of_corner, corner_counts)

    name_lines = scan.name_lines
    face_parts = part_names = None
    if len(name_lines):
        group = np.searchsorted(name_lines, f_lines, side="right") - 1  # the latest o/g before each face, -1 none
        texts = scan.name_texts
        used = _sorted_unique(group)  # group is nondecreasing (faces in file order)
        ids: dict[str, int] = {}
        lookup = np.zeros(len(name_lines) + 1, dtype=np.int64)
        for g in used.tolist():  # one entry per o/g statement that names faces, in file order
            lookup[g + 1] = ids.setdefault(texts[g] if g >= 0 else "", len(ids))
        face_parts = lookup[group + 1][face_of_triangle]
        part_names = tuple(ids)
    return MeshData(positions=mesh_positions, faces=faces, normals=normals, uvs=uvs,
                    colors=None if colors is None else _table_rows(colors, rows[0], n), path=p,
                    face_parts=face_parts, part_names=part_names)


def parse_numbers(text: bytes, dtype) -> np.ndarray | None:
    """Every whitespace-separated number of ``text`` by numpy's C parser (correctly rounded), or None when
    one is not a number of ``dtype``."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return np.fromstring(text, dtype=dtype, sep=" ")
        except (ValueError, DeprecationWarning):
            return None


def numbers_per_line(text: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """Every number of the lines of ``text`` by the compiled scan: ``(values (K,) float64, numbers on each
    line (L,) int64)``, a final line without a newline counted; None when the scan is not built or a token
    is not a plain decimal number (the caller's :func:`parse_numbers` then decides)."""
    if _objparse is None:
        return None
    result = _objparse.scan_numbers(text)
    if result is None:
        return None
    return np.frombuffer(result[0], dtype=np.float64), np.frombuffer(result[1], dtype=np.int64)


def first_bad_line(text: bytes, kind) -> int:
    """The index of the first line of ``text`` with a token ``kind`` (float, int) cannot read (error path)."""
    for i, line in enumerate(text.split(b"\n")):
        try:
            [kind(t) for t in line.split()]
        except ValueError:
            return i
    return 0


def _at(arr: np.ndarray, index: np.ndarray) -> np.ndarray:
    return arr[np.minimum(index, len(arr) - 1)]


def _is_blank(c: np.ndarray) -> np.ndarray:
    return (c == _SPACE) | (c == _TAB) | (c == _NL)


def _block(arr: np.ndarray, starts: np.ndarray, ends: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """The bytes of ``lines`` (indices into starts/ends, ascending), each with its newline: ``(B,) uint8``."""
    if not len(lines):
        return np.zeros(0, dtype=np.uint8)
    breaks = np.flatnonzero(np.diff(lines) != 1)
    first = np.r_[lines[0], lines[breaks + 1]]
    last = np.r_[lines[breaks], lines[-1]]
    if len(first) <= 4096:  # contiguous runs of lines (the usual file): a few slices
        return np.concatenate([arr[a:b + 1] for a, b in zip(starts[first].tolist(), ends[last].tolist())])
    keep = np.zeros(len(arr) + 1, dtype=np.int8)
    np.add.at(keep, starts[first], 1)
    np.add.at(keep, ends[last] + 1, -1)
    return arr[np.cumsum(keep[:-1]).astype(bool)]


def _tokens_per_line(block: np.ndarray) -> np.ndarray:
    """How many whitespace-separated tokens each newline-terminated line of ``block`` holds: ``(L,) int64``.

    ``block`` starts with a blank (the blanked keyword), so every token start follows a blank byte."""
    blank = block <= _SPACE
    token_starts = np.flatnonzero(blank[:-1] > blank[1:]) + 1
    line_ends = np.flatnonzero(block == _NL)
    return np.diff(np.searchsorted(token_starts, np.r_[0, line_ends]))


def _floats(arr, starts, ends, lines, fail, keyword: str, width: tuple[int, int]):
    """Every number of the ``keyword`` lines: ``(values (K,), per-line width (L,), per-line offset (L,))``."""
    if not len(lines):
        return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    block = _block(arr, starts, ends, lines)
    counts = _tokens_per_line(block)
    values = parse_numbers(block.tobytes(), np.float64)
    offset = np.cumsum(counts) - counts
    if values is None or len(values) != int(counts.sum()):
        bad = first_bad_line(block.tobytes(), float)
        text = bytes(arr[starts[lines[bad]]:ends[lines[bad]]]).decode("utf-8", "replace").strip()[:60]
        fail(lines[bad], f"{keyword} line {text!r} has a value that is not a number")
    wrong = np.flatnonzero((counts < width[0]) | (counts > width[1]))
    if len(wrong):
        fail(lines[wrong[0]], f"{keyword} needs {width[0]}"
                              f"{'' if width[0] == width[1] else f' to {width[1]}'} numbers, found {int(counts[wrong[0]])}")
    return values, counts, offset


def _columns(values: np.ndarray, offset: np.ndarray, k: int) -> np.ndarray:
    if not len(offset):
        return np.zeros((0, k))
    if len(values) == k * len(offset):
        return values.reshape(-1, k)
    return values[offset[:, None] + np.arange(k)]


_FORMS = ((True, False, False), (True, True, False), (True, True, True), (True, False, True))  # v, v/vt, v/vt/vn, v//vn


def _face_corners(arr, starts, ends, f_lines, fail):
    """Corner indices of every ``f`` line: ``(corners (C, 3) int64, zero where a field is absent; the fields
    (v, vt, vn) every corner carries, as bools; corners per face (F,))``.

    The corners of one face share one form (``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn``); faces may differ
    (an exporter writes ``v//vn`` for an object without uvs beside ``v/vt/vn`` ones): a field is kept only
    when every corner has it, as :func:`bakekit.io.meshes.read_mesh` drops an attribute parts disagree on."""
    block = _block(arr, starts, ends, f_lines)
    counts = _tokens_per_line(block)
    n_corners = int(counts.sum())
    code = _line_forms(block, counts, f_lines, fail)
    if len(code) and np.all(code == code[0]):  # the usual file: one form throughout, parsed in one go
        form = _FORMS[int(code[0])]
        return _parse_form(block.tobytes(), n_corners, form, f_lines, fail), form, counts
    corners = np.zeros((n_corners, 3), dtype=np.int64)
    first = np.cumsum(counts) - counts
    present = [True, True, True]
    for c in np.unique(code).tolist():
        mask = code == c
        lines = f_lines[mask]
        sub = _block(arr, starts, ends, lines)
        n = int(counts[mask].sum())
        where = np.repeat(first[mask] - (np.cumsum(counts[mask]) - counts[mask]), counts[mask]) + np.arange(n)
        corners[where] = _parse_form(sub.tobytes(), n, _FORMS[c], lines, fail)
        present = [p and f for p, f in zip(present, _FORMS[c])]
    return corners, tuple(present), counts


def _line_forms(block: np.ndarray, counts: np.ndarray, f_lines: np.ndarray, fail) -> np.ndarray:
    """Each face line's corner form, an index into :data:`_FORMS` ``(F,)``, read per corner (its slashes,
    and whether two are adjacent); a face whose corners differ in form, or a corner of another shape, fails."""
    blank = block <= _SPACE
    token_starts = np.flatnonzero(blank[:-1] > blank[1:]) + 1
    bounds = np.r_[token_starts, len(block)]
    slash = block == _SLASH
    slashes = np.diff(np.searchsorted(np.flatnonzero(slash), bounds))
    doubles = np.diff(np.searchsorted(np.flatnonzero(slash[:-1] & slash[1:]), bounds))
    code = np.where(slashes == 2, np.where(doubles == 1, 3, 2), slashes)  # per corner
    bad = (slashes > 2) | (doubles > 1)
    if not len(code):  # no face line has a corner: the first is the first fault
        fail(f_lines[0], "a face needs at least 3 vertices, this one has 0")
    if not bad.any() and np.all(code == code[0]):
        return np.full(len(counts), code[0])
    first = np.cumsum(counts) - counts
    line_of = np.repeat(np.arange(len(counts)), counts)
    bad |= code != np.repeat(code[np.minimum(first, max(len(code) - 1, 0))], counts)
    if bad.any():
        fail(f_lines[line_of[np.flatnonzero(bad)[0]]],
             "a face corner is not v, v/vt, v//vn or v/vt/vn like the face's others")
    out = np.zeros(len(counts), dtype=np.int64)
    has = counts > 0
    out[has] = code[first[has]]
    return out


def _parse_form(raw: bytes, n_corners: int, form: tuple, f_lines: np.ndarray, fail) -> np.ndarray:
    """``(C, 3)`` corner indices of face lines ``raw`` whose corners all have ``form`` (zero: absent)."""
    k = sum(form)
    text = raw.replace(b"/", b" ")
    values = parse_numbers(text, np.int64)
    if values is None or len(values) != n_corners * k:
        fail(f_lines[min(first_bad_line(text, int), len(f_lines) - 1)], "a face index is not a whole number")
    values = values.reshape(-1, k)
    corners = np.zeros((n_corners, 3), dtype=np.int64)
    column = 0
    for field in (0, 1, 2):
        if form[field]:
            corners[:, field] = values[:, column]
            column += 1
    return corners


EVERY_ROW = slice(None)  # a row index of _distinct_vertices: the whole table, in order


def _table_rows(table: np.ndarray, rows, n_positions: int) -> np.ndarray:
    """``table[rows]`` for a ``(N, K)`` table and a row index of :func:`_distinct_vertices`: for
    :data:`EVERY_ROW` (vertex k is row k of every table) a view of the table's first ``n_positions`` rows (a
    vt or vn table in one index space may hold more lines than v's), else ``np.take`` along the rows (3-4
    times faster than fancy indexing, which walks a (N, 3) gather element by element: 0.8 ms against
    3.3 ms for 260k rows)."""
    return table[:n_positions] if rows is EVERY_ROW else np.take(table, rows, axis=0)


def _distinct_vertices(columns: list[np.ndarray], n_positions: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """One mesh vertex per distinct combination of corner indices ``columns`` (v, then vt and/or vn).

    Returns ``(vertex of each corner (C,), [v, (vt), (vn) index of each vertex])`` (an index may be
    :data:`EVERY_ROW`: the table itself, each row once, in order). Numbering: v alone
    keeps the referenced positions in file order; with vt or vn, the distinct combinations ordered by the
    packed key ``v + vt << b + vn << 2b`` (b = 64 // fields bits), then by v index, stably: the vertices
    of one position keep their key order. (trimesh, and bakekit before, sorted by v with numpy's default
    quicksort, whose order among ties depends on the CPU's sort kernels: an OBJ with seams then numbered
    its vertices differently from machine to machine.)
    """
    v = columns[0]
    if len(columns) > 1 and all(c is v or np.array_equal(v, c) for c in columns[1:]):
        # one index space (``f 7/7/7``: bakekit's own OBJs, and many exporters'): a combination per position,
        # and the packed keys rise with v, so the numbering is v alone's (tested against the general path)
        vertex_of_corner, (used,) = _distinct_vertices([v], n_positions)
        return vertex_of_corner, [used] * len(columns)
    return _distinct_combinations(columns, n_positions)


def _distinct_combinations(columns: list[np.ndarray], n_positions: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """:func:`_distinct_vertices` for any columns (the general path)."""
    v = columns[0]
    if len(columns) == 1:
        used = np.zeros(n_positions, dtype=bool)
        used[v] = True
        if used.all():  # every position referenced (the usual file): the numbering is v itself, and the
            return v, [EVERY_ROW]  # tables are taken whole (a view, not a gather)
        renumber = np.cumsum(used) - 1
        return renumber[v], [np.flatnonzero(used)]
    bits = 64 // len(columns)
    offset = 1 << (bits - 1)
    if max(int(c.max()) for c in columns) >= offset - 1:  # too many to pack: lexicographic rows, in the
        # packed order (by v, then the vertices of one position by their last field first: vn, vt)
        order = [0] + list(range(len(columns) - 1, 0, -1))
        unique, inverse = np.unique(np.column_stack([columns[i] for i in order]), axis=0, return_inverse=True)
        rows = [None] * len(columns)
        for j, i in enumerate(order):
            rows[i] = unique[:, j]
        return inverse.reshape(-1), rows
    # one key per corner, v the most significant field, then the last (vn), then vt: sorting the keys is
    # the numbering itself (by v, the vertices of one position by vn, then vt), with no sort by v after
    fields = [v + 1] + columns[:0:-1]  # v + 1: no key is zero (a position without a corner below)
    key = np.zeros(len(v), dtype=np.uint64)
    shifted = np.empty(len(v), dtype=np.uint64)
    for i, c in enumerate(fields):  # indices are >= 0: their int64 bits are their uint64 value
        np.left_shift(c.view(np.uint64), np.uint64((len(fields) - 1 - i) * bits), out=shifted)
        np.bitwise_or(key, shifted, out=key)
    del shifted
    unique_keys, inverse = _unique_keys(key, v, n_positions)
    mask = np.uint64((1 << bits) - 1)
    decoded = [((unique_keys >> np.uint64((len(fields) - 1 - i) * bits)) & mask).astype(np.int64)
               for i in range(len(fields))]
    rows = [decoded[0] - 1] + decoded[:0:-1]  # back to v, vt, vn
    return inverse, rows


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    """The distinct values of a sorted array (``np.unique`` without its sort or hash)."""
    if not len(values):
        return values
    keep = np.empty(len(values), dtype=bool)
    keep[0] = True
    np.not_equal(values[1:], values[:-1], out=keep[1:])
    return values[keep]


def _unique_keys(key: np.ndarray, v: np.ndarray, n_positions: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(key, return_inverse=True)`` for corner keys ``(C,) uint64`` (none zero) whose most
    significant field is their position index ``v (C,)`` in ``[0, n_positions)``, without sorting the C
    keys: most positions are used with one combination only, so the keys are one representative corner's
    per position (already in order, v leading) and the few keys of corners that differ from their
    position's representative (seams), sorted apart and merged in. Which corner represents a position
    does not change the answer."""
    representative = np.zeros(n_positions, dtype=np.uint64)
    representative[v] = key  # any corner of each position (0: unused)
    shared = representative[v] == key
    used = np.flatnonzero(representative)
    ordered = representative[used]  # ascending: v leads every key
    rank_of_position = np.zeros(n_positions, dtype=np.int64)
    if shared.all():
        rank_of_position[used] = np.arange(len(used))
        return ordered, rank_of_position[v]
    seams = np.unique(key[~shared])  # none equals a representative's key (each differs from its own)
    before = np.searchsorted(seams, ordered)  # seam keys sorting before each representative
    rank_of_position[used] = np.arange(len(used)) + before
    unique_keys = np.insert(ordered, np.searchsorted(ordered, seams), seams)
    inverse = rank_of_position[v]
    inverse[~shared] = np.searchsorted(unique_keys, key[~shared])
    return unique_keys, inverse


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


def _assembled(path: str, buf: bytes, result) -> MeshData:
    """The mesh of a read-ahead whose compiled scan read the file (:mod:`bakekit.io.readahead`)."""
    return _mesh(Path(path), _as_scan(buf, result))


set_assembler(_assembled)
