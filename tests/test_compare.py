"""``bakekit compare``: angular error against analytic rotations, image figures against closed forms,
cube folders, masks, thresholds and the failure places (sizes, channels, encodings)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import assert_one_line_error
from hypothesis import given, settings
from hypothesis import strategies as st

from bakekit.compare import (
    heatmap_colours,
    percentile_linear,
)
from bakekit.encode import angular_error_deg, decode_vectors, encode_vectors
from bakekit.io.envmaps import cube_face_paths
from bakekit.io.images import read_image, write_image


def bumpy_normals(h=64, w=48, amp=0.5):
    """Unit normals ``(H, W, 3)`` of a smooth field, every direction in the upper hemisphere."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    nx = amp * np.sin(2 * np.pi * x / w)
    ny = amp * np.cos(2 * np.pi * y / h) * 0.8
    n = np.stack([nx, ny, np.ones_like(nx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def rotate_x(n, degrees):
    t = math.radians(degrees)
    r = np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])
    return n @ r.T


def rotation_angle_x(n, degrees):
    """Exact angle between unit v and v rotated by t about x, s^2 = vy^2 + vz^2 (the part that turns):
    v . Rv = vx^2 + s^2 cos t and |v x Rv|^2 = s^4 sin^2 t + 4 vx^2 s^2 sin^2(t/2)."""
    t = math.radians(degrees)
    s2 = n[..., 1] ** 2 + n[..., 2] ** 2
    cross = np.sqrt(s2**2 * math.sin(t) ** 2 + 4 * n[..., 0] ** 2 * s2 * math.sin(t / 2) ** 2)
    return np.degrees(np.arctan2(cross, n[..., 0] ** 2 + s2 * math.cos(t)))


def save_normals(path, n, depth="8", signed=False):
    write_image(path, encode_vectors(n, signed=signed), depth=depth)
    return path


def run_json(invoke, *args):
    result = invoke("compare", *args, "--json")
    assert result.exit_code in (0, 1), (result.stdout, result.stderr)
    return result, json.loads(result.stdout)


# -- the angle ------------------------------------------------------------------------------------------
def test_angle_known_values():
    a = np.array([[1, 0, 0], [0, 0, 1], [1, 0, 0], [0, 0, 2]], dtype=np.float32)
    b = np.array([[0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, 3, 3]], dtype=np.float32)
    for dtype in (np.float32, np.float64):
        np.testing.assert_allclose(angular_error_deg(a, b, dtype=dtype, checked=True), [90, 0, 180, 45], atol=1e-4)


def test_angle_tiny_angles_accurate():
    # acos(dot) in float32 cannot resolve 1e-3 degrees; atan2(|a x b|, a.b) does
    for deg in (1e-3, 1e-2, 0.1):
        a = np.array([[0, 0, 1.0]], dtype=np.float32)
        b = rotate_x(a.astype(np.float64), deg).astype(np.float32)
        assert angular_error_deg(a, b, dtype=np.float32)[0] == pytest.approx(deg, rel=2e-2)


def test_angle_degenerate_vectors_defined_never_nan():
    a = np.array([[0, 0, 0], [0, 0, 0], [np.nan, 0, 1], [np.inf, 0, 0], [0, 0, 1]], dtype=np.float32)
    b = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 1], [np.nan, 1, 0], [0, 0, 1e-9]], dtype=np.float32)
    for dtype in (np.float32, np.float64):
        out = angular_error_deg(a, b, dtype=dtype, checked=True)
        assert np.isfinite(out).all() and out.dtype == dtype
        np.testing.assert_array_equal(out, [0, 180, 180, 0, 180])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=300), st.floats(0, 100))
def test_percentile_matches_numpy(values, q):
    v = np.asarray(values, dtype=np.float32)
    assert percentile_linear(v.copy(), q) == pytest.approx(float(np.percentile(v, q)), rel=1e-6, abs=1e-5)


