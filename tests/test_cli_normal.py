"""``bakekit normal`` end to end through the real command group: outputs reopened, errors one line."""
import json
import os

import numpy as np
import pytest

from bakekit_cli.bench.normal import sinusoid_field
from bakekit.encode import angular_error_deg, decode_vectors
from bakekit.io.images import read_image, write_image
from conftest import assert_one_line_error


@pytest.fixture
def height16(tmp_path):
    h, n_true = sinusoid_field(64, 1 / 16, slope_deg=30, kind="product")
    lo, hi = h.min(), h.max()
    path = tmp_path / "height map.png"  # a space in the name on purpose
    write_image(path, ((h - lo) / (hi - lo)).astype(np.float32), depth="16")
    return path, 1.0 * (hi - lo), n_true


def test_bakes_16_bit_height_to_8_bit_normal_map(invoke, height16, tmp_path):
    path, strength, n_true = height16
    out = tmp_path / "normal.png"
    result = invoke("normal", path, "-o", out, "--strength", strength, "--method", "central4", "--edges", "wrap")
    assert result.exit_code == 0, result.stderr
    assert result.stdout == "" and result.stderr == ""  # quiet by default
    img = read_image(out)
    assert img.depth == "8" and img.pixels.shape == (64, 64, 3)
    err = angular_error_deg(decode_vectors(img.pixels), n_true)
    assert err.mean() < 0.3  # central4 + 16-bit input + 8-bit output rounding (~0.17 deg)


@pytest.mark.parametrize("out_name,args,depth,channels", [
    ("n.png", ["--depth", "16"], "16", 3), ("n.exr", [], "half", 3), ("n.exr", ["--depth", "float"], "float", 3),
    ("n.exr", ["--signed"], "half", 3), ("n.png", ["--layout", "rg"], "8", 2), ("n.tif", [], "16", 3)])
def test_encodings(invoke, height16, tmp_path, out_name, args, depth, channels):
    path, strength, n_true = height16
    out = tmp_path / out_name
    result = invoke("normal", path, "-o", out, "--strength", strength, "--method", "spectral", *args)
    assert result.exit_code == 0, result.stderr
    img = read_image(out)
    assert img.depth == depth and img.pixels.shape[2] == channels
    n = decode_vectors(img.pixels, signed="--signed" in args)
    tolerance = {"8": 0.5, "16": 0.02, "half": 0.1, "float": 0.01}[depth]
    assert angular_error_deg(n, n_true).mean() < tolerance


def test_y_down_and_invert_flip_the_right_components(invoke, height16, tmp_path):
    path, strength, _ = height16
    outs = {}
    for name, extra in [("up", []), ("down", ["--y-down"]), ("inv", ["--invert"])]:
        outs[name] = tmp_path / f"{name}.exr"
        assert invoke("normal", path, "-o", outs[name], "--depth", "float", "--signed", *extra).exit_code == 0
    up, down, inv = (read_image(outs[k]).pixels for k in ("up", "down", "inv"))
    assert np.array_equal(down[..., 1], -up[..., 1]) and np.array_equal(down[..., 0], up[..., 0])
    assert np.allclose(inv[..., :2], -up[..., :2]) and np.allclose(inv[..., 2], up[..., 2])


def test_physical_units_equal_the_implied_strength(invoke, height16, tmp_path):
    path, _, _ = height16
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert invoke("normal", path, "-o", a, "--height-range", "0.5", "--map-size", "16").exit_code == 0
    assert invoke("normal", path, "-o", b, "--strength", "2").exit_code == 0  # 0.5 * 64 / 16
    assert a.read_bytes() == b.read_bytes()


def test_same_inputs_give_identical_bytes(invoke, height16, tmp_path):
    path, _, _ = height16
    for name in ("x.png", "x.exr"):
        out = tmp_path / name
        invoke("normal", path, "-o", out, "--strength", "3")
        first = out.read_bytes()
        invoke("normal", path, "-o", out, "--strength", "3")
        assert out.read_bytes() == first


