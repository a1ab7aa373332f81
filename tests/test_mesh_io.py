"""Mesh I/O: round trips per format (glTF's v flip included), determinism, seams kept, failures named."""
from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from bakekit.errors import MeshError, OptionError
from bakekit.io.meshes import MeshData, read_mesh, smooth_normals, split_vertices_by_corner, write_mesh


def quad_with_seam(rng=None, colors=True, tangents=True) -> MeshData:
    """Two triangles of a unit square plus a third sharing an edge, with a uv seam at vertex 1/4."""
    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [1, 0, 0], [2, 0, 0.5]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 2]])
    uvs = np.array([[0, 0], [0.5, 0], [0.5, 1], [0, 1], [0.6, 0], [1.0, 0.25]])
    n = np.array([[0, 0, 1]] * 6, float)
    t = np.array([[1, 0, 0, 1]] * 4 + [[1, 0, 0, -1]] * 2, float)
    c = np.linspace(0, 1, 24).reshape(6, 4)
    return MeshData(positions, faces, normals=n, uvs=uvs, tangents=t if tangents else None,
                    colors=c if colors else None)


def corners(mesh, name):
    return getattr(mesh, name)[mesh.faces]


@pytest.mark.parametrize("ext", [".glb", ".gltf", ".ply", ".obj"])
def test_round_trip_keeps_every_corner(tmp_path, ext):
    mesh = quad_with_seam()
    info = write_mesh(tmp_path / f"m{ext}", mesh)
    assert info["vertices"] == 6 and info["faces"] == 3 and info["bytes"] == (tmp_path / f"m{ext}").stat().st_size
    back = read_mesh(tmp_path / f"m{ext}")
    assert back.n_faces == 3
    np.testing.assert_allclose(corners(back, "positions"), corners(mesh, "positions"), atol=1e-6)
    np.testing.assert_allclose(corners(back, "uvs"), corners(mesh, "uvs"), atol=1e-6)
    np.testing.assert_allclose(corners(back, "normals"), corners(mesh, "normals"), atol=1e-6)
    if ext == ".obj":
        assert back.tangents is None  # OBJ cannot carry tangents (documented)
        np.testing.assert_allclose(corners(back, "colors")[..., :3], corners(mesh, "colors")[..., :3], atol=1e-6)
    else:
        np.testing.assert_allclose(corners(back, "tangents"), corners(mesh, "tangents"), atol=1e-6)
        tol = 0.5 / 255 + 1e-9 if ext == ".ply" else 1e-6
        np.testing.assert_allclose(corners(back, "colors"), corners(mesh, "colors"), atol=tol)
    # the seam survives: vertices 1 and 4 share a position but not a uv
    assert back.n_vertices == 6


@pytest.mark.parametrize("ext", [".glb", ".gltf", ".ply", ".obj"])
def test_writes_are_byte_identical(tmp_path, ext):
    mesh = quad_with_seam()
    write_mesh(tmp_path / f"a{ext}", mesh)
    write_mesh(tmp_path / f"b{ext}", quad_with_seam())
    assert (tmp_path / f"a{ext}").read_bytes() == (tmp_path / f"b{ext}").read_bytes()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def glb_json(path):
    data = path.read_bytes()
    length, kind = struct.unpack_from("<II", data, 12)
    assert kind == 0x4E4F534A
    return json.loads(data[20:20 + length]), data[20 + length + 8:]


def test_glb_stores_v_down_and_reads_v_up(tmp_path):
    mesh = quad_with_seam()
    write_mesh(tmp_path / "m.glb", mesh)
    doc, body = glb_json(tmp_path / "m.glb")
    prim = doc["meshes"][0]["primitives"][0]
    assert set(prim["attributes"]) == {"POSITION", "NORMAL", "TEXCOORD_0", "TANGENT", "COLOR_0"}
    acc = doc["accessors"][prim["attributes"]["TEXCOORD_0"]]
    view = doc["bufferViews"][acc["bufferView"]]
    stored = np.frombuffer(body, "<f4", count=2 * acc["count"], offset=view["byteOffset"]).reshape(-1, 2)
    np.testing.assert_allclose(stored[:, 1], 1.0 - mesh.uvs[:, 1], atol=1e-7)  # glTF v-down on disk
    assert doc["accessors"][prim["attributes"]["TANGENT"]]["type"] == "VEC4"
    back = read_mesh(tmp_path / "m.glb")
    np.testing.assert_allclose(back.uvs, mesh.uvs, atol=1e-7)  # v-up in memory