def test_decode_rg_rebuilds_z():
    n = bumpy_normals(8, 8)
    rg = encode_vectors(n)[..., :2]
    np.testing.assert_allclose(decode_vectors(rg, normalise=False, dtype=np.float32), n, atol=1e-6)
    np.testing.assert_allclose(decode_vectors(rg, normalise=False), n, atol=1e-6)


def test_heatmap_ramp_ends():
    c = heatmap_colours(np.array([[0.0, 1.0, 5.0]]), 1.0, keep=np.array([[True, True, False]]))
    assert c[0, 0].max() < 0.02 and c[0, 1].min() > 0.6
    np.testing.assert_array_equal(c[0, 2], [0.5, 0.5, 0.5])


# -- normal maps against analytic rotations -----------------------------------------------------------------
@pytest.mark.parametrize("depth,ext,tol", [("16", "png", 0.01), ("float", "exr", 1e-4), ("half", "exr", 0.1)])
def test_rotated_map_reads_its_rotation(tmp_path, invoke, depth, ext, tol):
    n = bumpy_normals()
    a = save_normals(tmp_path / f"a.{ext}", n, depth)
    b = save_normals(tmp_path / f"b.{ext}", rotate_x(n, 3.0), depth)
    _, out = run_json(invoke, a, b)
    s = out["stats"]
    assert out["choices"]["kind"] == "normal"
    truth = rotation_angle_x(n, 3.0)
    expected = {"mean_deg": truth.mean(), "p95_deg": np.percentile(truth, 95), "max_deg": truth.max()}
    for key, value in expected.items():
        assert s[key] == pytest.approx(value, abs=tol), (key, s)
    assert s["texels"] == 64 * 48


def test_8bit_quantisation_error_is_what_the_conventions_say(tmp_path, invoke):
    # CONVENTIONS.md section 2: rounding to 8 bits costs about 0.17 deg on average
    n = bumpy_normals(128, 128)
    a = save_normals(tmp_path / "a.exr", n, "float")
    b = save_normals(tmp_path / "b.png", n, "8")
    _, out = run_json(invoke, a, b)
    assert 0.08 < out["stats"]["mean_deg"] < 0.25
    assert out["stats"]["max_deg"] < 0.5


def test_identical_maps_are_zero_and_pass(tmp_path, invoke):
    a = save_normals(tmp_path / "a.png", bumpy_normals())
    result = invoke("compare", a, a, "--max-deg", "0")
    assert result.exit_code == 0, result.stderr
    assert "mean 0°" in result.stdout and "PASS" in result.stdout


def test_y_down_per_side(tmp_path, invoke):
    n = bumpy_normals()
    flipped = n.copy()
    flipped[..., 1] *= -1
    a = save_normals(tmp_path / "a.exr", n, "float")
    b = save_normals(tmp_path / "b.exr", flipped, "float")
    _, wrong = run_json(invoke, a, b)
    assert wrong["stats"]["max_deg"] > 20
    _, right = run_json(invoke, a, b, "--y-down-b")
    assert right["stats"]["max_deg"] < 1e-4
    _, both = run_json(invoke, a, b, "--y-down")  # both flipped: angles unchanged
    assert both["stats"]["max_deg"] == pytest.approx(wrong["stats"]["max_deg"], abs=1e-4)


def test_signed_exr_against_encoded_png(tmp_path, invoke):
    n = bumpy_normals()
    a = save_normals(tmp_path / "a.exr", n, "float", signed=True)
    b = save_normals(tmp_path / "b.png", n, "16")
    _, out = run_json(invoke, a, b, "--signed-a")
    assert out["stats"]["max_deg"] < 0.01


def test_signed_map_read_unsigned_is_explained(tmp_path, invoke):
    n = bumpy_normals()
    a = save_normals(tmp_path / "a.exr", n, "float", signed=True)
    b = save_normals(tmp_path / "b.exr", n, "float")
    result = invoke("compare", a, b, "--kind", "normal")
    assert_one_line_error(result, 1, "a.exr", "negative values", "--signed")