def test_json_summary_and_depfile(invoke, height16, tmp_path):
    path, _, _ = height16
    out, dep = tmp_path / "n.png", tmp_path / "n.d"
    result = invoke("normal", path, "-o", out, "--json", "--depfile", dep, "--method", "spectral")
    assert result.exit_code == 0
    summary = json.loads(result.stdout)
    assert summary["command"] == "normal"
    assert summary["outputs"][0]["path"] == str(out) and summary["outputs"][0]["depth"] == "8"
    assert summary["choices"]["method"] == "spectral" and summary["choices"]["edges"] == "wrap"
    assert set(summary["timings"]) >= {"read", "compute", "write"}
    assert dep.read_text() == f"{str(out)}: {str(path).replace(' ', chr(92) + ' ')}\n"


def test_8_bit_input_warns_and_dequantize_silences(invoke, tmp_path):
    src = tmp_path / "h8.png"
    write_image(src, np.tile(np.linspace(0, 1, 32, dtype=np.float32), (32, 1)), depth="8")
    result = invoke("normal", src, "-o", tmp_path / "n.png")
    assert result.exit_code == 0 and "8-bit heights terrace" in result.stderr and "--dequantize" in result.stderr
    result = invoke("normal", src, "-o", tmp_path / "n.png", "--quiet")
    assert result.stderr == ""
    result = invoke("normal", src, "-o", tmp_path / "n.png", "--dequantize")
    assert result.exit_code == 0 and result.stderr == ""


def test_verbose_says_what_it_wrote(invoke, height16, tmp_path):
    path, _, _ = height16
    result = invoke("normal", path, "-o", tmp_path / "n.png", "-v")
    assert "wrote" in result.stderr and "64x64" in result.stderr and "method: central" in result.stderr


@pytest.mark.parametrize("args,code,fragments", [
    (["-o", "{tmp}/n.exr", "--depth", "8"], 2, ["--depth", "EXR cannot store depth 8"]),
    (["-o", "{tmp}/n.png", "--depth", "half"], 2, ["PNG cannot store depth half"]),
    (["-o", "{tmp}/n.png", "--signed"], 2, ["--signed", "half or float"]),
    (["-o", "{tmp}/n.png", "--method", "prewitt"], 2, ["--method", "prewitt"]),
    (["-o", "{tmp}/n.png", "--method", "spectral", "--edges", "clamp"], 2, ["--edges wrap"]),
    (["-o", "{tmp}/n.jpg"], 2, ["cannot write .jpg"]),
    (["-o", "{tmp}/n.exr", "--compression", "lzma"], 2, ["--compression", "lzma"]),
    (["-o", "{tmp}/n.png", "--strength", "nan"], 2, ["--strength", "not finite"]),
    (["-o", "{tmp}/n.png", "--height-range", "1"], 2, ["--height-range and --map-size go together"]),
    (["-o", "{tmp}/missing/n.png"], 1, ["does not exist"]),
])
def test_usage_and_bake_errors_are_one_line(invoke, height16, tmp_path, args, code, fragments):
    path, _, _ = height16
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    result = invoke("normal", path, *args)
    assert_one_line_error(result, code, *fragments)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["height map.png"]


def test_refuses_to_overwrite_its_input(invoke, height16, tmp_path):
    path, _, _ = height16
    before = path.read_bytes()
    assert_one_line_error(invoke("normal", path, "-o", path), 2, "would overwrite the input")
    assert path.read_bytes() == before


def test_unreadable_and_nan_inputs(invoke, tmp_path):
    (tmp_path / "zero.png").write_bytes(b"")
    assert_one_line_error(invoke("normal", tmp_path / "zero.png", "-o", tmp_path / "n.png"), 1, "zero.png", "empty")
    assert_one_line_error(invoke("normal", tmp_path / "none.png", "-o", tmp_path / "n.png"), 1, "no such file")
    assert_one_line_error(invoke("normal", tmp_path, "-o", tmp_path / "n.png"), 1, "is a directory")
    h = np.zeros((6, 6), np.float32)
    h[4, 1] = np.nan
    write_image(tmp_path / "nan.exr", h, depth="float")
    assert_one_line_error(invoke("normal", tmp_path / "nan.exr", "-o", tmp_path / "n.png"), 1,
                          "1 non-finite height texel", "row 4, column 1", "--nan fill")
    assert not (tmp_path / "n.png").exists()
    assert invoke("normal", tmp_path / "nan.exr", "-o", tmp_path / "n.png", "--nan", "fill").exit_code == 0