def test_glb_readable_by_trimesh_with_uv_convention(tmp_path):
    import trimesh

    mesh = quad_with_seam()
    write_mesh(tmp_path / "m.glb", mesh)
    scene = trimesh.load(tmp_path / "m.glb", process=False, force="scene")
    geom = next(iter(scene.geometry.values()))
    np.testing.assert_allclose(geom.visual.uv, mesh.uvs, atol=1e-6)  # trimesh also converts to v-up


def test_gltf_node_transform_and_mirror(tmp_path):
    mesh = quad_with_seam(colors=False)
    write_mesh(tmp_path / "m.glb", mesh)
    doc, body = glb_json(tmp_path / "m.glb")
    doc["nodes"] = [{"children": [1]}, {"mesh": 0, "scale": [-2.0, 1.0, 1.0], "translation": [0, 0, 3]}]
    # rewrite as .gltf with the buffer embedded
    import base64

    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(body).decode()
    (tmp_path / "t.gltf").write_text(json.dumps(doc))
    back = read_mesh(tmp_path / "t.gltf")
    expected = mesh.positions * [-2, 1, 1] + [0, 0, 3]
    np.testing.assert_allclose(back.positions, expected, atol=1e-6)
    np.testing.assert_array_equal(back.faces, mesh.faces[:, ::-1])  # a mirror reverses the winding
    np.testing.assert_allclose(back.tangents[:, 3], -mesh.tangents[:, 3])
    np.testing.assert_allclose(back.tangents[:, 0], -1.0)


def test_stl_and_off_read_through_trimesh(tmp_path):
    import trimesh

    box = trimesh.creation.box()
    box.export(tmp_path / "b.stl")
    box.export(tmp_path / "b.off")
    for name in ("b.stl", "b.off"):
        m = read_mesh(tmp_path / name)
        assert m.n_faces == 12 and m.uvs is None
        np.testing.assert_allclose(np.sort(np.unique(m.positions, axis=0).ravel()),
                                   np.sort(np.unique(box.vertices, axis=0).ravel()))