def test_signed_on_integer_file_is_explained(tmp_path, invoke):
    a = save_normals(tmp_path / "a.png", bumpy_normals())
    result = invoke("compare", a, a, "--kind", "normal", "--signed")
    assert_one_line_error(result, 1, "a.png", "8-bit", "--signed")


def test_rg_against_rgb(tmp_path, invoke):
    n = bumpy_normals()
    a = save_normals(tmp_path / "a.png", n, "16")
    write_image(tmp_path / "b.png", encode_vectors(n)[..., :2], depth="16")
    _, out = run_json(invoke, a, tmp_path / "b.png", "--kind", "normal")
    assert out["stats"]["channels_b"] == "rg"
    assert out["stats"]["max_deg"] < 0.02


def test_mask_and_coverage_restrict(tmp_path, invoke):
    n = bumpy_normals()
    bad = n.copy()
    bad[:, :10] = [1.0, 0.0, 0.0]  # 90 degrees off in the first ten columns
    a = save_normals(tmp_path / "a.png", n)
    b = save_normals(tmp_path / "b.png", bad)
    keep = np.ones(n.shape[:2], dtype=np.float32)
    keep[:, :10] = 0
    write_image(tmp_path / "mask.png", keep)
    cov = keep.copy()
    cov[:, 10] = 0.6  # a partly covered edge texel: not counted by --coverage, counted by --mask
    write_image(tmp_path / "cov.png", cov)
    _, full = run_json(invoke, a, b, "--kind", "normal")
    assert full["stats"]["max_deg"] > 80
    _, masked = run_json(invoke, a, b, "--mask", tmp_path / "mask.png")
    assert masked["stats"]["max_deg"] == 0 and masked["stats"]["texels"] == 64 * 38
    _, covered = run_json(invoke, a, b, "--coverage", tmp_path / "cov.png")
    assert covered["stats"]["texels"] == 64 * 37
    assert str(tmp_path / "mask.png") in masked["inputs"]


def test_empty_mask_refused(tmp_path, invoke):
    a = save_normals(tmp_path / "a.png", bumpy_normals())
    write_image(tmp_path / "mask.png", np.zeros((64, 48), np.float32))
    assert_one_line_error(invoke("compare", a, a, "--mask", tmp_path / "mask.png"), 1, "keeps no texels")


def test_thresholds_fail_with_one_line_verdict(tmp_path, invoke):
    n = bumpy_normals()
    a = save_normals(tmp_path / "a.exr", n, "float")
    b = save_normals(tmp_path / "b.exr", rotate_x(n, 2.0), "float")
    truth = rotation_angle_x(n, 2.0)
    assert 1.5 < truth.mean() and np.percentile(truth, 95) > 1.9 and truth.max() < 2.5
    result = invoke("compare", a, b, "--max-mean-deg", "1.5", "--max-deg", "10")
    assert result.exit_code == 1
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1 and "FAIL" in err and "--max-mean-deg 1.5" in err and "--max-deg" not in err
    assert invoke("compare", a, b, "--max-mean-deg", "2.5", "--max-p95-deg", "2.5").exit_code == 0
    assert invoke("compare", a, b, "--max-p95-deg", "1.9").exit_code == 1


def test_threshold_of_the_other_kind_is_usage_error(tmp_path, invoke):
    a = save_normals(tmp_path / "a.png", bumpy_normals())
    assert_one_line_error(invoke("compare", a, a, "--kind", "normal", "--max-rmse", "0.1"), 2, "--max-rmse")


