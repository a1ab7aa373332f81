"""Binary PLY records with list properties: the compiled walk (bakekit._objparse.ply_records) against the
run-by-run numpy reader it replaces, on generated files: several list sizes, byte orders, count types,
extra scalars and lists, and damaged files (cut short, negative lengths): same arrays or the same error."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bakekit.errors import MeshError
from bakekit.io import ply

PATH = Path("generated.ply")
COUNT_TYPES = {"uchar": "u1", "char": "i1", "ushort": "u2", "short": "i2", "int": "i4", "uint": "u4"}


@st.composite
def binary_ply(draw):
    order = draw(st.sampled_from(["<", ">"]))
    n_vertices = draw(st.integers(3, 12))
    count_type = draw(st.sampled_from(sorted(COUNT_TYPES)))
    index_type = draw(st.sampled_from(["int", "uint", "ushort"]))
    extra_list = draw(st.booleans())
    flags = draw(st.booleans())
    faces = draw(st.lists(st.lists(st.integers(0, n_vertices - 1), max_size=7), min_size=1, max_size=30))
    header = ["ply", f"format binary_{'little' if order == '<' else 'big'}_endian 1.0",
              f"element vertex {n_vertices}", "property float x", "property float y", "property float z",
              f"element face {len(faces)}"]
    header += ["property uchar flags"] if flags else []
    header += [f"property list {count_type} {index_type} vertex_indices"]
    header += ["property list uchar float texcoord"] if extra_list else []
    header += ["end_header"]
    body = bytearray(np.arange(3 * n_vertices, dtype=order + "f4").tobytes())
    ctype = order + COUNT_TYPES[count_type]
    itype = order + {"int": "i4", "uint": "u4", "ushort": "u2"}[index_type]
    for face in faces:
        if flags:
            body += b"\x05"
        body += np.array([len(face)], ctype).tobytes() + np.array(face, itype).tobytes()
        if extra_list:
            body += b"\x06" + np.arange(6, dtype=order + "f4").tobytes()
    data = bytearray(("\n".join(header) + "\n").encode()) + body
    damage = draw(st.integers(0, 5))
    if damage == 0:  # cut short
        data = data[:draw(st.integers(len(data) - len(body), len(data)))]
    elif damage == 1 and count_type in ("char", "short", "int"):  # a negative length
        at = len(data) - len(body) + 12 * n_vertices + (1 if flags else 0)
        data[at:at + np.dtype(ctype).itemsize] = np.array([-draw(st.integers(1, 9))], ctype).tobytes()
    return bytes(data)


def _read(tmp: Path, data: bytes, compiled: bool, monkeypatch):
    path = tmp / PATH
    path.write_bytes(data)
    with monkeypatch.context() as patch:
        if not compiled:
            patch.setattr(ply, "_objparse", None)
        try:
            return ply.read_ply(path)
        except MeshError as exc:
            return str(exc)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=binary_ply())
def test_compiled_walk_matches_the_run_reader(tmp_path, monkeypatch, data):
    fast = _read(tmp_path, data, True, monkeypatch)
    slow = _read(tmp_path, data, False, monkeypatch)
    if isinstance(fast, str) or isinstance(slow, str):
        assert fast == slow
        return
    for name in ("positions", "faces", "normals", "uvs", "colors", "tangents"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name


def test_mixed_triangles_and_quads_are_walked_not_run_by_run(tmp_path, monkeypatch):
    """Blender's PLY of a mesh of triangles and quads: 2000 runs of one record; the walk reads it whole."""
    faces = [[0, 1, 2], [0, 1, 2, 3]] * 1000
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
              f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    body = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "<f4").tobytes()
    body += b"".join(bytes([len(f)]) + np.array(f, "<i4").tobytes() for f in faces)
    (tmp_path / "mixed.ply").write_bytes(header.encode() + body)
    calls = []
    monkeypatch.setattr(ply, "_runs", lambda *a: calls.append(a))  # the run reader is not reached
    mesh = ply.read_ply(tmp_path / "mixed.ply")
    assert not calls and mesh.n_faces == 3000
    np.testing.assert_array_equal(mesh.faces[:3], [[0, 1, 2], [0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize("count", [2**61, 2**61 - 1, 2**63, 10**11, 10**6])
@pytest.mark.parametrize("fmt", ["binary_little_endian", "ascii"])
def test_a_record_count_the_file_cannot_hold_is_refused(tmp_path, count, fmt):
    """A hostile element count (one that wraps a size computation, or asks for terabytes) is a one-line
    truncated-file error before anything is sized by it: never a crash, a hang or an internal error."""
    from bakekit.io.meshes import MeshError
    from bakekit.io.ply import read_ply

    path = tmp_path / "hostile.ply"
    path.write_bytes(f"ply\nformat {fmt} 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     f"property float z\nelement face {count}\nproperty list uchar int vertex_indices\n"
                     f"end_header\n".encode() + bytes(60))
    with pytest.raises(MeshError, match="truncated"):
        read_ply(path)
