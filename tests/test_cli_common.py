"""Rules every command shares: options that cannot apply are refused, not silently ignored."""
import pytest

from conftest import assert_one_line_error


@pytest.mark.parametrize("args,option", [
    (["lightvec", "plane", "--light", "1,2,3", "-o", "{d}/l.glb", "--size", "64"], "--size"),
    (["lightvec", "{d}/none.ply", "--light", "1,2,3", "-o", "{d}/l.glb", "--tessellation", "8"], "--tessellation"),
    (["preview", "torus", "--directional", "-o", "{d}/p.png", "--size", "16"], "--directional"),
    (["preview", "torus", "--reflect", "vertex", "-o", "{d}/p.png", "--size", "16"], "--reflect"),
    (["preview", "torus", "--envmap-space", "eye", "-o", "{d}/p.png", "--size", "16"], "--envmap-space"),
    (["cubemap", "{d}/sky.exr", "-o", "{d}/faces", "--samples", "4"], "--samples"),
    (["cubemap", "{d}/sky.exr", "-o", "{d}/faces", "--at", "0,0,0"], "--at"),
    (["cubemap", "{d}/sky.exr", "--to", "hcross", "-o", "{d}/c.png", "--names", "px"], "--names"),
    (["mesh", "{d}/h.ply", "{d}/l.ply", "-o", "{d}/m.png", "--space", "object", "--bitangent", "per-vertex"],
     "--bitangent"),
    (["bump", "--surface", "torus", "--bump", "0", "-o", "{d}/b.png", "--tessellation", "8x8"], "--tessellation"),
])
def test_options_that_do_not_apply_are_usage_errors(invoke, tmp_path, args, option):
    args = [a.replace("{d}", str(tmp_path)) for a in args]
    assert_one_line_error(invoke(*args), 2, option, "applies only")
    assert list(tmp_path.iterdir()) == []


def test_an_option_left_at_its_default_is_not_refused_but_naming_it_is(invoke, tmp_path):
    # --reflect pixel is the default: refused without --envmap because it was given, whatever its value
    base = ("preview", "torus", "-o", tmp_path / "p.png", "--size", "8", "--light", "1,2,3")
    result = invoke(*base)
    assert result.exit_code == 0, result.stderr
    (tmp_path / "p.png").unlink()
    assert_one_line_error(invoke(*base, "--reflect", "pixel"), 2, "--reflect", "applies only")
    assert list(tmp_path.iterdir()) == []
