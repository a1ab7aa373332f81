"""``bakekit mesh`` end to end: --match-names, UDIM tiles, --allow-external-uris, the README's pipeline."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_one_line_error

from bakekit.encode import decode_vectors
from bakekit.io.images import read_image
from bakekit.io.meshes import MeshData, read_mesh, write_mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_bake_groups import TILT, _obj, _quad  # noqa: E402


@pytest.fixture
def pairs(tmp_path):
    tilt_a = (np.sin(TILT), 0.0, np.cos(TILT))
    tilt_b = (-np.sin(TILT), 0.0, np.cos(TILT))
    (tmp_path / "high.obj").write_text(_obj([_quad("A_high", 0.0, 0.0, 0, tilt_a, False),
                                             _quad("B_high", 0.03, 0.5, 0, tilt_b, False)]))
    (tmp_path / "low.obj").write_text(_obj([_quad("A_low", 0.0, 0.0, 0.0), _quad("B_low", 0.03, 0.5, 0.5)]))
    return tmp_path


def _left_x(path):
    x = decode_vectors(read_image(path).pixels)[:, :, 0]
    return x[4:-4, 4:12]  # inside A's island (u in [0, 0.5])


def test_match_names_keeps_pairs_apart(invoke, pairs):
    d = pairs
    args = ["mesh", d / "high.obj", d / "low.obj", "--size", "32", "--front", "0.1", "--rear", "0.1", "--padding", "0"]
    assert invoke(*args, "-o", d / "plain.png").exit_code == 0
    result = invoke(*args, "-o", d / "grouped.png", "--match-names", "--json")
    assert result.exit_code == 0, result.stderr
    assert np.allclose(_left_x(d / "grouped.png"), np.sin(TILT), atol=0.01)
    assert (np.abs(_left_x(d / "plain.png") + np.sin(TILT)) < 0.01).mean() > 0.3  # B bled into A
    summary = json.loads(result.stdout)
    assert summary["choices"]["match_names"] == "strict"


def test_match_names_strict_names_the_unmatched(invoke, pairs):
    d = pairs
    (d / "low2.obj").write_text(_obj([_quad("A_low", 0.0, 0.0, 0.0), _quad("C_low", 0.03, 0.5, 0.5)]))
    result = invoke("mesh", d / "high.obj", d / "low2.obj", "-o", d / "n.png", "--size", "16", "--match-names")
    assert_one_line_error(result, 2, "'C_low'", "'B_high'", "--match-names")
    assert not (d / "n.png").exists()
    result = invoke("mesh", d / "high.obj", d / "low2.obj", "-o", d / "n.png", "--size", "16",
                    "--match-names", "loose")
    assert result.exit_code == 0, result.stderr
    result = invoke("mesh", d / "high.obj", d / "low.obj", "-o", d / "n.png", "--size", "16",
                    "--match-names", "--match-suffix", "_lo")
    assert_one_line_error(result, 2, "--match-suffix")


def _two_tile_low():
    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    positions = np.vstack([positions, positions + [1, 0, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    uvs = positions[:, :2] * 0.9 + 0.05
    uvs[4:] += [0.1, 0.0]  # the second square in tile 1002 (u in [1, 2])
    return MeshData(positions, faces, normals=np.tile([0.0, 0.0, 1.0], (8, 1)), uvs=uvs)


def test_udim_tiles_one_image_each(invoke, tmp_path):
    low = _two_tile_low()
    write_mesh(tmp_path / "low.glb", low)
    high = MeshData(low.positions + [0, 0, 0.01], low.faces, normals=np.tile([0.0, 0.6, 0.8], (8, 1)))
    write_mesh(tmp_path / "high.ply", high)
    result = invoke("mesh", tmp_path / "high.ply", tmp_path / "low.glb", "-o", tmp_path / "n.<UDIM>.png",
                    "--size", "16", "--front", "0.1", "--rear", "0.1", "--low-out", tmp_path / "out.glb",
                    "--miss-mask", tmp_path / "miss.<UDIM>.png", "--json", "--depfile", tmp_path / "n.d")
    assert result.exit_code == 0, result.stderr
    for tile in (1001, 1002):
        image = decode_vectors(read_image(tmp_path / f"n.{tile}.png").pixels)
        assert np.allclose(image[4:-4, 4:-4], [0, 0.6, 0.8], atol=0.01)
        assert (tmp_path / f"miss.{tile}.png").exists()
    assert not list(tmp_path.glob("n.1003*"))
    outputs = [o["path"] for o in json.loads(result.stdout)["outputs"]]
    assert str(tmp_path / "n.1001.png") in outputs and str(tmp_path / "n.1002.png") in outputs
    depfile = (tmp_path / "n.d").read_text()
    assert "n.1001.png" in depfile and "n.1002.png" in depfile
    np.testing.assert_allclose(read_mesh(tmp_path / "out.glb").uvs.max(axis=0)[0], low.uvs[:, 0].max(), atol=1e-6)


def test_udim_refusals(invoke, tmp_path):
    low = _two_tile_low()
    write_mesh(tmp_path / "high.ply", low)
    write_mesh(tmp_path / "low.glb", low)
    result = invoke("mesh", tmp_path / "high.ply", tmp_path / "low.glb", "-o", tmp_path / "n.png", "--udim")
    assert_one_line_error(result, 2, "<UDIM>")
    result = invoke("mesh", tmp_path / "high.ply", tmp_path / "low.glb", "-o", tmp_path / "n.<UDIM>.png",
                    "--miss-mask", tmp_path / "miss.png")
    assert_one_line_error(result, 2, "--miss-mask", "<UDIM>")
    far = MeshData(low.positions, low.faces, normals=low.normals, uvs=low.uvs + [10.0, 0.0])
    write_mesh(tmp_path / "far.glb", far)
    result = invoke("mesh", tmp_path / "high.ply", tmp_path / "far.glb", "-o", tmp_path / "n.<UDIM>.png")
    assert_one_line_error(result, 1, "far.glb", "UDIM range")
    assert not list(tmp_path.glob("n.*.png"))


def test_allow_external_uris_and_depfile_lists_buffers(invoke, tmp_path):
    from test_gltf_hostile import TRIANGLE, gltf_doc, write

    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "tri.bin").write_bytes(TRIANGLE)
    (tmp_path / "asset").mkdir()
    doc = gltf_doc("../shared/tri.bin")
    doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = 1
    doc["accessors"].append({"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"})
    normals = np.array([[0, 0, 1]] * 3, "<f4").tobytes()
    doc["bufferViews"].append({"buffer": 1, "byteLength": len(normals)})
    doc["buffers"].append({"byteLength": len(normals), "uri": "normals.bin"})
    (tmp_path / "asset" / "normals.bin").write_bytes(normals)
    write(tmp_path / "asset" / "high.gltf", doc)
    low = MeshData(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), np.array([[0, 1, 2]]),
                   normals=np.array([[0, 0, 1.0]] * 3), uvs=np.array([[0, 0], [1, 0], [0, 1.0]]))
    write_mesh(tmp_path / "low.glb", low)
    args = ["mesh", tmp_path / "asset" / "high.gltf", tmp_path / "low.glb", "-o", tmp_path / "n.png", "--size", "8",
            "--depfile", tmp_path / "n.d"]
    assert_one_line_error(invoke(*args), 1, "high.gltf", "--allow-external-uris")
    result = invoke(*args, "--allow-external-uris")
    assert result.exit_code == 0, result.stderr
    depfile = (tmp_path / "n.d").read_text()
    assert "tri.bin" in depfile and "normals.bin" in depfile


def test_readme_pipeline_command(invoke, tmp_path):
    """The command of `make -C samples pipeline`, at a small size."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "samples"))
    import make_pipeline

    make_pipeline.main(str(tmp_path))
    result = invoke("mesh", tmp_path / "high.obj", tmp_path / "low.obj", "-o", tmp_path / "normal.png",
                    "--size", "64", "--samples", "4", "--match-names", "--cage", tmp_path / "cage.obj",
                    "--miss-mask", tmp_path / "miss.png", "--low-out", tmp_path / "low-baked.glb", "--json")
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["stats"]["misses"] == 0
    baked = read_mesh(tmp_path / "low-baked.glb")
    assert baked.tangents is not None and baked.n_faces == 6


