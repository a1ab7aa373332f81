"""``bakekit normal --mips`` end to end: flat stays flat in every container, level 0 is the plain bake,
BC5 through an independent decoder, roughness per level, and the refusals (one line, exit 2, no file)."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from bakekit import mips
from bakekit.encode import angular_error_deg, decode_vectors
from bakekit.io.images import read_image, write_image
from conftest import assert_one_line_error
from test_textures import parse_ktx2


@pytest.fixture
def heights(tmp_path):
    yy, xx = np.mgrid[0:64, 0:48] / 64.0
    bumpy = (0.5 + 0.2 * np.sin(xx * 25) * np.cos(yy * 19)).astype(np.float32)
    write_image(tmp_path / "bumpy.png", bumpy, depth="16")
    write_image(tmp_path / "flat.png", np.full((40, 24), 0.5, np.float32), depth="16")
    return tmp_path


def ktx2_levels(path, channels):
    data = path.read_bytes()
    info = parse_ktx2(data)
    out = []
    for k, (offset, length, _) in enumerate(info["levels"]):
        w, h = max(1, info["w"] >> k), max(1, info["h"] >> k)
        out.append(np.frombuffer(data[offset:offset + length], np.uint8).reshape(h, w, channels))
    return info, out


def test_flat_map_is_exactly_flat_in_every_level_of_every_output(invoke, heights):
    d = heights
    r = invoke("normal", d / "flat.png", "-o", d / "f.ktx2", "--mips", "--texture-format", "rg8")
    assert r.exit_code == 0, r.stderr
    info, levels = ktx2_levels(d / "f.ktx2", 2)
    assert len(levels) == mips.mip_count(24, 40) == 6
    for level in levels:
        assert (level == [128, 128]).all()
    r = invoke("normal", d / "flat.png", "-o", d / "f.png", "--mips")
    assert r.exit_code == 0, r.stderr
    for k in range(6):
        img = read_image(d / ("f.png" if k == 0 else f"f.mip{k}.png"))
        assert img.pixels.shape[:2] == (max(1, 40 >> k), max(1, 24 >> k))
        assert (np.round(img.pixels * 255) == [128, 128, 255]).all()
    r = invoke("normal", d / "flat.png", "-o", d / "f.exr", "--mips")
    assert r.exit_code == 0, r.stderr
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(d / "f.exr"))
    try:
        for k in range(6):
            assert inp.seek_subimage(0, k)
            assert (inp.spec().width, inp.spec().height) == (max(1, 24 >> k), max(1, 40 >> k))
            assert (inp.read_image("float") == [0.5, 0.5, 1.0]).all()
        assert not inp.seek_subimage(0, 6)
    finally:
        inp.close()


def test_level_zero_is_the_plain_bake_and_levels_are_vector_means(invoke, heights):
    d = heights
    assert invoke("normal", d / "bumpy.png", "-o", d / "plain.png", "--strength", "3").exit_code == 0
    r = invoke("normal", d / "bumpy.png", "-o", d / "m.png", "--strength", "3", "--mips", "--depth", "16")
    assert r.exit_code == 0, r.stderr
    plain = read_image(d / "plain.png").pixels
    assert invoke("normal", d / "bumpy.png", "-o", d / "m8.png", "--strength", "3", "--mips").exit_code == 0
    assert (read_image(d / "m8.png").pixels == plain).all()
    n0 = decode_vectors(read_image(d / "m.png").pixels)
    for k in (1, 3):
        level = decode_vectors(read_image(d / f"m.mip{k}.png").pixels)
        f = 1 << k
        mean = n0.reshape(64 // f, f, 48 // f, f, 3).mean(axis=(1, 3))
        truth = mean / np.linalg.norm(mean, axis=-1, keepdims=True)
        # level 0 read back is 16-bit, so the truth carries its rounding too: well under 0.01 degrees
        assert angular_error_deg(level, truth).max() < 0.01


def test_bc5_ktx2_decodes_close_to_the_rg8_levels(invoke, heights):
    t2d = pytest.importorskip("texture2ddecoder")
    d = heights
    for fmt in ("rg8", "bc5"):
        r = invoke("normal", d / "bumpy.png", "-o", d / f"{fmt}.ktx2", "--strength", "3", "--mips",
                   "--texture-format", fmt)
        assert r.exit_code == 0, r.stderr
    _, rg8 = ktx2_levels(d / "rg8.ktx2", 2)
    data = (d / "bc5.ktx2").read_bytes()
    info = parse_ktx2(data)
    assert info["vk"] == 141 and len(info["levels"]) == len(rg8)
    for k, ref in enumerate(rg8):
        offset, length, _ = info["levels"][k]
        h, w = ref.shape[:2]
        bh, bw = -(-h // 4) * 4, -(-w // 4) * 4
        got = np.frombuffer(t2d.decode_bc5(data[offset:offset + length], bw, bh), np.uint8).reshape(bh, bw, 4)
        got = got[:h, :w, [2, 1]].astype(int)
        # BC5's bound: 7 steps between the block's endpoints, which span about the block's range; half a step
        # for an optimal encoder, a whole step allowed for the encoder's endpoint choice (etcpak's measured
        # 0.57 step over half), plus texture2ddecoder's truncation and rounding. Swapped channels or flipped
        # rows break it.
        padded = np.pad(ref.astype(int), ((0, bh - h), (0, bw - w), (0, 0)), mode="edge")
        blocks = padded.reshape(bh // 4, 4, bw // 4, 4, 2)
        spread = (blocks.max(axis=(1, 3)) - blocks.min(axis=(1, 3))).repeat(4, 0).repeat(4, 1)[:h, :w]
        assert (np.abs(got - ref) <= spread / 7 + 1.5).all(), k


def test_roughness_out_folds_the_spread_in(invoke, heights):
    d = heights
    r = invoke("normal", d / "bumpy.png", "-o", d / "n.png", "--strength", "6", "--mips", "--roughness-out",
               d / "r.exr", "--roughness", "0.3")
    assert r.exit_code == 0, r.stderr
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(d / "r.exr"))
    means = []
    try:
        k = 0
        while inp.seek_subimage(0, k):
            means.append(float(inp.read_image("float").mean()))
            k += 1
    finally:
        inp.close()
    assert len(means) == 7
    assert abs(means[0] - 0.3) < 1e-3  # level 0: no averaging, the base (half precision)
    assert all(b > a for a, b in zip(means[1:4], means[2:5]))  # more spread lost, rougher
    r = invoke("normal", d / "flat.png", "-o", d / "f.png", "--mips", "--roughness-out", d / "fr.png")
    assert r.exit_code == 0
    assert (np.round(read_image(d / "fr.mip3.png").pixels * 255) == 128).all()  # flat: the base at every level


def test_two_channels_default_to_rg8(invoke, heights):
    d = heights
    r = invoke("normal", d / "flat.png", "-o", d / "f.ktx2", "--layout", "rg")
    assert r.exit_code == 0, r.stderr
    info, levels = ktx2_levels(d / "f.ktx2", 2)
    assert info["vk"] == 16 and len(levels) == 1 and (levels[0] == [128, 128]).all()


def test_same_command_same_bytes(invoke, heights):
    d = heights
    for name in ("a", "b"):
        assert invoke("normal", d / "bumpy.png", "-o", d / f"{name}.ktx2", "--mips").exit_code == 0
        assert invoke("normal", d / "bumpy.png", "-o", d / f"{name}.exr", "--mips").exit_code == 0
    assert (d / "a.ktx2").read_bytes() == (d / "b.ktx2").read_bytes()
    assert (d / "a.exr").read_bytes() == (d / "b.exr").read_bytes()


@pytest.mark.parametrize("args, fragments", [
    (["-o", "{d}/x.png", "--texture-format", "bc5"], ["--texture-format", ".ktx2 and .dds"]),
    (["-o", "{d}/x.ktx2", "--texture-format", "bc6h"], ["--texture-format", "HDR colour", "bc5"]),
    (["-o", "{d}/x.png", "--roughness-out", "{d}/r.png"], ["--roughness-out", "needs --mips"]),
    (["-o", "{d}/x.png", "--mips", "--roughness-out", "{d}/r.ktx2"], ["--roughness-out", ".png, .tif or .exr"]),
    (["-o", "{d}/x.png", "--roughness", "0.2"], ["--roughness", "with --roughness-out"]),
    (["-o", "{d}/x.png", "--mips", "--roughness-out", "{d}/r.png", "--roughness", "2"], ["--roughness", "[0, 1]"]),
    (["-o", "{d}/x.ktx2", "--depth", "16"], ["--depth", ".ktx2/.dds"]),
    (["-o", "{d}/x.ktx2", "--texture-format", "b10g11r11", "--signed"], ["--signed", "rgba16f"]),
    (["-o", "{d}/x.ktx2", "--layout", "rg", "--texture-format", "rgba8"], ["--layout", "rg8 or bc5"]),
])
def test_refusals_are_one_line_exit_2_and_write_nothing(invoke, heights, args, fragments):
    d = heights
    before = set(d.iterdir())
    r = invoke("normal", d / "bumpy.png", *[a.format(d=d) for a in args])
    assert_one_line_error(r, 2, *fragments)
    assert set(d.iterdir()) == before


def test_roughness_image_is_checked_before_anything_is_written(invoke, heights):
    d = heights
    write_image(d / "small.png", np.full((8, 8), 0.5, np.float32))
    before = set(d.iterdir())
    r = invoke("normal", d / "bumpy.png", "-o", d / "n.png", "--mips", "--roughness-out", d / "r.png",
               "--roughness", d / "missing.png")
    assert_one_line_error(r, 1, "missing.png")
    r = invoke("normal", d / "bumpy.png", "-o", d / "n.png", "--mips", "--roughness-out", d / "r.png",
               "--roughness", d / "small.png")
    assert_one_line_error(r, 2, "--roughness", "8x8")
    assert set(d.iterdir()) == before
    write_image(d / "rough.png", np.full((64, 48), 0.25, np.float32), depth="16")
    r = invoke("normal", d / "bumpy.png", "-o", d / "n.png", "--mips", "--roughness-out", d / "r.png",
               "--roughness", d / "rough.png")
    assert r.exit_code == 0, r.stderr
    assert abs(read_image(d / "r.png").pixels.mean() - 0.25) < 1 / 255


def test_missing_encoder_names_the_extra(invoke, heights, monkeypatch):
    monkeypatch.setitem(sys.modules, "etcpak", None)  # importing the BC7 encoder now raises ImportError
    d = heights
    r = invoke("normal", d / "bumpy.png", "-o", d / "x.ktx2", "--texture-format", "bc7")
    assert_one_line_error(r, 2, "--texture-format", "pip install 'bakekit[textures]'")
    assert not (d / "x.ktx2").exists()


def test_colour_chain_of_a_cube_map_to_ktx2(tmp_path):
    """Library level: six faces of linear radiance, each face's levels the linear footprint means."""
    from bakekit.mipoutput import MipOptions, write_color_output

    rng = np.random.default_rng(3)
    faces = (rng.random((6, 16, 16, 3)) * 20).astype(np.float32)
    out = tmp_path / "sky.ktx2"
    write_color_output(out, faces, MipOptions(mips=True), hdr=True, cube=True)
    data = out.read_bytes()
    info = parse_ktx2(data)
    assert info["faces"] == 6 and len(info["levels"]) == 5 and info["vk"] == 97
    offset, length, _ = info["levels"][2]
    got = np.frombuffer(data[offset:offset + length], "<f2").reshape(6, 4, 4, 4)
    want = faces.reshape(6, 4, 4, 4, 4, 3).mean(axis=(2, 4))
    np.testing.assert_allclose(got[..., :3], want, rtol=2 ** -10)
    assert (got[..., 3] == 1).all()
    with pytest.raises(Exception, match="rgba16f, b10g11r11 or rgb9e5"):
        write_color_output(tmp_path / "x.ktx2", faces, MipOptions(mips=True, texture_format="bc7"), cube=True)


