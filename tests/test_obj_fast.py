"""The compiled OBJ scan (bakekit/_objparse.c) against the references: numpy's scan, a plain per-line
parser written here, and Python's own ``float()``, on generated files, hostile ones included.

The compiled scan either reads a file exactly as the reference scan does or hands it to it; so on every
file the two readers give the same arrays (bit for bit, same dtypes) or the same one-line error.
"""
from __future__ import annotations

import math
import os
import struct
from decimal import Decimal, localcontext
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bakekit.errors import MeshError
from bakekit.io import obj
from bakekit.io.meshes import read_mesh

PATH = Path("generated.obj")
ARRAYS = ("positions", "faces", "normals", "uvs", "colors", "face_parts")


def test_compiled_scan_is_built():
    """``pip install -e .`` (``make``) builds the extension; without it every OBJ takes the slow path."""
    assert obj._objparse is not None, "bakekit._objparse is not built: run `make .venv/.installed-test`"


def _read(data: bytes, compiled: bool):
    try:
        return obj.read_obj(PATH, data, compiled=compiled)
    except MeshError as exc:
        return str(exc)


def _same_mesh(a, b) -> bool:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        if (x is None) != (y is None):
            return False
        if x is not None and (x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes()):
            return False
    return a.part_names == b.part_names


def assert_readers_agree(data: bytes):
    fast, reference = _read(data, True), _read(data, False)
    if isinstance(reference, str) or isinstance(fast, str):
        assert fast == reference, data[:400]
    else:
        assert _same_mesh(fast, reference), data[:400]
    return fast


# ---------------------------------------------------------------------------------------------------
# a plain reference: one line at a time, float() and int(), the rules of the module docstring
# ---------------------------------------------------------------------------------------------------
def plain_scan(data: bytes) -> obj._Scan:
    """The scan of a well-formed file (CR/LF, continuations, indentation) by str.split, float and int."""
    text = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n").replace(b"\\\n", b" ")
    lines = text.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    if any(line[:1] in (b" ", b"\t") and len(line) > 1 for line in lines):
        lines = [line.strip() for line in lines]
    rows = {b"v": ([], [], []), b"vt": ([], [], []), b"vn": ([], [], [])}
    f_lines, corners, codes, counts, name_lines, names = [], [], [], [], [], []
    for number, line in enumerate(lines):
        words = line.split()
        head = words[0] if words and line[:len(words[0])] == words[0] else b""
        if head in rows:
            values, per_line, where = rows[head]
            values += [float(w) for w in words[1:]]
            per_line.append(len(words) - 1)
            where.append(number)
        elif head == b"f":
            f_lines.append(number)
            counts.append(len(words) - 1)
            form = None
            for corner in words[1:]:
                fields = corner.split(b"/")
                code = {1: 0, 2: 1, 3: 3 if fields[1:2] == [b""] else 2}[len(fields)]
                assert form in (None, code)
                form = code
                v = int(fields[0])
                vt = int(fields[1]) if code in (1, 2) else 0
                vn = int(fields[2]) if code in (2, 3) else 0
                corners.append((v, vt, vn))
            codes.append(form)
        elif head in (b"o", b"g"):
            name_lines.append(number)
            names.append(line[1:].strip().decode("utf-8", "replace"))
    fields = (True, True, True)
    for c in set(codes):
        fields = tuple(a and b for a, b in zip(fields, obj._FORMS[c]))

    def table(key):
        values, per_line, where = rows[key]
        return obj._Rows(np.array(values, dtype=np.float64), np.array(per_line, dtype=np.int64),
                         np.array(where, dtype=np.int64))

    return obj._Scan(table(b"v"), table(b"vt"), table(b"vn"), np.array(f_lines, dtype=np.int64),
                     list(np.array(corners, dtype=np.int64).reshape(-1, 3).T), fields, np.array(counts, dtype=np.int64),
                     np.array(name_lines, dtype=np.int64), names)


