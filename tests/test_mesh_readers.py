"""bakekit's own OBJ and PLY readers: what artists export, read without trimesh, faults named by line/element."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from bakekit.errors import MeshError
from bakekit.io.meshes import MeshData, read_mesh, write_mesh

CUBE_OBJ = """# a unit cube: quads, shared v, per-face vt and vn, two named objects
mtllib cube.mtl
o Top_low
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
usemtl red
s off
f 1/1/1 2/2/1 3/3/1 4/4/1
o Side_low
v 0 0 0
v 1 0 0
vn 0 -1 0
usemtl blue
f -2/-4/-1 -1/-3/-1 -5/-2/-1 -6/-1/-1
"""


def test_obj_quads_negative_indices_groups(tmp_path):
    (tmp_path / "c.obj").write_text(CUBE_OBJ)
    m = read_mesh(tmp_path / "c.obj")
    assert m.n_faces == 4  # two quads, each a fan of two triangles
    corner_positions = m.positions[m.faces]
    np.testing.assert_array_equal(corner_positions[0], [[0, 0, 1], [1, 0, 1], [1, 1, 1]])
    np.testing.assert_array_equal(corner_positions[1], [[0, 0, 1], [1, 1, 1], [0, 1, 1]])  # (0, 2, 3)
    # the second quad by negative indices: v 5, 6, 2, 1 (relative to the 6 v lines read so far)
    np.testing.assert_array_equal(corner_positions[2], [[0, 0, 0], [1, 0, 0], [1, 0, 1]])
    np.testing.assert_array_equal(m.uvs[m.faces][2], [[0, 0], [1, 0], [1, 1]])
    np.testing.assert_array_equal(m.normals[m.faces][3], [[0, -1, 0]] * 3)
    assert m.part_names == ("Top_low", "Side_low")
    np.testing.assert_array_equal(m.face_parts, [0, 0, 1, 1])
    # vertex 1 is used with two uvs (0,0) and (0,1)... each distinct v/vt/vn combination is its own vertex
    assert m.n_vertices == 8


def test_obj_ngon_fan_and_vertex_colours(tmp_path):
    (tmp_path / "h.obj").write_text("v 1 0 0 1 0 0\nv 0 1 0 0 1 0\nv -1 0 0 0 0 1\nv -1 -1 0 1 1 1\n"
                                    "v 0 -1 0 0 0 0\nf 1 2 3 4 5\n")
    m = read_mesh(tmp_path / "h.obj")
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [0, 3, 4]])
    np.testing.assert_array_equal(m.colors[1], [0, 1, 0])
    assert m.part_names is None


def test_obj_groups_with_g_and_faces_before_any_name(tmp_path):
    (tmp_path / "g.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\ng a\nf 1 3 2\ng b\nf 2 1 3\ng a\nf 3 2 1\n")
    m = read_mesh(tmp_path / "g.obj")
    assert m.part_names == ("", "a", "b")
    np.testing.assert_array_equal(m.face_parts, [0, 1, 2, 1])


@pytest.mark.parametrize("text, fragment", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 x\nf 1 2 3\n", "line 3"),
    ("v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n", "line 2"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 4\n", "line 5"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", "line 4"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "line 4"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 3/1\n", "vt index"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 a\n", "line 4"),
])
def test_malformed_obj_names_the_line(tmp_path, text, fragment):
    (tmp_path / "bad.obj").write_text(text)
    with pytest.raises(MeshError, match=fragment) as info:
        read_mesh(tmp_path / "bad.obj")
    assert "bad.obj" in str(info.value) and "\n" not in str(info.value)


def test_obj_crlf_tabs_and_indentation(tmp_path):
    (tmp_path / "w.obj").write_bytes(b"v\t0 0 0\r\n  v 1 0 0\r\nv 0 1 0\r\n\tf 1 2 3\r\n")
    m = read_mesh(tmp_path / "w.obj")
    np.testing.assert_array_equal(m.positions[m.faces][0], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


def _binary_ply(faces: list[list[int]], count_type="uchar", order="<") -> bytes:
    positions = np.array([[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 256)[:-1]], "<f4")
    header = (f"ply\nformat binary_{'little' if order == '<' else 'big'}_endian 1.0\nelement vertex 255\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {len(faces)}\nproperty list {count_type} int vertex_indices\nproperty uchar flags\n"
              "element edge 1\nproperty int a\nproperty int b\nend_header\n").encode()
    body = positions.astype(order + "f4").tobytes()
    ctype = {"uchar": "u1", "ushort": "u2", "int": "i4"}[count_type]
    for f in faces:
        body += np.array([len(f)], order + ctype).tobytes() + np.array(f, order + "i4").tobytes() + b"\x07"
    return header + body + np.array([0, 1], order + "i4").tobytes()


MIXED = [[0, 1, 2], [3, 4, 5, 6], [], list(range(255)), [7, 8, 9], [7, 8, 9], [10, 11, 12, 13]]


def _fan(faces):
    out = []
    for f in faces:
        out += [[f[0], f[i], f[i + 1]] for i in range(1, len(f) - 1)]
    return np.array(out)


@pytest.mark.parametrize("count_type, order", [("uchar", "<"), ("ushort", "<"), ("int", ">")])
def test_binary_ply_with_mixed_face_sizes(tmp_path, count_type, order):
    """A triangle, a quad, a 0-vertex face, a 255-vertex face...: fans in file order, other elements skipped."""
    (tmp_path / "m.ply").write_bytes(_binary_ply(MIXED, count_type, order))
    m = read_mesh(tmp_path / "m.ply")
    np.testing.assert_array_equal(m.faces, _fan(MIXED))
    assert m.n_faces == 1 + 2 + 0 + 253 + 1 + 1 + 2


def test_ascii_ply_with_mixed_face_sizes_matches_binary(tmp_path):
    (tmp_path / "b.ply").write_bytes(_binary_ply(MIXED))
    binary = read_mesh(tmp_path / "b.ply")
    lines = ["ply", "format ascii 1.0", "element vertex 255", "property float x", "property float y",
             "property float z", f"element face {len(MIXED)}", "property list uchar int vertex_indices",
             "property uchar flags", "end_header"]
    lines += [" ".join(repr(float(np.float32(x))) for x in row) for row in binary.positions]
    lines += [" ".join(map(str, [len(f), *f, 7])) for f in MIXED]
    (tmp_path / "a.ply").write_text("\n".join(lines) + "\n")
    ascii_mesh = read_mesh(tmp_path / "a.ply")
    np.testing.assert_array_equal(ascii_mesh.faces, binary.faces)
    np.testing.assert_array_equal(ascii_mesh.positions, binary.positions)


@pytest.mark.parametrize("mutate, fragment", [
    (lambda d: d[:-30], "truncated in element 'face'"),
    (lambda d: d.replace(b"element face 7", b"element face x"), "header line"),
    (lambda d: d.replace(b"property float x\n", b""), "no x, y, z"),
])
def test_malformed_ply_names_the_element(tmp_path, mutate, fragment):
    (tmp_path / "bad.ply").write_bytes(mutate(_binary_ply(MIXED)))
    with pytest.raises(MeshError, match=fragment) as info:
        read_mesh(tmp_path / "bad.ply")
    assert "bad.ply" in str(info.value)


def test_ply_index_out_of_range_names_the_record(tmp_path):
    (tmp_path / "bad.ply").write_bytes(_binary_ply([[0, 1, 2], [0, 1, 300]]))
    with pytest.raises(MeshError, match="element 'face' record 1"):
        read_mesh(tmp_path / "bad.ply")


def test_ascii_ply_bad_value_names_the_record(tmp_path):
    (tmp_path / "bad.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                                      "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                                      "end_header\n0 0 0\n1 0 0\n0 one 0\n3 0 1 2\n")
    with pytest.raises(MeshError, match="element 'vertex' record 2"):
        read_mesh(tmp_path / "bad.ply")


def test_obj_ply_gltf_do_not_import_trimesh(tmp_path):
    mesh = MeshData(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), np.array([[0, 1, 2]]),
                    uvs=np.array([[0, 0], [1, 0], [0, 1]], float))
    for ext in (".obj", ".ply", ".glb", ".gltf"):
        write_mesh(tmp_path / f"m{ext}", mesh)
    code = ("import sys; from bakekit.io.meshes import read_mesh\n"
            f"for e in ('.obj', '.ply', '.glb', '.gltf'): read_mesh({str(tmp_path)!r} + '/m' + e)\n"
            "print('trimesh' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_obj_numbering_is_trimesh_s_with_ties_in_a_stable_order(tmp_path):
    """Vertices are numbered as trimesh numbers them (the distinct v/vt/vn combinations by position index),
    except among the vertices of one position: trimesh orders those with numpy's default quicksort, which
    depends on the CPU's sort kernels; bakekit keeps them in their key order, the same on every machine. So
    every corner has trimesh's attributes, and vertex k comes from trimesh's vertex k's position."""
    trimesh = pytest.importorskip("trimesh")
    rng = np.random.default_rng(3)
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in rng.normal(size=(40, 3)).tolist()]
    lines += [f"vt {u!r} {v!r}" for u, v in rng.random((30, 2)).tolist()]
    lines += [f"vn {x!r} {y!r} {z!r}" for x, y, z in rng.normal(size=(20, 3)).tolist()]
    for _ in range(60):
        c = rng.integers(1, [41, 31, 21], size=(3, 3))
        lines.append("f " + " ".join(f"{a}/{b}/{n}" for a, b, n in c))
    (tmp_path / "r.obj").write_text("\n".join(lines) + "\n")
    ours = read_mesh(tmp_path / "r.obj")
    with open(tmp_path / "r.obj", "rb") as fh:
        theirs = next(iter(trimesh.exchange.obj.load_obj(fh, resolver=None)["geometry"].values()))
    for mine, their in ((ours.positions, theirs["vertices"]), (ours.uvs, theirs["visual"].uv),
                        (ours.normals, theirs["vertex_normals"])):
        np.testing.assert_array_equal(mine[ours.faces], their[theirs["faces"]])  # every corner's attribute
    # vertex k comes from the same position as trimesh's vertex k (vertices of one position share it)
    np.testing.assert_array_equal(ours.positions, theirs["vertices"])


