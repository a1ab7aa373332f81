"""Untrusted glTF: URIs stay in the asset's folder, every malformed reference is one named line."""
from __future__ import annotations

import base64
import json

import numpy as np
import pytest

from bakekit.errors import MeshError
from bakekit.io.meshes import read_mesh

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4").tobytes()


def gltf_doc(uri=None, **changes) -> dict:
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
           "bufferViews": [{"buffer": 0, "byteLength": len(TRIANGLE)}],
           "buffers": [{"byteLength": len(TRIANGLE),
                        "uri": uri or "data:application/octet-stream;base64," + base64.b64encode(TRIANGLE).decode()}]}
    doc.update(changes)
    return doc


def write(path, doc):
    path.write_text(json.dumps(doc))
    return path


def test_data_uri_and_buffer_in_the_folder_are_read_and_listed(tmp_path):
    assert read_mesh(write(tmp_path / "a.gltf", gltf_doc())).sources == ()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "t.bin").write_bytes(TRIANGLE)
    m = read_mesh(write(tmp_path / "b.gltf", gltf_doc("sub/t.bin")))
    assert m.n_faces == 1 and m.sources == (tmp_path / "sub" / "t.bin",)


@pytest.mark.parametrize("uri", ["../secret.bin", "{abs}", "sub/../../secret.bin", "link.bin", "file://{abs}"])
def test_buffers_outside_the_folder_are_refused(tmp_path, uri):
    (tmp_path / "secret.bin").write_bytes(TRIANGLE)
    asset = tmp_path / "asset"
    asset.mkdir()
    (asset / "sub").mkdir()
    (asset / "link.bin").symlink_to(tmp_path / "secret.bin")
    uri = uri.format(abs=tmp_path / "secret.bin")
    path = write(asset / "a.gltf", gltf_doc(uri))
    with pytest.raises(MeshError, match="outside the asset's folder; pass `allow_external_uris`") as info:
        read_mesh(path)
    assert "a.gltf" in str(info.value)
    m = read_mesh(path, allow_external_uris=True)
    assert m.n_faces == 1 and len(m.sources) == 1


def test_external_images_are_refused(tmp_path):
    path = write(tmp_path / "a.gltf", gltf_doc(images=[{"uri": "../../etc/passwd"}]))
    with pytest.raises(MeshError, match="image 0"):
        read_mesh(path)


def test_http_buffer_is_refused(tmp_path):
    with pytest.raises(MeshError, match="only files can be read"):
        read_mesh(write(tmp_path / "a.gltf", gltf_doc("http://example.com/x.bin")))


@pytest.mark.parametrize("changes, fragment", [
    ({"meshes": [{"primitives": [{"attributes": {"POSITION": 9999}}]}]}, "accessor 9999, which does not exist"),
    ({"nodes": [{"mesh": 3}]}, "mesh 3, which does not exist"),
    ({"nodes": [{"mesh": 0, "children": [7]}]}, "node 7, which does not exist"),
    ({"scene": 2}, "scene 2, which does not exist"),
    ({"accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "quaternion"}]},
     "unknown type 'quaternion'"),
    ({"accessors": [{"bufferView": 0, "componentType": 1, "count": 3, "type": "VEC3"}]}, "unknown componentType"),
    ({"accessors": [{"bufferView": 5, "componentType": 5126, "count": 3, "type": "VEC3"}]}, "bufferView 5"),
    ({"bufferViews": [{"buffer": 4, "byteLength": 36}]}, "buffer 4"),
    ({"nodes": [{"mesh": 0, "rotation": [1, 2]}]}, "rotation must be 4 finite numbers"),
    ({"nodes": [{"mesh": 0, "matrix": [[1, 2], [3]]}]}, "matrix must be 16 finite numbers"),
    ({"nodes": [{"mesh": 0, "translation": "up"}]}, "translation must be 3"),
    ({"accessors": [{"bufferView": 0, "componentType": 5126, "count": -1, "type": "VEC3"}]}, "count -1"),
    ({"meshes": [{"primitives": [{"mode": 4}]}]}, "no attributes"),
    ({"meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 2}]}]}, "accessor 2"),
])
def test_malformed_references_are_named(tmp_path, changes, fragment):
    with pytest.raises(MeshError, match=fragment) as info:
        read_mesh(write(tmp_path / "bad.gltf", gltf_doc(**changes)))
    message = str(info.value)
    assert "bad.gltf" in message and "\n" not in message


@pytest.mark.parametrize("low_text", ["v 0 0 0\nv 0 0 0\nv 0 0 0\n", "v 0 0 0\nv 1 0 0\nv 2 0 0\n"])
def test_degenerate_low_is_a_failed_bake_naming_the_mesh(invoke, tmp_path, low_text):
    from conftest import assert_one_line_error

    (tmp_path / "low.obj").write_text(low_text + "vt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    write(tmp_path / "high.gltf", gltf_doc())
    result = invoke("mesh", tmp_path / "high.gltf", tmp_path / "low.obj", "-o", tmp_path / "n.png", "--size", "8")
    assert_one_line_error(result, 1, "low.obj", "degenerate")
    assert "--front" not in result.stderr
    assert not (tmp_path / "n.png").exists()


def test_cli_refuses_an_escaping_buffer(invoke, tmp_path):
    from conftest import assert_one_line_error

    (tmp_path / "secret.bin").write_bytes(TRIANGLE)
    (tmp_path / "asset").mkdir()
    write(tmp_path / "asset" / "high.gltf", gltf_doc("../secret.bin"))
    write(tmp_path / "low.gltf", gltf_doc())
    result = invoke("mesh", tmp_path / "asset" / "high.gltf", tmp_path / "low.gltf", "-o", tmp_path / "n.png",
                    "--size", "8")
    assert_one_line_error(result, 1, "high.gltf", "--allow-external-uris")


def test_lightvec_depfile_lists_external_buffers(invoke, tmp_path):
    normals = np.array([[0, 0, 1]] * 3, "<f4").tobytes()
    uvs = np.array([[0, 0], [1, 0], [0, 1]], "<f4").tobytes()
    (tmp_path / "geo.bin").write_bytes(TRIANGLE + normals + uvs)
    doc = gltf_doc("geo.bin")
    doc["buffers"][0]["byteLength"] = len(TRIANGLE + normals + uvs)
    doc["bufferViews"] += [{"buffer": 0, "byteOffset": 36, "byteLength": 36},
                           {"buffer": 0, "byteOffset": 72, "byteLength": 24}]
    doc["accessors"] += [{"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
                         {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC2"}]
    doc["meshes"][0]["primitives"][0]["attributes"].update(NORMAL=1, TEXCOORD_0=2)
    write(tmp_path / "m.gltf", doc)
    result = invoke("lightvec", tmp_path / "m.gltf", "--light", "1,2,3", "-o", tmp_path / "lv.glb",
                    "--depfile", tmp_path / "lv.d")
    assert result.exit_code == 0, result.stderr
    assert "geo.bin" in (tmp_path / "lv.d").read_text()