# ---------------------------------------------------------------------------------------------------
# generated files
# ---------------------------------------------------------------------------------------------------
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def number_text(draw):
    """A decimal number as exporters write it: repr, %.6f (Blender), %.8g, scientific, odd but valid."""
    x = draw(finite | st.floats(-2, 2))
    style = draw(st.sampled_from(["repr", "f6", "g8", "e", "E+", "int", "dot", "lead"]))
    if style == "repr":
        return repr(x)
    if style == "f6":
        return "%.6f" % max(-1e6, min(1e6, x))
    if style == "g8":
        return "%.8g" % x
    if style == "e":
        return "%.*e" % (draw(st.integers(0, 20)), x)
    if style == "E+":
        return "%.3E" % x
    if style == "int":
        return str(draw(st.integers(-10**20, 10**20)))
    if style == "dot":
        return draw(st.sampled_from(["5.", ".5", "-.25", "+1.5", "-0", "0.000", "1e-5", "1E+02", "007.50"]))
    return "0" * draw(st.integers(1, 30)) + "%.15g" % abs(x)


@st.composite
def obj_file(draw):
    """An OBJ file's bytes: v/vt/vn/f/o/g lines, ignored statements, every corner form, spacing and line
    end, then (sometimes) hostile edits."""
    n_v, n_vt, n_vn = draw(st.integers(1, 8)), draw(st.integers(0, 5)), draw(st.integers(0, 5))
    sep = st.sampled_from([" ", "  ", "\t", " \t "])
    v_width = draw(st.sampled_from([3, 3, 4, 6, 7]))
    statements = []
    for _ in range(n_v):
        statements.append(("v", [draw(number_text()) for _ in range(v_width)]))
    for _ in range(n_vt):
        statements.append(("vt", [draw(number_text()) for _ in range(draw(st.integers(1, 3)))]))
    for _ in range(n_vn):
        statements.append(("vn", [draw(number_text()) for _ in range(3)]))
    interleaved = draw(st.booleans())  # faces between vertex lines (then indices are positive: negative ones
    # count back from the lines read so far)
    forms = [0] + ([1] if n_vt else []) + ([2] if n_vt and n_vn else []) + ([3] if n_vn else [])
    for _ in range(draw(st.integers(1, 6))):
        form = draw(st.sampled_from(forms))
        corners = []
        for _ in range(draw(st.integers(3, 6))):
            def index(n):
                i = draw(st.integers(1, n))
                return str(i if interleaved or draw(st.booleans()) else i - n - 1)  # 1-based or negative
            v, vt, vn = index(n_v), index(n_vt) if form in (1, 2) else "", index(n_vn) if form in (2, 3) else ""
            corners.append([v, f"{v}/{vt}", f"{v}/{vt}/{vn}", f"{v}//{vn}"][form])
        statements.append(("f", corners))
    order = draw(st.permutations(range(len(statements))))
    statements = [statements[i] for i in order]
    if not interleaved:
        statements = [s for s in statements if s[0] != "f"] + [s for s in statements if s[0] == "f"]
    lines = []
    for keyword, words in statements:
        if draw(st.integers(0, 5)) == 0:
            lines.append(draw(st.sampled_from(["# comment", "usemtl red", "mtllib a.mtl", "s off", "s 1", "",
                                                "l 1 2", "o Body_low", "g Arm_high", "g", "o  spaced name ",
                                                "vp 0.5", "vp 0.1 0.2 0.3", "#f 1 2 3", "fo 1 2 3", "o Ünïcode", "l 1 2 3"])))
        line = keyword + draw(sep) + draw(sep).join(words) + (draw(sep) if draw(st.booleans()) else "")
        if draw(st.integers(0, 12)) == 0:
            line = draw(st.sampled_from([" ", "\t", "  "])) + line  # indented
        if draw(st.integers(0, 12)) == 0 and " " in line:
            head, tail = line.split(" ", 1)
            line = head + " \\\n" + tail  # a continuation
        lines.append(line)
    newline = draw(st.sampled_from(["\n", "\n", "\r\n", "\r"]))
    text = newline.join(lines) + ("" if draw(st.integers(0, 4)) == 0 else newline)
    return text.encode("utf-8")


HOSTILE_TOKENS = [b"nan", b"inf", b"-inf", b"1e", b"--1", b"0x1p3", b"1,5", b"1.5.2", b"+", b"-", b".", b"e5",
                  b"1e999", b"-1e999", b"1e-999", b"\xd9\xa1", b"1_000", b"1d5", b"9" * 25, b"1/", b"/1",
                  b"1//", b"1/2/3/4", b"0", b"-0", b"99999999999999999999", b"\x00", b"\x0b", b"\x0c", b"#",
                  b"1#", b"(1)", b"1e+", b"1.0f", b"\xff", b"", b"  "]