def test_obj_without_normals_or_uvs(tmp_path):
    (tmp_path / "a.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    m = read_mesh(tmp_path / "a.obj")
    assert m.normals is None and m.uvs is None and m.n_faces == 1


@pytest.mark.parametrize("text, fragment", [
    ("", "empty file"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no triangles"),
    ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite"),
])
def test_bad_obj_files_raise_mesh_error(tmp_path, text, fragment):
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(MeshError, match=fragment) as info:
        read_mesh(path)
    assert "bad.obj" in str(info.value)


@pytest.mark.parametrize("name, data", [("junk.glb", b"glTF\x02\x00\x00\x00garbage"), ("junk.ply", b"not a ply\n"),
                                        ("junk.gltf", b"{not json")])
def test_unreadable_files_raise_mesh_error(tmp_path, name, data):
    (tmp_path / name).write_bytes(data)
    with pytest.raises(MeshError, match=name):
        read_mesh(tmp_path / name)


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(Exception, match="no such file"):
        read_mesh(tmp_path / "nope.obj")
    (tmp_path / "x.fbx").write_text("x")
    with pytest.raises(MeshError, match="unknown mesh format"):
        read_mesh(tmp_path / "x.fbx")
    with pytest.raises(OptionError, match="cannot write"):
        write_mesh(tmp_path / "x.fbx", quad_with_seam())


def test_write_refuses_nan_and_leaves_nothing(tmp_path):
    mesh = quad_with_seam()
    mesh.positions[2, 1] = np.nan
    with pytest.raises(MeshError, match="non-finite"):
        write_mesh(tmp_path / "m.glb", mesh)
    assert list(tmp_path.iterdir()) == []


def test_split_vertices_by_corner_makes_per_vertex_tangents_exact():
    mesh = quad_with_seam(tangents=False)
    ct = np.zeros((3, 3, 4))
    ct[..., 0] = 1.0
    ct[..., 3] = 1.0
    ct[1, 0] = (0, 1, 0, -1)  # vertex 0 gets two different tangents
    split = split_vertices_by_corner(mesh, ct)
    assert split.n_vertices == mesh.n_vertices + 1
    np.testing.assert_array_equal(split.tangents[split.faces], ct)
    np.testing.assert_array_equal(split.positions[split.faces], mesh.positions[mesh.faces])
    np.testing.assert_array_equal(split.uvs[split.faces], mesh.uvs[mesh.faces])


def test_smooth_normals_weld_across_seams():
    mesh = quad_with_seam()
    n = smooth_normals(mesh.positions, mesh.faces)
    np.testing.assert_allclose(n[1], n[4])  # same position, different uv: same normal
    assert np.isfinite(n).all()
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)


def test_smooth_normals_fallback_where_every_face_is_degenerate():
    # vertices 0-2: a real triangle; 3-5: a triangle collapsed to a line, so no normal exists there
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [7, 0, 0]], dtype=np.float64)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    n = smooth_normals(positions, faces)
    np.testing.assert_array_equal(n[:3], [[0, 0, 1]] * 3)
    np.testing.assert_array_equal(n[3:], [[0, 0, 1]] * 3)  # the default fallback, never NaN
    n = smooth_normals(positions, faces, fallback=None)
    np.testing.assert_array_equal(n[:3], [[0, 0, 1]] * 3)
    np.testing.assert_array_equal(n[3:], np.zeros((3, 3)))  # left for the caller to define


def test_large_binary_ply_round_trip(tmp_path, rng):
    positions = rng.normal(size=(20000, 3))
    faces = rng.integers(0, 20000, size=(40000, 3))
    mesh = MeshData(positions, faces, normals=positions / np.linalg.norm(positions, axis=1, keepdims=True),
                    uvs=rng.random((20000, 2)))
    write_mesh(tmp_path / "big.ply", mesh)
    back = read_mesh(tmp_path / "big.ply")
    np.testing.assert_array_equal(back.faces, faces)
    np.testing.assert_allclose(back.positions, positions, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(back.uvs, mesh.uvs, atol=1e-7)


def test_reads_glb_written_by_trimesh(tmp_path):
    import trimesh

    sphere = trimesh.creation.uv_sphere(radius=2.0, count=[8, 8])
    sphere.apply_translation([1, 2, 3])
    trimesh.Scene(sphere).export(tmp_path / "s.glb")
    m = read_mesh(tmp_path / "s.glb")
    assert m.n_faces == len(sphere.faces)
    np.testing.assert_allclose(np.linalg.norm(m.positions - [1, 2, 3], axis=1), 2.0, atol=1e-5)


def test_ascii_and_quad_ply_go_through_trimesh(tmp_path):
    (tmp_path / "q.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        "property float s\nproperty float t\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0 0 0\n1 0 0 1 0\n1 1 0 1 1\n0 1 0 0 1\n4 0 1 2 3\n")
    m = read_mesh(tmp_path / "q.ply")
    assert m.n_faces == 2
    np.testing.assert_allclose(m.uvs, m.positions[:, :2])


def test_truncated_binary_ply(tmp_path):
    write_mesh(tmp_path / "m.ply", quad_with_seam())
    data = (tmp_path / "m.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(data[:-10])
    with pytest.raises(MeshError, match="cut.ply"):
        read_mesh(tmp_path / "cut.ply")


def test_obj_quads_are_triangulated_with_their_uvs(tmp_path):
    (tmp_path / "q.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                                    "f 1/1 2/2 3/3 4/4\n")
    m = read_mesh(tmp_path / "q.obj")
    assert m.n_faces == 2
    np.testing.assert_allclose(m.uvs, m.positions[:, :2])