def test_heatmap_shows_where(tmp_path, invoke):
    n = bumpy_normals()
    bad = n.copy()
    bad[5:9, 20:30] = rotate_x(n[5:9, 20:30], 10.0)
    scale = rotation_angle_x(n[5:9, 20:30], 10.0).max()
    a = save_normals(tmp_path / "a.exr", n, "float")
    b = save_normals(tmp_path / "b.exr", bad, "float")
    _, out = run_json(invoke, a, b, "--heatmap", tmp_path / "heat.png")
    heat = read_image(tmp_path / "heat.png").pixels
    assert heat.shape == (64, 48, 3)
    hot = heat.sum(axis=2) > 1.5
    assert hot[5:9, 20:30].all() and hot.sum() == 40
    assert out["stats"]["heatmap_scale"]["max"] == pytest.approx(scale, abs=1e-3)
    assert out["outputs"][0]["path"] == str(tmp_path / "heat.png")


def test_heatmap_onto_an_input_refused(tmp_path, invoke):
    a = save_normals(tmp_path / "a.png", bumpy_normals())
    b = save_normals(tmp_path / "b.png", bumpy_normals())
    before = a.read_bytes()
    assert_one_line_error(invoke("compare", a, b, "--heatmap", a), 2, "overwrite")
    assert a.read_bytes() == before


# -- images ---------------------------------------------------------------------------------------------
def test_image_figures_closed_form(tmp_path, invoke):
    rng = np.random.default_rng(3)
    base = rng.integers(10, 240, size=(32, 40, 3)) / 255.0
    other = base.copy()
    other[0, 0, 0] += 5 / 255.0  # one sample 5 levels off
    write_image(tmp_path / "a.png", base)
    write_image(tmp_path / "b.png", other)
    _, out = run_json(invoke, tmp_path / "a.png", tmp_path / "b.png", "--kind", "image")
    s = out["stats"]
    d = 5 / 255.0
    rmse = math.sqrt(d * d / base.size)
    assert s["max_abs"] == pytest.approx(d, rel=1e-5)
    assert s["rmse"] == pytest.approx(rmse, rel=1e-5)
    assert s["psnr_db"] == pytest.approx(20 * math.log10(1 / rmse), rel=1e-5)
    assert s["rel_error"] == pytest.approx(d / math.sqrt(np.sum(base**2)), rel=1e-4)


def test_hdr_peak_and_identical(tmp_path, invoke):
    px = np.full((8, 8, 3), 2.0, np.float32)
    px[0, 0] = 16.0
    write_image(tmp_path / "a.exr", px, depth="float")
    q = px.copy()
    q[1, 1, 1] += 0.5
    write_image(tmp_path / "b.exr", q, depth="float")
    _, out = run_json(invoke, tmp_path / "a.exr", tmp_path / "b.exr")
    assert out["choices"]["kind"] == "image"  # 2.0 everywhere is no unit vector
    assert out["stats"]["peak"] == 16.0
    _, same = run_json(invoke, tmp_path / "a.exr", tmp_path / "a.exr", "--min-psnr", "100")
    assert same["stats"]["psnr_db"] is None and same["stats"]["verdict"] == "pass"


def test_image_thresholds(tmp_path, invoke):
    write_image(tmp_path / "a.png", np.full((8, 8, 3), 0.5, np.float32))
    write_image(tmp_path / "b.png", np.full((8, 8, 3), 0.6, np.float32))
    result = invoke("compare", tmp_path / "a.png", tmp_path / "b.png", "--max-abs", "0.05", "--min-psnr", "30")
    assert result.exit_code == 1 and "--max-abs 0.05" in result.stderr and "--min-psnr 30" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_nonfinite_image_samples_caught(tmp_path, invoke):
    px = np.ones((4, 4, 3), np.float32)
    q = px.copy()
    q[2, 2, 0] = np.nan
    write_image(tmp_path / "a.exr", px, depth="float")
    write_image(tmp_path / "b.exr", q, depth="float")
    result, out = run_json(invoke, tmp_path / "a.exr", tmp_path / "b.exr", "--kind", "image", "--max-abs", "1")
    assert result.exit_code == 1 and out["stats"]["nonfinite_samples"] == 1
    assert "NaN" not in result.stdout and "nan" not in result.stdout.lower().replace("nonfinite", "")