@st.composite
def hostile_obj_file(draw):
    data = bytearray(draw(obj_file()))
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.integers(0, 3))
        at = draw(st.integers(0, len(data)))
        if kind == 0:  # a hostile token somewhere
            data[at:at] = draw(st.sampled_from([b" ", b"/", b""])) + draw(st.sampled_from(HOSTILE_TOKENS))
        elif kind == 1 and len(data):  # one byte replaced
            data[min(at, len(data) - 1)] = draw(st.integers(0, 255))
        elif kind == 2:  # a cut
            data = data[:at]
        else:  # a byte deleted
            del data[at:at + 1]
    return bytes(data)


SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(obj_file())
def test_compiled_matches_reference_and_plain_parser(data):
    fast = assert_readers_agree(data)
    assert not isinstance(fast, str), fast  # generated files are well formed (indices in range)
    plain = obj._mesh(PATH, plain_scan(data))
    assert _same_mesh(fast, plain)


@SETTINGS
@given(hostile_obj_file())
def test_compiled_matches_reference_on_hostile_files(data):
    assert_readers_agree(data)


def test_generated_files_take_the_compiled_path():
    """The well-formed files above are the compiled scan's own (not handed to the reference): otherwise
    the comparison would prove nothing about it."""
    data = (b"o A\r\nv 1e-5 1E+02 -0 0.5 0.25 1\r\nv\t1  2 3 1.0\r\nv 5. .5 +1.5\r\nvt 0.5\r\nvt 1 0 0\r\n"
            b"vn 0 0 1\r\nusemtl m\r\ns 1\r\nl 1 2\r\n# c\r\n\r\nf 1/1/1 2/2/1 3/1/1 -1/-1/-1\r\ng B\r\n"
            b"f 1//1 2//1 \\\r\n3//1\r\nf 1 2 3")
    buf = obj.normalised_lines(data.replace(b"\r\n", b"\n"))
    scan = obj._compiled_scan(buf)
    assert isinstance(scan, obj._Scan)
    assert _same_mesh(assert_readers_agree(data), obj._mesh(PATH, plain_scan(data)))
    assert scan.fields == (True, False, False)


# ---------------------------------------------------------------------------------------------------
# the scan in chunks (one thread each): the same result whatever the cut
# ---------------------------------------------------------------------------------------------------
class _Chunked:
    """``bakekit._objparse`` with ``scan_obj`` cutting every buffer into up to ``threads`` chunks of at least
    one byte (the module's own floor is 4 MiB, which no generated file reaches)."""

    def __init__(self, threads: int):
        self.threads, self.real = threads, obj._objparse

    def scan_obj(self, buf, threads=1):
        return self.real.scan_obj(buf, self.threads, 1)

    def __getattr__(self, name):
        return getattr(self.real, name)


def _read_chunked(data: bytes, threads: int):
    real, obj._objparse = obj._objparse, _Chunked(threads)
    try:
        return _read(data, True)
    finally:
        obj._objparse = real


def assert_chunks_agree(data: bytes, threads: int):
    """The scan in ``threads`` chunks gives the one-chunk scan's buffers bit for bit when that reads the
    file; when it hands the file over (indented lines, or to the reference parser) so does the chunked one,
    and the reader's outcome (mesh or one-line error) is the same."""
    buf = obj.normalised_lines(data)
    whole = obj._objparse.scan_obj(buf, 1)
    cut = obj._objparse.scan_obj(buf, threads, 1)
    if isinstance(whole, int):
        assert isinstance(cut, int), data[:400]
        single, chunked = _read(data, True), _read_chunked(data, threads)
        if isinstance(single, str) or isinstance(chunked, str):
            assert single == chunked, data[:400]
        else:
            assert _same_mesh(single, chunked), data[:400]
    else:
        assert [bytes(a) for a in whole] == [bytes(b) for b in cut], data[:400]


@SETTINGS
@given(obj_file(), st.integers(2, 64))
def test_chunked_scan_matches_one_chunk(data, threads):
    assert_chunks_agree(data, threads)


@SETTINGS
@given(hostile_obj_file(), st.integers(2, 64))
def test_chunked_scan_matches_one_chunk_on_hostile_files(data, threads):
    assert_chunks_agree(data, threads)


