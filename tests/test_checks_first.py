"""Checks before the first write, bounded resources, recipe scale and messages that say what happened
(issue 16, items 3, 6, 7 and 9): each failure leaves the previous outputs byte for byte."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error

from bakekit.io.images import write_image


def make_height(path: Path, size=16):
    y, x = np.mgrid[0:size, 0:size] / size
    write_image(path, (0.5 + 0.3 * np.sin(6 * x) * np.cos(5 * y)).astype(np.float32), depth="16")


def previous(path: Path) -> Path:
    path.write_bytes(b"previous " + path.name.encode())
    return path


def assert_previous(*paths: Path):
    for p in paths:
        assert p.read_bytes() == b"previous " + p.name.encode(), f"{p.name} was replaced"
    folder = paths[0].parent
    assert not [n for n in os.listdir(folder) if n.startswith(".bk")], os.listdir(folder)


# ---------------------------------------------------------------------------------------------------
# Item 3: a check that fails after the bake leaves every output as it was
# ---------------------------------------------------------------------------------------------------
def test_depfile_onto_an_input_replaces_nothing(tmp_path, invoke):
    make_height(tmp_path / "h.png")
    data = (tmp_path / "h.png").read_bytes()
    out = previous(tmp_path / "n.png")
    assert_one_line_error(invoke("normal", tmp_path / "h.png", "-o", out, "--depfile", tmp_path / "h.png"), 2,
                          "--depfile")
    assert_previous(out)
    assert (tmp_path / "h.png").read_bytes() == data


def test_bump_mesh_of_one_quad_replaces_nothing(tmp_path, invoke):
    out, mesh = previous(tmp_path / "b.png"), previous(tmp_path / "b.ply")
    result = invoke("bump", "--surface", "sphere", "--bump", "0", "--size", "8", "-o", out, "--mesh", mesh,
                    "--tessellation", "1x1")
    assert result.exit_code in (1, 2), result.stderr
    assert_one_line_error(result, result.exit_code, "--tessellation")
    assert_previous(out, mesh)


def test_mesh_miss_mask_that_cannot_be_written_replaces_nothing(tmp_path, invoke):
    r = invoke("lightvec", "teapot", "--tessellation", "2", "--light", "1,2,3", "-o", tmp_path / "t.glb")
    assert r.exit_code == 0, r.stderr
    out, miss = previous(tmp_path / "m.png"), previous(tmp_path / "miss.hdr")
    result = invoke("mesh", tmp_path / "t.glb", tmp_path / "t.glb", "-o", out, "--size", "8", "--miss-mask", miss)
    assert result.exit_code in (1, 2), result.stderr
    assert_one_line_error(result, result.exit_code, "miss.hdr")
    assert_previous(out, miss)


# ---------------------------------------------------------------------------------------------------
# Item 3: run checks up front what it promises
# ---------------------------------------------------------------------------------------------------
def test_run_refuses_a_missing_output_folder_before_running_anything(tmp_path, invoke):
    make_height(tmp_path / "h.png")
    first = previous(tmp_path / "first.png")
    (tmp_path / "r.toml").write_text('[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "first.png"\n\n'
                                     '[[bake]]\nname = "rock"\ncommand = "normal"\ninput = "h.png"\n'
                                     'output = "out/rock.png"\n')
    assert_one_line_error(invoke("run", tmp_path / "r.toml", "--jobs", "1"), 2, 'entry 2 ("rock")', "out/rock.png",
                          "does not exist")
    assert_previous(first)


def test_run_accepts_an_output_inside_a_folder_another_entry_writes(tmp_path, invoke):
    y, x = np.mgrid[0:8, 0:16] / 16
    write_image(tmp_path / "sky.exr", np.stack([x, 2 * y, 0.5 + 0 * x], -1).astype(np.float32), depth="float")
    (tmp_path / "r.toml").write_text(
        '[[bake]]\ncommand = "cubemap"\ninput = "sky.exr"\nfrom = "latlong"\nsize = 4\noutput = "faces"\n\n'
        '[[bake]]\ncommand = "compare"\na = "faces"\nb = "faces"\nheatmap = "faces.png"\n')
    result = invoke("run", tmp_path / "r.toml", "--jobs", "1")
    assert result.exit_code == 0, result.stderr


@pytest.mark.parametrize("keys, fragment", [
    ('signed = true\noutput = "n.png"', "key 'signed'"),
    ('signed = true\noutput = "n.hdr"', "key 'signed'"),
    ('depth = "half"\noutput = "n.png"', "key 'depth'"),
])
def test_run_refuses_impossible_encodings_before_running_anything(tmp_path, invoke, keys, fragment):
    make_height(tmp_path / "h.png")
    first = previous(tmp_path / "first.png")
    (tmp_path / "r.toml").write_text('[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "first.png"\n\n'
                                     f'[[bake]]\ncommand = "normal"\ninput = "h.png"\n{keys}\n')
    assert_one_line_error(invoke("run", tmp_path / "r.toml", "--jobs", "1"), 2, "entry 2", fragment)
    assert_previous(first)


# ---------------------------------------------------------------------------------------------------
# Item 6: one cap for every built-in tessellation, before allocating
# ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args", [
    ["preview", "teapot", "--tessellation", "10000", "--light", "1,2,3", "--size", "8", "-o", "{d}/p.png"],
    ["lightvec", "teapot", "--tessellation", "3000", "--light", "1,2,3", "-o", "{d}/l.glb"],
    ["lightvec", "torus", "--tessellation", "3000x3000", "--light", "1,2,3", "-o", "{d}/l.glb"],
    ["preview", "sphere", "--tessellation", "2500x2000", "--light", "1,2,3", "--size", "8", "-o", "{d}/p.png"],
])
def test_huge_tessellations_are_refused_at_once(tmp_path, invoke, args):
    t0 = time.perf_counter()
    result = invoke(*[a.replace("{d}", str(tmp_path)) for a in args])
    assert time.perf_counter() - t0 < 10  # refused before anything is allocated, not after gigabytes
    assert_one_line_error(result, 2, "--tessellation", "4000000")
    assert list(tmp_path.iterdir()) == []


def test_the_cap_is_one_constant_for_surfaces_and_the_teapot():
    from bakekit.errors import OptionError
    from bakekit.limits import MAX_SURFACE_QUADS
    from bakekit.surfaces import make_surface
    from bakekit.teapot import teapot

    with pytest.raises(OptionError, match=str(MAX_SURFACE_QUADS)):
        make_surface("plane").tessellate(MAX_SURFACE_QUADS + 1, 1)
    with pytest.raises(OptionError, match=str(MAX_SURFACE_QUADS)):
        teapot(int((MAX_SURFACE_QUADS / 32) ** 0.5) + 1)
    assert len(teapot(2)["faces"]) == 64 * 4  # under the cap: as before


# ---------------------------------------------------------------------------------------------------
# Item 7: run is linear in its entries (counted in realpath calls, not timed)
# ---------------------------------------------------------------------------------------------------
def test_run_summary_is_linear_in_entries(tmp_path, invoke, monkeypatch):
    make_height(tmp_path / "h.png", 4)
    calls = {}

    def counting(real):
        def realpath(*args, **kwargs):
            calls["n"] = calls.get("n", 0) + 1
            return real(*args, **kwargs)
        return realpath

    counts = []
    for n in (10, 40):
        (tmp_path / f"r{n}.toml").write_text("".join(
            f'[[bake]]\ncommand = "normal"\ninput = "h.png"\noutput = "n{n}-{i}.png"\n\n' for i in range(n)))
        calls["n"] = 0
        with monkeypatch.context() as m:
            m.setattr(os.path, "realpath", counting(os.path.realpath))
            result = invoke("run", tmp_path / f"r{n}.toml", "--jobs", "1", "-q")
        assert result.exit_code == 0, result.stderr
        counts.append(calls["n"])
    # four times the entries: about four times the calls (a quadratic summary made sixteen times as many)
    assert counts[1] <= 5 * counts[0], counts


# ---------------------------------------------------------------------------------------------------
# Item 9: messages that say what happened
# ---------------------------------------------------------------------------------------------------
def test_a_symlink_loop_says_so(tmp_path, invoke):
    os.symlink(tmp_path / "b", tmp_path / "a")
    os.symlink(tmp_path / "a", tmp_path / "b")
    assert_one_line_error(invoke("normal", tmp_path / "a", "-o", tmp_path / "n.png"), 1, "loop of symbolic links")


def test_a_dangling_symlink_says_so(tmp_path, invoke):
    os.symlink(tmp_path / "gone.png", tmp_path / "a.png")
    assert_one_line_error(invoke("normal", tmp_path / "a.png", "-o", tmp_path / "n.png"), 1, "symbolic link",
                          "gone.png")


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_fifo_or_a_device_is_not_an_empty_file(tmp_path, invoke, kind):
    if kind == "fifo":
        src = tmp_path / "pipe.png"
        os.mkfifo(src)
    else:
        src = Path("/dev/zero")
    result = invoke("normal", src, "-o", tmp_path / "n.png")
    assert_one_line_error(result, 1, "FIFO" if kind == "fifo" else "character device")
    assert "empty" not in result.stderr


def test_scene_folder_and_long_lines(tmp_path, invoke):
    assert_one_line_error(invoke("cubemap", "--scene", tmp_path, "-o", tmp_path / "f"), 1, "is a directory")
    (tmp_path / "long.scene").write_text("x" * 200_000 + "\n")
    result = invoke("cubemap", "--scene", tmp_path / "long.scene", "-o", tmp_path / "f")
    assert_one_line_error(result, result.exit_code, "long.scene:1")
    assert len(result.stderr) < 1000


def test_a_negative_value_reads_as_a_bound(tmp_path, invoke):
    make_height(tmp_path / "h.png")
    result = invoke("normal", tmp_path / "h.png", "-o", tmp_path / "n.png", "--method", "auto", "--tolerance", "-1")
    assert_one_line_error(result, 2, "--tolerance", "-1 must be at least 0")
    assert "None" not in result.stderr


# ---------------------------------------------------------------------------------------------------
# Item 4: no silent wrong results
# ---------------------------------------------------------------------------------------------------
def test_signed_into_radiance_hdr_is_refused(tmp_path, invoke):
    make_height(tmp_path / "h.png")
    assert_one_line_error(invoke("normal", tmp_path / "h.png", "-o", tmp_path / "n.hdr", "--signed"), 2,
                          "--signed", "HDR")
    assert_one_line_error(invoke("bump", "--surface", "plane", "--bump", "0", "--size", "8", "-o",
                                 tmp_path / "b.hdr", "--signed"), 2, "--signed", "HDR")
    assert list(tmp_path.iterdir()) == [tmp_path / "h.png"]


def test_huge_finite_heights_give_unit_normals(tmp_path, invoke):
    from bakekit.io.images import read_image

    x = np.linspace(0.0, 1.0, 16, dtype=np.float32)[None, :].repeat(16, 0)
    write_image(tmp_path / "h.exr", (x * 1e25).astype(np.float32), depth="float")
    r = invoke("normal", tmp_path / "h.exr", "-o", tmp_path / "n.exr", "--depth", "float", "--signed")
    assert r.exit_code == 0, r.stderr
    n = read_image(tmp_path / "n.exr").pixels.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-6)  # not all-zero vectors
    # a slope s = 1e25 / 15 per texel: n = (-s, 0, 1) / |.|, so x = -1 to float precision and z = 1/s
    np.testing.assert_allclose(n[4:12, 4:12, 0], -1.0, atol=1e-6)
    np.testing.assert_allclose(n[4:12, 4:12, 2], 15 / 1e25, rtol=1e-3)


def test_range_safe_normals_match_the_direct_formula_where_it_does_not_overflow():
    from bakekit.height import _range_safe_normals

    rng = np.random.default_rng(4)
    dx, dy = rng.normal(size=100) * 50, rng.normal(size=100) * 50
    x, y, z = _range_safe_normals(dx, dy, 2.0, -1.0)
    direct = np.stack([-2 * dx, -2 * dy, np.ones(100)], -1)
    direct /= np.linalg.norm(direct, axis=-1, keepdims=True)
    np.testing.assert_allclose(np.stack([x, y, z], -1), direct, atol=1e-12)
    x, y, z = _range_safe_normals(np.array([np.inf]), np.array([0.0]), 1.0, -1.0)
    assert (x[0], y[0], z[0]) == (-1.0, 0.0, 0.0)  # an infinite slope keeps its direction


def _normal_maps(tmp_path):
    y, x = np.mgrid[0:16, 0:16] / 16
    for name, k in (("a.png", 6), ("b.png", 7)):
        n = np.stack([0.3 * np.sin(k * x), 0.2 * np.cos(5 * y), np.ones_like(x)], -1)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        write_image(tmp_path / name, (0.5 * n + 0.5).astype(np.float32))
    rng = np.random.default_rng(1)
    write_image(tmp_path / "i.png", rng.random((16, 16, 3)).astype(np.float32))
    write_image(tmp_path / "j.png", rng.random((16, 16, 3)).astype(np.float32))


@pytest.mark.parametrize("args, option", [
    (["a.png", "b.png", "--signed"], "--signed"),
    (["a.png", "b.png", "--max-rmse", "0.1"], "--max-rmse"),
    (["i.png", "j.png", "--y-down-a"], "--y-down"),
    (["i.png", "j.png", "--layout", "rg"], "--layout"),
    (["i.png", "j.png", "--heatmap", "d.exr"], "--heatmap"),
])
def test_compare_refuses_what_it_would_ignore(tmp_path, invoke, args, option):
    _normal_maps(tmp_path)
    result = invoke("compare", *[tmp_path / a if a.endswith(("png", "exr")) else a for a in args])
    assert_one_line_error(result, 2, option)
    assert "--depth" not in result.stderr


def test_compare_refuses_a_mask_on_cube_folders(tmp_path, invoke):
    y, x = np.mgrid[0:8, 0:16] / 16
    write_image(tmp_path / "sky.exr", np.stack([x, 2 * y, 0.5 + 0 * x], -1).astype(np.float32), depth="float")
    for f in ("fa", "fb"):
        assert invoke("cubemap", tmp_path / "sky.exr", "--from", "latlong", "--size", "4", "-o", tmp_path / f).exit_code == 0
    write_image(tmp_path / "mask.png", np.ones((8, 8), np.float32))
    assert_one_line_error(invoke("compare", tmp_path / "fa", tmp_path / "fb", "--mask", tmp_path / "mask.png"), 2,
                          "--mask")


# ---------------------------------------------------------------------------------------------------
# Item 9: more messages
# ---------------------------------------------------------------------------------------------------
def test_lightvec_png_output_does_not_talk_of_obj(tmp_path, invoke):
    result = invoke("lightvec", "teapot", "--light", "1,2,3", "-o", tmp_path / "x.png")
    assert_one_line_error(result, 2, "--texture")
    assert "OBJ" not in result.stderr


@pytest.mark.parametrize("damage", ["truncated", "bad-chunk", "bad-crc"])
def test_a_corrupt_png_is_one_line_even_quiet(tmp_path, damage):
    import subprocess
    import sys

    make_height(tmp_path / "h.png")
    data = bytearray((tmp_path / "h.png").read_bytes())
    if damage == "truncated":
        data = data[:len(data) // 2]
    elif damage == "bad-chunk":
        data[40] ^= 0xFF
    else:
        data[16:20] = b"\0\0\0\0"
    (tmp_path / "c.png").write_bytes(bytes(data))
    r = subprocess.run([sys.executable, "-m", "bakekit_cli", "normal", "c.png", "-o", "n.png", "-q"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("bakekit normal: error: c.png"), r.stderr