@pytest.mark.parametrize("shape_b,fragment", [((32, 48, 3), "sizes differ"), ((64, 48, 4), "channels differ")])
def test_mismatches_explained(tmp_path, invoke, shape_b, fragment):
    write_image(tmp_path / "a.png", np.full((64, 48, 3), 0.3, np.float32))
    write_image(tmp_path / "b.png", np.full(shape_b, 0.3, np.float32))
    assert_one_line_error(invoke("compare", tmp_path / "a.png", tmp_path / "b.png", "--kind", "image"), 1, fragment)


def test_one_channel_is_no_normal_map(tmp_path, invoke):
    write_image(tmp_path / "a.png", np.full((8, 8), 0.3, np.float32))
    result = invoke("compare", tmp_path / "a.png", tmp_path / "a.png", "--kind", "normal")
    assert_one_line_error(result, 1, "1 channel")


def test_auto_guess_is_said(tmp_path, invoke):
    a = save_normals(tmp_path / "a.png", bumpy_normals())
    _, out = run_json(invoke, a, a)
    assert out["choices"]["kind_guess"].startswith("normal")
    write_image(tmp_path / "photo.png", np.random.default_rng(0).random((64, 48, 3)))
    _, out = run_json(invoke, tmp_path / "photo.png", tmp_path / "photo.png")
    assert out["choices"]["kind_guess"].startswith("image")


# -- cube maps --------------------------------------------------------------------------------------------
FACES = ("posx", "negx", "posy", "negy", "posz", "negz")


def make_cube(folder, size=8, bump=None, names=None):
    folder.mkdir()
    for i, face in enumerate(FACES):
        px = np.full((size, size, 3), 0.1 + 0.1 * i, np.float32)
        if bump == face:
            px[0, 0, 0] += 0.2
        write_image(folder / f"{(names or {}).get(face, face)}.png", px)
    return folder


def test_cube_face_by_face(tmp_path, invoke):
    a = make_cube(tmp_path / "a")
    b = make_cube(tmp_path / "b", bump="posy")
    result, out = run_json(invoke, a, b, "--max-abs", "0.1")
    assert result.exit_code == 1
    assert out["choices"]["kind"] == "cube"
    faces = out["stats"]["faces"]
    assert list(faces) == list(FACES)
    assert faces["posy"]["max_abs"] == pytest.approx(0.2, abs=1 / 255)
    assert all(faces[f]["max_abs"] == 0 for f in FACES if f != "posy")
    assert out["stats"]["texels"] == 6 * 64


def test_cube_manifest_and_heatmap_strip(tmp_path, invoke):
    names = {f: f"sky_{i}" for i, f in enumerate(FACES)}
    a = make_cube(tmp_path / "a", names=names)
    targets = ["GL_TEXTURE_CUBE_MAP_POSITIVE_X", "GL_TEXTURE_CUBE_MAP_NEGATIVE_X", "GL_TEXTURE_CUBE_MAP_POSITIVE_Y",
               "GL_TEXTURE_CUBE_MAP_NEGATIVE_Y", "GL_TEXTURE_CUBE_MAP_POSITIVE_Z", "GL_TEXTURE_CUBE_MAP_NEGATIVE_Z"]
    manifest = {"faces": [{"target": t, "file": f"sky_{i}.png"} for i, t in enumerate(targets)]}
    (a / "cubemap.json").write_text(json.dumps(manifest))
    assert [p.name for p in cube_face_paths(a)[0]] == [f"sky_{i}.png" for i in range(6)]
    b = make_cube(tmp_path / "b", bump="negz")
    _, out = run_json(invoke, a, b, "--heatmap", tmp_path / "h.png")
    heat = read_image(tmp_path / "h.png").pixels
    assert heat.shape == (8, 48, 3)  # +X -X +Y -Y +Z -Z side by side
    assert heat[0, 40].sum() > 1.5 and heat[:, :40].max() < 0.05