def _lines_obj(n_triangles: int) -> bytes:
    """A strip of triangles, each written with its own v/vt/vn lines and negative indices, every tenth after
    an ``o`` statement: negative indices and names fall on both sides of every cut."""
    out = []
    for t in range(n_triangles):
        if t % 10 == 0:
            out.append(f"o part{t // 10}\n")
        for k in range(3):
            out.append(f"v {t + 0.1 * k!r} {0.5 * k} {1.0 / (t + k + 1)!r}\nvt {0.25 * k} 0.5\nvn 0 0 1\n")
        out.append("f -3/-3/-3 -2/-2/-2 -1/-1/-1\n" if t % 2 else f"f {3 * t + 1}/{3 * t + 1}/{3 * t + 1} "
                   f"-2/-2/-2 {3 * t + 3}/-1/{3 * t + 3}\n")
    return "".join(out).encode()


@pytest.mark.parametrize("threads", [2, 3, 7, 64])
def test_chunk_cuts_keep_negative_indices_lines_and_names(threads):
    data = _lines_obj(200)
    assert_chunks_agree(data, threads)
    mesh = _read_chunked(data, threads)
    assert _same_mesh(mesh, obj._mesh(PATH, plain_scan(data)))
    assert len(mesh.part_names) == 20
    # a negative index reaching before the first line, in a late chunk: handed to the reference, which names it
    bad = data + b"f -3 -2 -99999\n"
    message = _read_chunked(bad, threads)
    assert isinstance(message, str) and f"line {bad.count(bytes([10]))}" in message
    assert message == _read(bad, False)


def test_a_large_file_is_scanned_in_chunks():
    """Past the 4 MiB floor the module's own cut applies (two threads here): the same buffers as one chunk."""
    positions = (np.arange(3 * 400_000, dtype=np.float64).reshape(-1, 3) / 7.0).tolist()
    text = "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in positions)
    faces = "".join(f"f {i + 1} {i + 2} -1\n" for i in range(0, 400_000 - 2, 2))
    buf = obj.normalised_lines((text + faces).encode())
    assert len(buf) > 2 * (1 << 22)
    whole, cut = obj._objparse.scan_obj(buf, 1), obj._objparse.scan_obj(buf, 2)
    assert not isinstance(whole, int)
    assert [bytes(a) for a in whole] == [bytes(b) for b in cut]


@pytest.mark.parametrize("text, fragment", [
    (b"v 0 0 0\nv 1 0 0\nv 0 1 nan\nf 1 2 3\n", "non-finite"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 1e999\nf 1 2 3\n", "non-finite"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 1e\nf 1 2 3\n", "line 3"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0 0 0 0 0 0\nf 1 2 3\n", "line 3"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0\nf 1 2 3\n", "line 4"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", "line 4"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3/\n", "line 4"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 \\\n4\n", "line 4"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\r\rf 1 2 99999999999999999999\n", "line 5"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf\n", "line 4: a face needs at least 3 vertices, this one has 0"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf \n", "line 5: a face needs at least 3 vertices, this one has 0"),
])
def test_faults_keep_their_one_line_errors(tmp_path, text, fragment):
    (tmp_path / "bad.obj").write_bytes(text)
    with pytest.raises(MeshError, match=fragment) as info:
        read_mesh(tmp_path / "bad.obj")
    assert "bad.obj" in str(info.value) and "\n" not in str(info.value)
    assert_readers_agree(text)


# ---------------------------------------------------------------------------------------------------
# floats, bit for bit against float()
# ---------------------------------------------------------------------------------------------------
def _scan_floats(tokens: list[bytes]):
    result = obj.numbers_per_line(b" ".join(tokens) + b"\n")
    return None if result is None else result[0]


def _bits(values) -> list[int]:
    return [struct.unpack("<q", struct.pack("<d", x))[0] for x in values]


def _midpoint_texts(x: float) -> list[bytes]:
    """Decimal strings at and around the midpoint between ``x`` and the next double up: the cases where
    a conversion that rounds twice goes wrong."""
    if not math.isfinite(x) or not math.isfinite(math.nextafter(x, math.inf)):
        return []
    with localcontext() as context:
        context.prec = 1200  # exact: a double has at most 767 significant decimal digits
        mid = (Decimal(x) + Decimal(math.nextafter(x, math.inf))) / 2
    out = []
    for digits in (17, 18, 19, 20, 25, 40):
        text = format(mid, f".{digits}e")
        out.append(text.encode())
        mantissa, exponent = text.split("e")
        last = int(mantissa[-1])
        for d in {max(last - 1, 0), min(last + 1, 9)}:
            out.append(f"{mantissa[:-1]}{d}e{exponent}".encode())
    out.append(format(mid, "f").encode()[:60])
    return out


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e300, 1e300) | st.floats(1e-30, 1e30), min_size=1, max_size=20), st.integers(0, 25))
def test_floats_are_correctly_rounded(xs, digits):
    tokens = []
    for x in xs:
        tokens += [repr(x).encode(), (b"%.*e" % (digits, x)), (b"%.*g" % (max(digits, 1), x))]
        tokens += _midpoint_texts(x)
    values = _scan_floats(tokens)
    assert values is not None
    assert _bits(values) == _bits([float(t) for t in tokens])