def test_binary_ply_with_no_faces_is_a_mesh_without_triangles(tmp_path):
    header = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
              b"property float z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n")
    (tmp_path / "e.ply").write_bytes(header + bytes(36))
    with pytest.raises(MeshError, match="no triangles"):
        read_mesh(tmp_path / "e.ply")


def test_obj_objects_with_different_corner_forms(tmp_path):
    """Blender writes v//vn for an object without uvs beside v/vt/vn ones: both read, uvs dropped."""
    text = ("o A\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1\n"
            "o B\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf 4//1 5//1 6//1\no C\nf 4 6 5\n")
    (tmp_path / "m.obj").write_text(text)
    m = read_mesh(tmp_path / "m.obj")
    assert m.n_faces == 3 and m.uvs is None and m.normals is None
    np.testing.assert_array_equal(m.positions[m.faces][1], [[0, 0, 1], [1, 0, 1], [0, 1, 1]])
    np.testing.assert_array_equal(m.positions[m.faces][2], [[0, 0, 1], [0, 1, 1], [1, 0, 1]])
    assert m.part_names == ("A", "B", "C")


@pytest.mark.parametrize("face", ["f 1/1/1 2 3/3", "f 1/1/1 2/2/1/4 3/3/1", "f 1//1 2/1/1 3//1"])
def test_obj_face_mixing_corner_forms_names_the_line(tmp_path, face):
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n" + face + "\n")
    with pytest.raises(MeshError, match="line 6"):
        read_mesh(tmp_path / "bad.obj")