def test_compare_udim_tile_sets(invoke, tmp_path):
    low = _two_tile_low()
    write_mesh(tmp_path / "low.glb", low)
    high = MeshData(low.positions + [0, 0, 0.01], low.faces, normals=np.tile([0.0, 0.6, 0.8], (8, 1)))
    write_mesh(tmp_path / "high.ply", high)
    for name, extra in (("a", []), ("b", []), ("c", ["--y-down"])):
        result = invoke("mesh", tmp_path / "high.ply", tmp_path / "low.glb", "-o", tmp_path / f"{name}.<UDIM>.png",
                        "--size", "16", "--front", "0.1", "--rear", "0.1", *extra)
        assert result.exit_code == 0, result.stderr
    same = invoke("compare", tmp_path / "a.<UDIM>.png", tmp_path / "b.<UDIM>.png", "--max-deg", "0.01", "--json")
    assert same.exit_code == 0, same.stderr
    summary = json.loads(same.stdout)
    assert set(summary["stats"]["tiles"]) == {"1001", "1002"} and summary["stats"]["max_deg"] == 0
    differ = invoke("compare", tmp_path / "a.<UDIM>.png", tmp_path / "c.<UDIM>.png", "--max-deg", "1")
    assert differ.exit_code == 1 and "tile 1001" in differ.stderr
    (tmp_path / "b.1002.png").unlink()
    result = invoke("compare", tmp_path / "a.<UDIM>.png", tmp_path / "b.<UDIM>.png")
    assert_one_line_error(result, 1, "only in", "1002")
    result = invoke("compare", tmp_path / "a.<UDIM>.png", tmp_path / "a.1001.png")
    assert_one_line_error(result, 2, "both arguments")