def test_failed_bake_keeps_the_previous_output(invoke, height16, tmp_path):
    path, _, _ = height16
    out = tmp_path / "n.png"
    assert invoke("normal", path, "-o", out).exit_code == 0
    before = out.read_bytes()
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    assert_one_line_error(invoke("normal", tmp_path / "bad.png", "-o", out), 1, "bad.png")
    assert out.read_bytes() == before


def test_help_ends_with_examples_and_version(invoke):
    result = invoke("normal", "--help")
    assert result.exit_code == 0 and "bakekit normal height.png -o normal.png" in result.stdout
    assert invoke("--version").stdout.startswith("bakekit ")
    assert_one_line_error(invoke("nosuchcommand"), 2, "No such command")


def test_depfile_never_replaces_an_input_or_output_and_escapes_make_specials(invoke, height16, tmp_path):
    path, _, _ = height16
    before = path.read_bytes()
    out = tmp_path / "n.png"
    assert_one_line_error(invoke("normal", path, "-o", out, "--depfile", path), 2, "--depfile", "reads or writes")
    assert path.read_bytes() == before
    assert not out.exists()  # the bake failed: its output is not published either (issue 16)
    assert invoke("normal", path, "-o", out).exit_code == 0
    assert_one_line_error(invoke("normal", path, "-o", out, "--depfile", out), 2, "--depfile")
    assert read_image(out).pixels.shape == (64, 64, 3)  # still the normal map, not a Make rule
    assert_one_line_error(invoke("normal", path, "-o", out, "--depfile", tmp_path / "none" / "n.d"), 1,
                          "does not exist")
    odd = tmp_path / "we$ird#na:me%.png"
    odd.write_bytes(path.read_bytes())
    dep = tmp_path / "w.d"
    assert invoke("normal", odd, "-o", out, "--depfile", dep).exit_code == 0
    assert dep.read_text().endswith("we$$ird\\#na\\:me%.png\n")  # GNU Make reads it back (checked by hand)


def test_gnu_make_reads_the_depfile_of_odd_names(invoke, height16, tmp_path):
    import shutil
    import subprocess

    path, _, _ = height16
    odd = tmp_path / "in put#1:a%b$.png"
    odd.write_bytes(path.read_bytes())
    out = tmp_path / "out%:x.png"
    assert invoke("normal", odd, "-o", out, "--depfile", tmp_path / "rules.d").exit_code == 0
    from bakekit.io.paths import _make_escape

    target = _make_escape(str(out), target=True)
    (tmp_path / "Makefile").write_text(f"all: {_make_escape(str(out))}\n{target}:\n\t@echo rebake\ninclude rules.d\n")
    make = shutil.which("make")
    assert make, "GNU make is needed by the samples and these tests"
    up_to_date = subprocess.run([make, "-q", "-C", str(tmp_path), "all"], capture_output=True, text=True)
    assert up_to_date.returncode == 0, up_to_date.stderr
    old = odd.stat().st_mtime - 60
    os.utime(out, (old, old))  # the output is now older than its input: Make must see that through the depfile
    assert subprocess.run([make, "-q", "-C", str(tmp_path), "all"], capture_output=True).returncode == 1


def test_progress_covers_compute_and_write_and_never_reaches_a_log(height16, tmp_path, invoke):
    from bakekit.bakes.normal import bake_normal

    path = tmp_path / "tall.png"
    write_image(path, np.random.default_rng(1).random((1400, 1024)).astype(np.float32), depth="16")
    seen = []
    bake_normal(path, tmp_path / "n.png", progress=seen.append)  # a PNG of several deflate blocks
    assert seen and seen == sorted(seen) and seen[-1] == 1.0
    assert any(f <= 0.4 for f in seen) and any(0.4 < f < 1.0 for f in seen)  # both phases report
    result = invoke("normal", path, "-o", tmp_path / "n.png")  # CliRunner's stderr is not a terminal
    assert result.stderr == ""


def test_method_auto_reports_its_choice(invoke, height16, tmp_path):
    path, strength, _ = height16
    result = invoke("normal", path, "-o", tmp_path / "n.png", "--strength", strength, "--method", "auto", "--json")
    assert result.exit_code == 0
    summary = json.loads(result.stdout)
    assert summary["choices"]["method"] in ("central", "central4")
    assert "method_estimated_error_deg" in summary["choices"] and summary["notes"]
    assert_one_line_error(invoke("normal", path, "-o", tmp_path / "n.png", "--max-mean-deg", "0.5"), 2,
                          "--max-mean-deg", "--method auto")