def test_meshio_bench_cases_are_the_formats_they_claim(tmp_path):
    """The bench's files (Blender-style OBJ, bakekit OBJ, binary/ASCII PLY, GLB) read back as the source
    mesh within each format's rounding, faces in order; Blender's OBJ indexes three separate tables."""
    from bakekit_cli.bench.mesh import displaced_sphere
    from bakekit_cli.bench.meshio import _corner_error, write_cases

    source = displaced_sphere(24, 12)
    paths = write_cases(tmp_path, source)
    # |coordinates| < 2: float32 rounds by at most 2^-24; 6 decimals by 5e-7; %.8g by 5e-8 of |x| <= 1.2
    bound = {"OBJ (Blender)": 5e-7 + 1e-15, "OBJ (bakekit)": 0.0, "PLY binary": 2 ** -24,
             "PLY ASCII": 2 ** -24 + 6e-8, "GLB": 2 ** -24}
    for label, path in paths.items():
        mesh = read_mesh(path)
        assert _corner_error(source, mesh.positions, mesh.faces) <= bound[label], label
    faces = [line.split()[1:] for line in paths["OBJ (Blender)"].read_text().splitlines() if line.startswith("f ")]
    v, vt, vn = zip(*(corner.split("/") for corner in faces[5]))
    assert v != vt and v != vn  # not the a/a/a of bakekit's writer


def test_a_one_part_mesh_keeps_its_arrays_and_owns_them(tmp_path):
    """One part (every OBJ and PLY) is not re-stacked: its arrays come through as the reader made them,
    copied only where they were read-only views (an OBJ's faces view its scan's buffer), so every array of
    the mesh is writable and C-contiguous, as the stacking made them."""
    from cli.bench.mesh import uv_sphere

    for ext in (".obj", ".ply", ".glb"):
        path = tmp_path / f"m{ext}"
        write_mesh(path, uv_sphere(8, 4))
        mesh = read_mesh(path)
        for name in ("positions", "faces", "normals", "uvs"):
            a = getattr(mesh, name)
            assert a.flags.writeable and a.flags.c_contiguous, (ext, name)
        assert mesh.n_faces == uv_sphere(8, 4).n_faces