@settings(max_examples=300, deadline=None)
@given(st.text("0123456789", min_size=1, max_size=30), st.text("0123456789", max_size=30),
       st.integers(-340, 340), st.sampled_from(["", "-", "+"]))
def test_digit_strings_are_correctly_rounded(whole, fraction, exponent, sign):
    token = f"{sign}{whole}.{fraction}e{exponent}".encode()
    values = _scan_floats([token])
    reference = float(token)
    if not math.isfinite(reference):
        assert values is None  # not finite: the reference parser decides (and refuses the mesh)
    else:
        assert _bits(values) == _bits([reference])


def test_known_hard_conversions():
    tokens = [b"9007199254740993", b"9007199254740992.5", b"1.00000000000000011102230246251565404236316680908203125",
              b"1.00000000000000011102230246251565404236316680908203124", b"1e23", b"8.98846567431158e307",
              b"2.2250738585072011e-308", b"2.2250738585072012e-308", b"4.9e-324", b"2.4703282292062327e-324",
              b"1e-400", b"0.1", b"0.3", b"123456789012345678901234567890", b"-0.0", b"-0", b"0e999999",
              b"1.7976931348623157e308", b"0.000000000000000000000000000001", b"18446744073709551615",
              b"18446744073709551616e-27", b"9999999999999999999e27"]
    values = _scan_floats(tokens)
    assert _bits(values) == _bits([float(t) for t in tokens])
    assert _scan_floats([b"1.7976931348623159e308"]) is None  # rounds to inf


def test_ascii_ply_numbers_agree_with_numpy():
    rng = np.random.default_rng(5)
    x = rng.normal(size=3000) * 10.0 ** rng.integers(-30, 30, size=3000)
    lines = [" ".join(repr(float(v)) for v in row) for row in x.reshape(-1, 6)]
    text = ("\n".join(lines) + "\n").encode()
    values, counts = obj.numbers_per_line(text)
    np.testing.assert_array_equal(counts, 6)
    assert values.tobytes() == obj.parse_numbers(text, np.float64).tobytes() == x.tobytes()


