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
    r = invoke("lightvec", "teapot", "--segments", "2", "--light", "1,2,3", "-o", tmp_path / "t.glb")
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
    ('depth = "half"\noutput = "n.png"', "--depth"),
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
    ["preview", "teapot", "--segments", "10000", "--light", "1,2,3", "--size", "8", "-o", "{d}/p.png"],
    ["lightvec", "teapot", "--segments", "3000", "--light", "1,2,3", "-o", "{d}/l.glb"],
    ["lightvec", "torus", "--segments", "3000x3000", "--light", "1,2,3", "-o", "{d}/l.glb"],
    ["preview", "sphere", "--segments", "2500x2000", "--light", "1,2,3", "--size", "8", "-o", "{d}/p.png"],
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