def test_cube_missing_face(tmp_path, invoke):
    a = make_cube(tmp_path / "a")
    b = make_cube(tmp_path / "b")
    (b / "negy.png").unlink()
    assert_one_line_error(invoke("compare", a, b), 1, "negy")


def test_cube_needs_two_folders(tmp_path, invoke):
    a = make_cube(tmp_path / "a")
    assert_one_line_error(invoke("compare", a, a / "posx.png", "--kind", "cube"), 1, "not a folder")


def test_cube_refuses_normal_options_on_faces_guessed_images(tmp_path, invoke):
    """--signed / --y-down would be ignored on image faces: refused (as for two files), never dropped."""
    a = make_cube(tmp_path / "a")
    b = make_cube(tmp_path / "b")
    assert_one_line_error(invoke("compare", a, b, "--signed"), 2, "--signed", "guessed to be images", "--kind")
    assert_one_line_error(invoke("compare", a, b, "--y-down"), 2, "--y-down", "guessed to be images")


def make_normal_cube(folder, tilt_face=None, tilt_deg=10.0, size=8):
    folder.mkdir()
    for face in FACES:
        angle = np.radians(tilt_deg if face == tilt_face else 0.0)
        n = np.broadcast_to([np.sin(angle), 0.0, np.cos(angle)], (size, size, 3)).astype(np.float32)
        write_image(folder / f"{face}.png", 0.5 * n + 0.5, depth="16")
    return folder


def test_cube_of_normal_maps_compared_as_normals(tmp_path, invoke):
    """Faces that decode to unit vectors are compared as normal maps; `--kind normal` says so for folders too,
    and then applies the normal-map options (here --y-down, which a tilt about y does not change)."""
    a = make_normal_cube(tmp_path / "a")
    b = make_normal_cube(tmp_path / "b", tilt_face="negz")
    _, guessed = run_json(invoke, a, b)
    assert guessed["choices"]["kind"] == "cube" and guessed["choices"]["face_kind"] == "normal"
    assert guessed["stats"]["faces"]["negz"]["max_deg"] == pytest.approx(10.0, abs=0.05)
    assert guessed["stats"]["faces"]["posx"]["max_deg"] == pytest.approx(0.0, abs=0.01)
    _, told = run_json(invoke, a, b, "--kind", "normal", "--y-down")
    assert told["choices"]["face_kind"] == "normal"
    assert told["stats"]["faces"]["negz"]["max_deg"] == pytest.approx(10.0, abs=0.05)


def test_compares_what_bakekit_cubemap_writes(tmp_path, invoke):
    y, x = np.mgrid[0:32, 0:64] / 64.0
    write_image(tmp_path / "pano.png", np.stack([x, 2 * y, 0.5 + 0 * x], -1).astype(np.float32))
    for name, yaw in (("c1", "0"), ("c2", "90")):
        r = invoke("cubemap", tmp_path / "pano.png", "--from", "latlong", "-o", tmp_path / name, "--size", "8",
                   "--yaw", yaw)
        assert r.exit_code == 0, r.stderr
    assert (tmp_path / "c1" / "cubemap.json").exists()
    _, same = run_json(invoke, tmp_path / "c1", tmp_path / "c1")
    assert same["stats"]["max_abs"] == 0 and list(same["stats"]["faces"]) == list(FACES)
    _, turned = run_json(invoke, tmp_path / "c1", tmp_path / "c2")
    assert turned["stats"]["max_abs"] > 0.1