# ---------------------------------------------------------------------------------------------------
# the distinct v/vt/vn combinations: the shortcut against np.unique, the numbering against the original
# ---------------------------------------------------------------------------------------------------
def _original_distinct(columns):
    """The numbering as first written (np.unique over every packed key), with ties in key order (a stable
    sort by v: trimesh's default quicksort orders them by the CPU's sort kernels)."""
    bits = 64 // len(columns)
    offset = 1 << (bits - 1)
    key = np.zeros(len(columns[0]), dtype=np.uint64)
    for i, c in enumerate(columns):
        key |= (c + offset).astype(np.uint64) << np.uint64(i * bits)
    unique_keys, inverse = np.unique(key, return_inverse=True)
    mask = np.uint64((1 << bits) - 1)
    rows = [((unique_keys >> np.uint64(i * bits)) & mask).astype(np.int64) - offset for i in range(len(columns))]
    order = rows[0].argsort(kind="stable")
    renumber = np.empty(len(order), dtype=np.int64)
    renumber[order] = np.arange(len(order))
    return renumber[inverse.reshape(-1)], [r[order] for r in rows]


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 60), st.integers(1, 400), st.integers(2, 3), st.integers(0, 2**32 - 1), st.booleans())
def test_distinct_vertices_match_np_unique(n_positions, n_corners, fields, seed, seams_only):
    rng = np.random.default_rng(seed)
    v = rng.integers(0, n_positions, n_corners)
    others = [rng.integers(0, 1 + (3 if seams_only else 50), n_corners) for _ in range(fields - 1)]
    if seams_only:  # the usual mesh: the other indices follow v except at a few seam corners
        others = [np.where(rng.random(n_corners) < 0.9, v, o) for o in others]
    columns = [v, *others]
    key = np.zeros(n_corners, dtype=np.uint64)  # v leading, as _distinct_combinations packs them
    for i, c in enumerate([v + 1, *columns[:0:-1]]):
        key |= c.astype(np.uint64) << np.uint64((fields - 1 - i) * (64 // fields))
    unique_keys, inverse = obj._unique_keys(key, v, n_positions)
    expected_keys, expected_inverse = np.unique(key, return_inverse=True)
    np.testing.assert_array_equal(unique_keys, expected_keys)
    np.testing.assert_array_equal(inverse, expected_inverse.reshape(-1))
    vertex, rows = obj._distinct_vertices(columns, n_positions)
    expected_vertex, expected_rows = _original_distinct(columns)
    np.testing.assert_array_equal(vertex, expected_vertex)
    for a, b in zip(rows, expected_rows):
        np.testing.assert_array_equal(np.arange(n_positions) if a is obj.EVERY_ROW else a, b)  # every position


@pytest.mark.parametrize("fields", [2, 3])
def test_one_index_space_numbers_vertices_as_the_general_path(fields):
    """``f 7/7/7`` corners take a shortcut (a vertex per position); it numbers them as the packed-key path."""
    rng = np.random.default_rng(fields)
    n_positions = 5000
    v = rng.integers(0, n_positions, 30000)
    v[:100] = n_positions - 1  # ties and an unused tail below it
    columns = [v] + [v.copy() for _ in range(fields - 1)]
    every = np.arange(n_positions)
    short_vertex, short_rows = obj._distinct_vertices(columns, n_positions)
    short_rows = [every[r] for r in short_rows]  # EVERY_ROW (every position used, in order) as indices
    general_vertex, general_rows = obj._distinct_combinations(columns, n_positions)
    general_rows = [every[r] for r in general_rows]
    assert np.array_equal(short_vertex, general_vertex)
    assert all(np.array_equal(a, b) for a, b in zip(short_rows, general_rows))
    columns[-1] = columns[-1].copy()
    columns[-1][5] = 0  # corner 5 (position n - 1, shared by 99 others) gets a combination of its own
    vertex, rows = obj._distinct_vertices(columns, n_positions)
    rows = [every[r] for r in rows]
    assert len(rows[0]) == len(general_rows[0]) + 1
    expected_vertex, expected_rows = obj._distinct_combinations(columns, n_positions)
    expected_rows = [every[r] for r in expected_rows]
    assert np.array_equal(vertex, expected_vertex) and all(np.array_equal(a, b) for a, b in zip(rows, expected_rows))


def test_an_exponent_past_the_cap_is_judged_exactly():
    """A huge exponent (past the scan's 100000 cap) with as many leading zeros is not cancelled out: the
    exact conversion judges it (inf here, which read_mesh's validation refuses), never a finite value by
    accident."""
    token = b"0." + b"0" * 99999 + b"1e1000000"
    assert float(token) == math.inf
    data = b"v " + token + b" 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n"
    assert obj._objparse.scan_obj(data) == 2  # handed to the reference parser
    assert obj._objparse.scan_numbers(token) is None
    assert assert_readers_agree(data).positions[0, 0] == math.inf
    small = b"0." + b"0" * 99999 + b"1e100005"  # 1e5: finite, exactly
    assert obj._objparse.scan_numbers(small) is None or \
        np.frombuffer(obj._objparse.scan_numbers(small)[0])[0] == float(small)
    mesh = assert_readers_agree(b"v " + small + b" 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n")
    assert mesh.positions[0, 0] == float(small) == 1e5


@pytest.mark.parametrize("fields", [2, 3])
def test_indices_too_large_to_pack_number_vertices_in_the_packed_order(fields):
    """Past 2^(64 // fields - 1) an index cannot be packed into one key; the lexicographic fallback numbers
    the vertices as the packed path would (by v, the vertices of one position by vn, then vt)."""
    rng = np.random.default_rng(7)
    v = rng.integers(0, 50, 400)
    others = [rng.integers(0, 4, 400) for _ in range(fields - 1)]
    packed_vertex, packed_rows = obj._distinct_combinations([v, *others], 50)
    far = 1 << (64 // fields)
    shifted = [o + far for o in others]  # every vt/vn index far away: the same order among them
    vertex, rows = obj._distinct_combinations([v, *shifted], 50)
    assert np.array_equal(vertex, packed_vertex)
    assert np.array_equal(rows[0], packed_rows[0])
    assert all(np.array_equal(r - far, p) for r, p in zip(rows[1:], packed_rows[1:]))


def _corner_pattern_obj(pattern: str, n: int = 60) -> bytes:
    """A strip of ``n`` triangles over as many v, vt and vn lines, its corners written by ``pattern``: the
    cases where the scan leaves vt's or vn's column unwritten (every corner so far has v's index there, or
    no such field) and where it must write it out, early, late, or in one chunk only."""
    out = [f"v {i!r} {i % 7 * 0.5!r} {1.0 / (i + 1)!r}\nvt {i % 5 * 0.2!r} {i % 3 * 0.3!r}\nvn 0 0 1\n"
           for i in range(n + 2)]
    for t in range(n):
        a, b, c = t + 1, t + 2, t + 3
        late = t >= n - 3
        if pattern == "same":
            out.append(f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n")
        elif pattern == "late-vt":  # one index space until the last faces, which take another uv
            out.append(f"f {a}/{a}/{a} {b}/{b if not late else a}/{b} {c}/{c}/{c}\n")
        elif pattern == "absent-then-same":  # v alone, then v/vt/vn faces
            out.append(f"f {a} {b} {c}\n" if t < n // 2 else f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n")
        elif pattern == "vn-only":
            out.append(f"f {a}//{a} {b}//{b} {c}//{c}\n")
        elif pattern == "negative":  # -1/-1/-1 names the same line of each table only while the counts agree
            out.append(f"f {a}/{a}/{a} {b}/{b}/{b} -1/-1/-1\n")
        elif pattern == "first-differs":
            out.append(f"f {a}/{b}/{a} {b}/{b}/{b} {c}/{c}/{c}\n" if t == 0 else f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n")
        elif pattern == "middle-differs":
            out.append(f"f {a}/{a}/{c} {b}/{b}/{b} {c}/{c}/{c}\n" if t == n // 2 else f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n")
    return "".join(out).encode()


@pytest.mark.parametrize("threads", [1, 2, 5, 64])
@pytest.mark.parametrize("pattern", ["same", "late-vt", "absent-then-same", "vn-only", "negative", "first-differs",
                                     "middle-differs"])
def test_vt_and_vn_columns_written_only_when_they_differ_from_v(pattern, threads):
    """The compiled scan in any number of chunks reads every corner pattern as the reference does; a file in
    one index space (``f 7/7/7``) gives v's column as vt's and vn's (no copy), and the mesh is the same."""
    data = _corner_pattern_obj(pattern)
    mesh = _read_chunked(data, threads) if threads > 1 else _read(data, True)
    reference = _read(data, False)
    assert not isinstance(reference, str), reference
    assert _same_mesh(mesh, reference), pattern
    assert_chunks_agree(data, max(threads, 2))
    result = obj._objparse.scan_obj(obj.normalised_lines(data), threads, 1)
    v_column, vt_column, vn_column = result[12:15]
    # whatever the chunks: a negative index is never taken for v's (its table's count may differ)
    assert (vt_column is v_column) == (pattern in ("same", "middle-differs"))
    assert (vn_column is v_column) == (pattern in ("same", "late-vt", "first-differs", "vn-only"))
    if pattern == "vn-only":
        assert bytes(vt_column) == bytes(len(bytes(v_column)))  # absent everywhere: zeros, never read


# ---------------------------------------------------------------------------------------------------
# the scan as the file is read (scan_obj_fd): scan_obj's result, whatever the chunks and the pieces
# ---------------------------------------------------------------------------------------------------
def assert_fd_scan_agrees(tmp_path, data: bytes, threads: int, piece: int):
    """scan_obj_fd of a file of ``data`` in ``threads`` chunks read ``piece`` bytes at a time gives
    scan_obj's buffers bit for bit (its o/g names the same texts), and None (read it whole) wherever scan_obj
    hands the file over or the text needs normalising (CR, backslash continuation)."""
    path = tmp_path / "streamed.obj"
    path.write_bytes(data)
    buf = obj.normalised_lines(data)
    with open(path, "rb") as f:
        streamed = obj._objparse.scan_obj_fd(f.fileno(), len(data), threads, 1, piece)
    plain = obj._objparse.plain_lines(data if data.endswith(b"\n") else data + b"\n")
    whole = obj._objparse.scan_obj(buf, 1)
    if not plain or isinstance(whole, int):  # to be read whole (normalised), as scan_obj is given it
        assert streamed is None, data[:400]
        return
    assert streamed is not None, data[:400]
    result, names = streamed
    assert [bytes(a) for a in whole[:16]] == [bytes(b) for b in result[:16]], data[:400]
    texts = obj._name_texts(buf, np.frombuffer(whole[16], np.int64).tolist(), np.frombuffer(whole[17], np.int64).tolist())
    assert obj._name_texts(names, np.frombuffer(result[16], np.int64).tolist(),
                           np.frombuffer(result[17], np.int64).tolist()) == texts, data[:400]


FD_SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FD_SETTINGS
@given(obj_file(), st.integers(1, 9), st.sampled_from([1, 2, 3, 7, 64, 4096]))
def test_streamed_scan_matches_the_buffer_scan(tmp_path_factory, data, threads, piece):
    assert_fd_scan_agrees(tmp_path_factory.mktemp("fd"), data, threads, piece)


@FD_SETTINGS
@given(hostile_obj_file(), st.integers(1, 9), st.sampled_from([1, 2, 5, 4096]))
def test_streamed_scan_matches_the_buffer_scan_on_hostile_files(tmp_path_factory, data, threads, piece):
    assert_fd_scan_agrees(tmp_path_factory.mktemp("fd"), data, threads, piece)


@pytest.mark.parametrize("data", [b"", b"\n", b"v 1 2 3", b"v 1 2 3\n", b"# no line end", b"v 1 2 3\r\n",
                                  b"v 1 \\\n2 3\n", b"v 1 2 3\n\\", b"  v 1 2 3\n", b"f 1 2 3\n",
                                  b"o a\nv 1 2 3\nv 1 2 4\nv 1 3 3\nf 1 2 3\ng b\nf -1 -2 -3\n"])
@pytest.mark.parametrize("threads", [1, 2, 3, 8])
@pytest.mark.parametrize("piece", [1, 2, 3, 1 << 20])
def test_streamed_scan_edges(tmp_path, data, threads, piece):
    assert_fd_scan_agrees(tmp_path, data, threads, piece)
    assert_fd_scan_agrees(tmp_path, _lines_obj(60), threads, piece)  # negative indices and names across cuts


def test_streamed_scan_of_a_file_that_shrank_says_so(tmp_path):
    path = tmp_path / "short.obj"
    path.write_bytes(b"v 1 2 3\n" * 1000)
    with open(path, "rb") as f:
        assert obj._objparse.scan_obj_fd(f.fileno(), 8001, 2, 1, 64) is None  # one byte more than it holds
        assert obj._objparse.scan_obj_fd(f.fileno(), 8000, 2, 1, 64)[0][0] is not None


@pytest.mark.parametrize("compiled", [True, False])
def test_one_index_space_with_more_uv_and_normal_lines_than_positions(compiled):
    """``f 1/1/1 ...`` over longer vt and vn tables (a line each that no corner uses): vertex k takes row k
    of each table, the extra rows are not vertices (read as an error before)."""
    data = (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 5 5\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\n"
            b"vn 1 0 0\nf 1/1/1 2/2/2 3/3/3\n")
    mesh = obj.read_obj(PATH, data, compiled=compiled)
    assert mesh.uvs.tolist() == [[0, 0], [1, 0], [0, 1]] and mesh.normals.tolist() == [[0, 0, 1]] * 3
    assert mesh.faces.tolist() == [[0, 1, 2]]


def test_read_obj_of_a_fifo_reads_to_its_end(tmp_path, monkeypatch):
    """A FIFO (size 0 to fstat) is read to its end through one open (opened twice, the second open would wait
    for a writer that has gone), not scanned as the size says (nothing)."""
    import builtins
    import io
    import threading

    fifo = tmp_path / "pipe.obj"
    os.mkfifo(fifo)
    opens = []
    real_open = io.open

    def counted(file, *args, **kwargs):
        if os.fspath(file) == os.fspath(fifo):
            opens.append(args[:1])
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", counted)
    monkeypatch.setattr(io, "open", counted)
    text = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    meshes = []
    reader = threading.Thread(target=lambda: meshes.append(obj.read_obj(fifo)), daemon=True)
    writer = threading.Thread(target=lambda: fifo.write_bytes(text), daemon=True)
    reader.start()
    writer.start()
    reader.join(30)
    hung = reader.is_alive()
    if hung:  # let the reader's open return (EOF), so nothing is left waiting
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
    assert not hung, "read_obj of a FIFO waits for a second writer"
    assert meshes and meshes[0].faces.tolist() == [[0, 1, 2]]
    assert len([o for o in opens if "w" not in str(o)]) == 1, opens  # the reader's one open (and the writer's)