# ---------------------------------------------------------------------------------------------------
# the other commands that write a texture
# ---------------------------------------------------------------------------------------------------


def test_bump_mips_to_ktx2_and_png(invoke, tmp_path):
    d = tmp_path
    r = invoke("bump", "-o", d / "b.ktx2", "--bump", "0", "--size", "16x8", "--mips", "--texture-format", "rg8")
    assert r.exit_code == 0, r.stderr
    _, levels = ktx2_levels(d / "b.ktx2", 2)
    assert len(levels) == 5 and all((level == [128, 128]).all() for level in levels)  # d = 0: flat everywhere
    r = invoke("bump", "-o", d / "b.png", "--bump", "0.02*sin(20*u)", "--size", "32", "--mips")
    assert r.exit_code == 0, r.stderr
    assert invoke("bump", "-o", d / "plain.png", "--bump", "0.02*sin(20*u)", "--size", "32").exit_code == 0
    assert (read_image(d / "b.png").pixels == read_image(d / "plain.png").pixels).all()
    assert read_image(d / "b.mip5.png").pixels.shape == (1, 1, 3)


def test_mesh_mips_keep_the_background_and_average_the_island(invoke, tmp_path):
    from test_meshbake import grid_plane

    from bakekit.io.meshes import write_mesh

    d = tmp_path
    write_mesh(d / "low.obj", grid_plane(2))
    write_mesh(d / "high.ply", grid_plane(8, z=0.1, tilt=(0.3, 0)))
    r = invoke("mesh", d / "high.ply", d / "low.obj", "-o", d / "n.ktx2", "--size", "32", "--front", "0.5",
               "--rear", "0.5", "--mips", "--texture-format", "rgba8")
    assert r.exit_code == 0, r.stderr
    _, levels = ktx2_levels(d / "n.ktx2", 4)
    expected = np.array([-0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)
    for level in levels:  # the plane covers the whole uv square: one tilted normal at every level
        assert angular_error_deg(decode_vectors(level[..., :3] / 255.0), expected).max() < 0.5


def test_lightvec_texture_mips(invoke, tmp_path):
    d = tmp_path
    r = invoke("lightvec", "teapot", "--light", "4,6,5", "-o", d / "t.glb", "--texture", d / "t.png", "--size", "32",
               "--mips")
    assert r.exit_code == 0, r.stderr
    assert invoke("lightvec", "teapot", "--light", "4,6,5", "-o", d / "p.glb", "--texture", d / "p.png",
                  "--size", "32").exit_code == 0
    assert (read_image(d / "t.png").pixels == read_image(d / "p.png").pixels).all()
    level = decode_vectors(read_image(d / "t.mip2.png").pixels)
    assert np.allclose(np.linalg.norm(level, axis=-1), 1.0, atol=1e-6)  # directions, renormalised
    r = invoke("lightvec", "teapot", "--light", "4,6,5", "-o", d / "x.glb", "--mips")
    assert_one_line_error(r, 2, "--mips", "--texture")
    r = invoke("lightvec", "teapot", "--light", "4,6,5", "-o", d / "x.glb", "--texture", d / "x.png", "--mips",
               "--roughness-out", d / "r.png")
    assert_one_line_error(r, 2, "--roughness-out", "normal maps")


def test_cubemap_to_ktx2_holds_the_plain_faces_and_their_means(invoke, tmp_path):
    from pathlib import Path

    from bakekit.io.envmaps import read_cube_folder

    sky = Path(__file__).resolve().parents[1] / "samples" / "sky-latlong.exr"
    d = tmp_path
    r = invoke("cubemap", sky, "-o", d / "sky.ktx2", "--size", "16", "--mips")
    assert r.exit_code == 0, r.stderr
    r = invoke("cubemap", sky, "-o", d / "faces", "--size", "16", "--format", "exr", "--depth", "float")
    assert r.exit_code == 0, r.stderr
    faces = read_cube_folder(d / "faces").pixels.astype(np.float64)
    data = (d / "sky.ktx2").read_bytes()
    info = parse_ktx2(data)
    assert info["faces"] == 6 and info["vk"] == 97 and info["kv"]["KTXorientation"] == b"rd\0"
    assert len(info["levels"]) == 5
    c = faces.shape[-1]
    for k in (0, 2):
        offset, length, _ = info["levels"][k]
        n = 16 >> k
        got = np.frombuffer(data[offset:offset + length], "<f2").reshape(6, n, n, 4)[..., :c].astype(np.float64)
        f = 1 << k
        want = faces.reshape(6, n, f, n, f, c).mean(axis=(2, 4))
        np.testing.assert_allclose(got, want, rtol=2 ** -10, atol=1e-7)
    r = invoke("cubemap", sky, "-o", d / "x", "--size", "16", "--mips")
    assert_one_line_error(r, 2, "--mips", ".ktx2 or .dds")


def test_flat_power_of_two_map_stays_flat_in_rg8_and_bc5(invoke, tmp_path):
    """The streamed chain (power-of-two sides) and bakekit's BC5 encoder: a flat height map gives (128, 128)
    at every level, read back by the RGTC definition and by texture2ddecoder."""
    from test_textures import bc4_palettes

    write_image(tmp_path / "flat.png", np.full((64, 128), 0.5, np.float32), depth="16")
    for fmt in ("rg8", "bc5"):
        r = invoke("normal", tmp_path / "flat.png", "-o", tmp_path / f"f_{fmt}.ktx2", "--mips", "--texture-format",
                   fmt)
        assert r.exit_code == 0, r.stderr
    _, levels = ktx2_levels(tmp_path / "f_rg8.ktx2", 2)
    assert len(levels) == 8 and all((level == [128, 128]).all() for level in levels)
    data = (tmp_path / "f_bc5.ktx2").read_bytes()
    info = parse_ktx2(data)
    for k, (offset, length, _) in enumerate(info["levels"]):
        palette, idx = bc4_palettes(data[offset:offset + length])
        assert (np.take_along_axis(palette, idx, 1) == 128).all(), k
    t2d = pytest.importorskip("texture2ddecoder")
    offset, length, _ = info["levels"][0]
    got = np.frombuffer(t2d.decode_bc5(data[offset:offset + length], 128, 64), np.uint8).reshape(64, 128, 4)
    assert (got[..., [2, 1]] == 128).all()


def test_cubemap_to_bc6h_ktx2_decodes_to_the_faces(invoke, tmp_path):
    """``cubemap --mips --texture-format bc6h``: level 0 of each face, decoded by the test's BPTC decoder, is
    the plain bake's face within BC6H's error (measured 0.74 % mean relative on these 32² faces of the
    sample sky; the bound is 2 %, while a face flipped, transposed or out of order is off by more than
    10 %); the file is what the encoder makes of the faces; the format's clamp of negative radiance is
    tested in test_textures."""
    from pathlib import Path

    from bakekit.blockcompress import bc6h_encode
    from bakekit.io.envmaps import read_cube_folder
    from test_textures import bc6h_decode_mode11, bc6h_image

    sky = Path(__file__).resolve().parents[1] / "samples" / "sky-latlong.exr"
    r = invoke("cubemap", sky, "-o", tmp_path / "sky.ktx2", "--size", "32", "--mips", "--texture-format", "bc6h")
    assert r.exit_code == 0, r.stderr
    r = invoke("cubemap", sky, "-o", tmp_path / "faces", "--size", "32", "--format", "exr", "--depth", "float")
    assert r.exit_code == 0, r.stderr
    faces = read_cube_folder(tmp_path / "faces").pixels[..., :3].astype(np.float32)
    data = (tmp_path / "sky.ktx2").read_bytes()
    info = parse_ktx2(data)
    assert (info["vk"], info["faces"], len(info["levels"]), info["kv"]["KTXorientation"]) == (143, 6, 6, b"rd\0")
    offset, length, _ = info["levels"][0]
    per_face = length // 6
    source = faces.astype(np.float16).astype(np.float64)
    errors = []
    for f in range(6):
        raw = data[offset + f * per_face: offset + (f + 1) * per_face]
        assert raw == bytes(bc6h_encode(faces[f]))
        got = bc6h_image(bc6h_decode_mode11(raw), 32, 32).astype(np.float64)
        errors.append(np.abs(got - source[f]) / np.maximum(source[f], 1e-3))
        wrong = np.abs(got[::-1] - source[f]) / np.maximum(source[f], 1e-3)
        assert wrong.mean() > 0.1 or f in (2, 3)  # a flipped side face is far off (the poles are near uniform)
    assert np.mean(errors) < 0.02