def test_depfile_names_heatmap_and_inputs(tmp_path, invoke):
    a = save_normals(tmp_path / "a.png", bumpy_normals())
    b = save_normals(tmp_path / "b b.png", bumpy_normals())
    assert_one_line_error(invoke("compare", a, b, "--depfile", tmp_path / "d.d"), 2, "--depfile", "--heatmap")
    r = invoke("compare", a, b, "--heatmap", tmp_path / "h.png", "--depfile", tmp_path / "d.d")
    assert r.exit_code == 0, r.stderr
    rule = (tmp_path / "d.d").read_text()
    assert rule.startswith(str(tmp_path / "h.png") + ":") and "b\\ b.png" in rule


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(["8", "16", "half", "float"]), st.sampled_from(["8", "16", "half", "float"]),
       st.sampled_from([3, 2]), st.booleans(), st.booleans(), st.integers(0, 2**31 - 1))
def test_fused_kernel_matches_reference(depth_a, depth_b, channels, y_down_b, signed_b, seed):
    """normal_angle_map's fused per-block kernel equals decode_vectors + angular_error_deg, for every
    encoding pair, rg maps, y-down and signed float maps (zero vectors and NaN included)."""
    from pathlib import Path

    from bakekit.compare import Raster, normal_angle_map

    rng = np.random.default_rng(seed)
    h, w = 9, 7
    n = rng.normal(size=(h, w, 3))
    n[..., 2] = np.abs(n[..., 2]) + 0.1
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    signed_b = signed_b and depth_b in ("half", "float")

    def raster(v, depth, signed):
        p = v if signed else 0.5 * v + 0.5
        if depth in ("8", "16"):
            m = 255 if depth == "8" else 65535
            q = np.clip(np.floor(p * m + 0.5), 0, m).astype(np.uint8 if depth == "8" else np.uint16)
            return Raster(q, depth, ("R", "G", "B")[:v.shape[-1]], Path(f"{depth}.png")), q / m
        stored = p.astype(np.float16 if depth == "half" else np.float32)
        if depth == "float" and signed:
            stored[0, 0] = 0.0  # a zero vector and a NaN, which only float maps can hold
            stored[1, 1, 0] = np.nan
        return Raster(stored, depth, ("R", "G", "B")[:v.shape[-1]], Path(f"{depth}.exr")), stored.astype(np.float64)

    m = n.copy()
    m[..., 0] += 0.05 * rng.normal(size=(h, w))
    m /= np.linalg.norm(m, axis=-1, keepdims=True)
    if y_down_b:
        m[..., 1] *= -1
    ra, pa = raster(n[..., :channels], depth_a, False)
    rb, pb = raster(m[..., :channels], depth_b, signed_b)
    got, _ = normal_angle_map(ra, rb, signed=(False, signed_b), y_down=(False, y_down_b))
    va = decode_vectors(pa, normalise=False, dtype=np.float32)
    vb = decode_vectors(pb, signed=signed_b, y_down=y_down_b, normalise=False, dtype=np.float32)
    want = angular_error_deg(va, vb, dtype=np.float32, checked=True)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, want, atol=2e-3)


def test_nan_differences_fail_every_image_threshold_and_shared_nonfinite_is_equal(tmp_path, invoke):
    from bakekit.io.images import write_image

    a = np.random.default_rng(0).random((8, 8, 3)).astype(np.float32)
    c = a.copy()
    c[2, 3, 1] = np.nan
    b = a.copy()
    b[1, 1, 0] = np.inf
    for name, px in (("a.exr", a), ("c.exr", c), ("b.exr", b)):
        write_image(tmp_path / name, px, depth="float")
    for threshold in (["--max-rmse", "0.001"], ["--min-psnr", "40"], ["--max-rel", "0.001"], ["--max-abs", "1"]):
        r = invoke("compare", tmp_path / "a.exr", tmp_path / "c.exr", "--kind", "image", *threshold)
        assert r.exit_code == 1 and "FAIL" in r.stderr, (threshold, r.stderr)
    same = invoke("compare", tmp_path / "b.exr", tmp_path / "b.exr", "--kind", "image", "--max-abs", "0")
    assert same.exit_code == 0, same.stderr  # the same infinity in both files is no difference
