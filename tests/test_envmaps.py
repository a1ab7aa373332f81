"""The one cube-map folder reader and writer (bakekit.io.envmaps), shared by cubemap, compare and preview."""
from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_one_line_error

from bakekit.bakes.cubemap import read_cube
from bakekit.conventions import CUBE_FACE_NAMES
from bakekit.errors import InputError
from bakekit.io.envmaps import (MANIFEST, NAME_SCHEMES, cube_face_paths, cube_source_files, manifest_dict,
                                read_cube_folder, write_manifest)
from bakekit.io.images import write_image


def _faces(rng, n=4):
    return rng.random((6, n, n, 3)).astype(np.float32)


def _write_faces(folder, faces, scheme, ext=".exr"):
    folder.mkdir()
    for stem, face in zip(NAME_SCHEMES[scheme], faces):
        write_image(folder / f"{stem}{ext}", face, depth="float" if ext == ".exr" else "8")


@pytest.mark.parametrize("scheme", list(NAME_SCHEMES))
def test_every_naming_scheme_is_found_in_gl_order(tmp_path, rng, scheme):
    faces = _faces(rng)
    _write_faces(tmp_path / "c", faces, scheme)
    paths, how = cube_face_paths(tmp_path / "c")
    assert how == scheme
    assert [p.stem for p in paths] == list(NAME_SCHEMES[scheme])
    cube = read_cube_folder(tmp_path / "c")
    np.testing.assert_array_equal(cube.pixels, faces)  # face k of the scheme is GL face k
    assert not cube.is_integer and cube.depth == "float"


def test_a_manifest_wins_and_any_face_keys_work(tmp_path, rng):
    faces = _faces(rng)
    _write_faces(tmp_path / "c", faces[::-1], "posx")  # files named for the wrong faces ...
    # ... and a foreign manifest that pairs them right, by +x ... -z keys
    (tmp_path / "c" / MANIFEST).write_text(json.dumps({k: f"{n}.exr" for k, n in
                                                       zip(("+x", "-x", "+y", "-y", "+z", "-z"), CUBE_FACE_NAMES[::-1])}))
    paths, how = cube_face_paths(tmp_path / "c")
    assert how == "manifest"
    assert [p.stem for p in paths] == list(CUBE_FACE_NAMES[::-1])
    np.testing.assert_array_equal(read_cube_folder(tmp_path / "c").pixels, faces)
    assert cube_source_files(tmp_path / "c")[-1] == tmp_path / "c" / MANIFEST
    assert cube_source_files(tmp_path / "c" / MANIFEST) == cube_source_files(tmp_path / "c")


def test_written_manifest_reads_back(tmp_path, rng):
    faces = _faces(rng)
    _write_faces(tmp_path / "c", faces, "right", ".exr")
    files = [f"{s}.exr" for s in NAME_SCHEMES["right"]]
    info = write_manifest(tmp_path / "c", files, 4, "float", {"names": "right"})
    data = (tmp_path / "c" / MANIFEST).read_bytes()
    assert info == {"path": str(tmp_path / "c" / MANIFEST), "bytes": len(data)}
    assert json.loads(data) == manifest_dict(files, 4, "float", {"names": "right"})
    paths, how = cube_face_paths(tmp_path / "c")
    assert how == "manifest" and [p.name for p in paths] == files


def test_missing_faces_and_empty_folders_are_named(tmp_path, rng):
    _write_faces(tmp_path / "c", _faces(rng), "px", ".png")
    (tmp_path / "c" / "nz.png").unlink()
    with pytest.raises(InputError, match="face files missing: nz.png"):
        cube_face_paths(tmp_path / "c")
    (tmp_path / "e").mkdir()
    with pytest.raises(InputError, match="no cubemap.json and no six face files"):
        cube_face_paths(tmp_path / "e")
    with pytest.raises(InputError, match="not a folder"):
        cube_face_paths(tmp_path / "c" / "px.png")
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / MANIFEST).write_text("{ not json")
    with pytest.raises(InputError, match="not a readable JSON manifest"):
        cube_face_paths(tmp_path / "m")


@pytest.mark.parametrize("scheme", ["px", "right"])
def test_compare_reads_folders_of_any_naming_scheme(invoke, tmp_path, rng, scheme):
    """``compare`` used to look for posx.* only: a folder ``cubemap --names px`` wrote was unreadable."""
    faces = _faces(rng)
    _write_faces(tmp_path / "a", faces, "posx")
    _write_faces(tmp_path / "b", faces, scheme)
    result = invoke("compare", tmp_path / "a", tmp_path / "b", "--json")
    assert result.exit_code == 0, result.output
    stats = json.loads(result.stdout)
    assert stats["stats"]["max_abs"] == 0 and stats["stats"]["texels"] == 6 * 16
    # one face changed in b shows up in that face only
    changed = faces.copy()
    changed[3] += 0.25
    write_image(tmp_path / "b" / f"{NAME_SCHEMES[scheme][3]}.exr", changed[3], depth="float")
    stats = json.loads(invoke("compare", tmp_path / "a", tmp_path / "b", "--json").stdout)["stats"]
    per_face = {name: f["max_abs"] for name, f in stats["faces"].items()}
    assert per_face.pop("negy") == pytest.approx(0.25, abs=1e-6)
    assert set(per_face.values()) == {0}


def test_compare_reads_what_cubemap_names_px_wrote(invoke, tmp_path, rng):
    pano = rng.random((16, 32, 3)).astype(np.float32)
    write_image(tmp_path / "p.exr", pano, depth="float")
    for name, scheme in (("a", "posx"), ("b", "px")):
        r = invoke("cubemap", tmp_path / "p.exr", "--names", scheme, "--size", "8", "-o", tmp_path / name)
        assert r.exit_code == 0, r.output
        (tmp_path / name / MANIFEST).unlink()  # found by name alone
    result = invoke("compare", tmp_path / "a", tmp_path / "b", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["stats"]["max_abs"] == 0
    np.testing.assert_array_equal(read_cube(tmp_path / "a"), read_cube(tmp_path / "b"))


def test_compare_names_a_folder_without_faces(invoke, tmp_path, rng):
    _write_faces(tmp_path / "a", _faces(rng), "posx")
    (tmp_path / "b").mkdir()
    assert_one_line_error(invoke("compare", tmp_path / "a", tmp_path / "b"), 1, "no six face files")
