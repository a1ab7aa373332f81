"""One meaning per option name across commands, and the old spellings kept for one release.

The rule (README, "Option names"): ``--samples N`` is N samples per texel or pixel; ``--filter`` takes
nearest|bilinear|bicubic|area (each command the ones it supports); an angular limit names its statistic
and unit (``--max-mean-deg``, ``--max-deg``, as compare's thresholds); ``--layout rgb|rg`` is the stored
channels of a normal map, ``--height-channel`` / ``--bump-channel`` the input channel holding heights.
"""
import json

import numpy as np
import pytest

from bakekit.io.images import write_image
from conftest import assert_one_line_error


@pytest.fixture
def height_png(tmp_path):
    y, x = np.mgrid[0:16, 0:16] / 16.0
    rgb = np.stack([np.sin(2 * np.pi * x) * 0.25 + 0.5, 0.5 + 0.25 * y, np.full_like(x, 0.5)], -1)
    path = tmp_path / "h.png"
    write_image(path, rgb.astype(np.float32), depth="16")
    return path


def _cases(d, h):
    normal = ["normal", h, "-o"]
    bump = ["bump", "--surface", "torus", "--bump", "0.01*sin(8*pi*u)", "--size", "16", "--model", "auto", "-o"]
    preview = ["preview", "plane", "--light", "0,0,1", "--size", "8", "--normal-map", d / "n.png", "-o"]
    return [
        # (argv up to the output, output name, new words, old words)
        (normal, "n.png", ["--height-channel", "r"], ["--channel", "r"]),
        (normal, "n.png", ["--method", "auto", "--max-mean-deg", "0.3"], ["--method", "auto", "--tolerance", "0.3"]),
        (normal, "n.png", ["--layout", "rg"], ["--channels", "rg"]),
        (bump, "b.png", ["--max-deg", "0.3"], ["--tolerance", "0.3"]),
        (preview, "p.png", ["--filter", "bilinear"], ["--filter", "linear"]),
        (["lightvec", "teapot", "--light", "1,2,3", "-o"], "l.glb", ["--tessellation", "2"], ["--segments", "2"]),
    ]


@pytest.mark.parametrize("case", range(6), ids=["height-channel", "max-mean-deg", "layout", "max-deg", "filter", "segments"])
def test_old_spellings_give_the_same_bytes_with_one_warning(invoke, tmp_path, height_png, case):
    assert invoke("normal", height_png, "-o", tmp_path / "n.png").exit_code == 0  # preview's normal map
    argv, name, new, old = _cases(tmp_path, height_png)[case]
    new_out, old_out = tmp_path / f"new-{name}", tmp_path / f"old-{name}"
    r_new = invoke(*argv, new_out, *new)
    assert r_new.exit_code == 0 and _warnings(r_new) == [], r_new.stderr
    r_old = invoke(*argv, old_out, *old)
    assert r_old.exit_code == 0, r_old.stderr
    assert old_out.read_bytes() == new_out.read_bytes()
    assert [ln for ln in r_old.stderr.splitlines() if ": note: " in ln] == \
        [ln for ln in r_new.stderr.splitlines() if ": note: " in ln]  # --method auto's choice, say
    lines = _warnings(r_old)
    assert len(lines) == 1, r_old.stderr
    old_flag = next((w for w in old if w.startswith("--") and w not in new), old[0])
    new_flag = next((w for w in new if w.startswith("--") and w not in old), new[0])
    assert len(lines) == 1 and old_flag in lines[0] and f"use {new_flag}" in lines[0] and "old spelling" in lines[0]
    if old_flag == "--filter":
        assert "--filter linear is an old spelling" in lines[0] and "use --filter bilinear" in lines[0]
    quiet = invoke(*argv, old_out, *old, "-q")
    assert quiet.exit_code == 0 and quiet.stderr == ""


def _warnings(result):
    return [ln for ln in result.stderr.splitlines() if ": warning: " in ln]


def test_compare_takes_layout_and_its_old_spelling(invoke, tmp_path, height_png):
    assert invoke("normal", height_png, "-o", tmp_path / "a.png", "--layout", "rg").exit_code == 0
    assert invoke("normal", height_png, "-o", tmp_path / "b.png", "--layout", "rg", "--strength", "1.1").exit_code == 0
    new = invoke("compare", tmp_path / "a.png", tmp_path / "b.png", "--layout", "rg", "--kind", "normal")
    old = invoke("compare", tmp_path / "a.png", tmp_path / "b.png", "--channels", "rg", "--kind", "normal")
    assert new.exit_code == 0 and old.exit_code == 0
    assert old.stdout == new.stdout and new.stderr == ""
    assert "--channels is an old spelling" in old.stderr and "use --layout" in old.stderr


def test_old_and_new_spelling_together_are_refused(invoke, tmp_path, height_png):
    r = invoke("normal", height_png, "-o", tmp_path / "n.png", "--height-channel", "r", "--channel", "g")
    assert_one_line_error(r, 2, "--height-channel", "--channel", "not both")
    assert not (tmp_path / "n.png").exists()


def test_an_old_spelling_keeps_its_rules(invoke, tmp_path, height_png):
    # --tolerance still applies only with --method auto, and the refusal names the current spelling
    r = invoke("normal", height_png, "-o", tmp_path / "n.png", "--tolerance", "0.3")
    assert r.exit_code == 2
    warning, error = r.stderr.strip().splitlines()
    assert "--tolerance is an old spelling" in warning
    assert ": error: --max-mean-deg: applies only with --method auto" in error


def test_help_shows_only_the_current_spellings(invoke):
    normal = invoke("normal", "--help").stdout
    for gone in ("--tolerance", "--channel ", "--channels"):
        assert gone not in normal
    for current in ("--max-mean-deg", "--height-channel", "--layout"):
        assert current in normal
    assert "--max-deg" in invoke("bump", "--help").stdout and "--tolerance" not in invoke("bump", "--help").stdout
    preview = invoke("preview", "--help").stdout
    assert "[nearest|bilinear]" in preview and "linear]" not in preview.replace("bilinear]", "")


def test_an_old_spelling_in_a_recipe_works(invoke, tmp_path, height_png):
    (tmp_path / "r.toml").write_text(f'[[bake]]\ncommand = "normal"\ninput = "{height_png.name}"\n'
                                     'output = "n.png"\nchannels = "rg"\n')
    r = invoke("run", tmp_path / "r.toml", "--jobs", "1")
    assert r.exit_code == 0, r.stderr
    assert "--channels is an old spelling" in r.stderr
    assert invoke("normal", height_png, "-o", tmp_path / "m.png", "--layout", "rg").exit_code == 0
    assert (tmp_path / "n.png").read_bytes() == (tmp_path / "m.png").read_bytes()


# --- --samples N is N per texel ----------------------------------------------------------------------------------

@pytest.fixture
def scene(tmp_path):
    import trimesh

    from bakekit.io.meshes import MeshData, write_mesh

    sphere = trimesh.creation.icosphere(3)
    write_mesh(tmp_path / "sphere.ply", MeshData(sphere.vertices, sphere.faces, normals=sphere.vertex_normals))
    path = tmp_path / "s.scene"
    path.write_text("background 0.2 0.3 0.4\nlight towards=0,0,-1 ambient=0.1\nmesh sphere.ply translate=0,0,3\n")
    return path


def test_cubemap_samples_counts_rays_per_texel(invoke, tmp_path, scene):
    from bakekit.bakes.cubemap import read_cube
    from bakekit.io.scene import load_scene
    from bakekit.scene import capture_faces

    out = tmp_path / "faces"
    r = invoke("cubemap", "--scene", scene, "-o", out, "--size", "8", "--samples", "4", "--format", "exr",
               "--depth", "float")
    assert r.exit_code == 0, r.stderr
    assert "note: --samples 4 is 2 x 2 rays per texel" in r.stderr and "--samples 16" in r.stderr
    faces = read_cube(out)
    s = load_scene(scene)
    np.testing.assert_allclose(faces, capture_faces(s, (0, 0, 0), 8, samples=2), atol=1e-6)  # a 2 x 2 grid
    assert np.abs(faces - capture_faces(s, (0, 0, 0), 8, samples=4)).max() > 1e-3  # not 4 x 4
    assert np.abs(faces - capture_faces(s, (0, 0, 0), 8, samples=1)).max() > 1e-3
    r = invoke("cubemap", "--scene", scene, "-o", tmp_path / "f25", "--size", "4", "--samples", "25", "-q")
    assert r.exit_code == 0 and r.stderr == ""  # 5 x 5: beyond the old range, nothing to say


@pytest.mark.parametrize("samples,fragments", [("2", ["take 1 or 4", "the former --samples 2 is --samples 4"]),
                                               ("12", ["take 9 or 16", "is --samples 144"]),
                                               ("17", ["take 16 or 25"])])
def test_cubemap_samples_not_a_square_is_refused(invoke, tmp_path, scene, samples, fragments):
    r = invoke("cubemap", "--scene", scene, "-o", tmp_path / "faces", "--size", "4", "--samples", samples)
    assert_one_line_error(r, 2, "--samples", "not a square", *fragments)
    assert not (tmp_path / "faces").exists()
    if samples == "17":
        assert "former" not in r.stderr


# --- library errors name parameters; the command line spells them as its flags ---------------------------------

def test_option_errors_name_parameters_and_render_as_flags():
    from bakekit.errors import OptionError

    from bakekit_cli.main import cli
    from bakekit_cli.options import flag_for, option_message

    exc = OptionError("`front` and `rear` are both 0: the rays have no length", "front")
    assert exc.param == "front" and str(exc) == "front: front and rear are both 0: the rays have no length"
    mesh = cli.get_command(None, "mesh")
    assert option_message(exc, mesh) == "--front: --front and --rear are both 0: the rays have no length"
    assert str(OptionError("bad", "--bump")) == "--bump: bad"  # a flag stays as it is
    normal, bump = cli.get_command(None, "normal"), cli.get_command(None, "bump")
    assert flag_for(normal, "tolerance") == "--max-mean-deg" and flag_for(bump, "tolerance") == "--max-deg"
    assert flag_for(normal, "channel") == "--height-channel" and flag_for(bump, "channel") == "--bump-channel"
    assert flag_for(normal, "channels") == "--layout" and flag_for(mesh, "cage_path") == "--cage"
    assert flag_for(cli.get_command(None, "preview"), "tessellation") == "--tessellation"
    assert flag_for(normal, "map_size") == "--map-size" and flag_for(None, "y_down") == "--y-down"
    assert flag_for(normal, "SUITES") == "SUITES"


def test_messages_from_the_library_name_the_current_flags(invoke, tmp_path, height_png):
    # a note (bake_normal's tolerance is normal's --max-mean-deg) ...
    r = invoke("normal", height_png, "-o", tmp_path / "n.png", "--method", "auto", "--max-mean-deg", "0.3")
    assert r.exit_code == 0 and "(--max-mean-deg 0.3)" in r.stderr and "tolerance" not in r.stderr, r.stderr
    # ... a failed bake (exit 1) and a usage error (exit 2)
    assert invoke("normal", height_png, "-o", tmp_path / "rg.png", "--layout", "rg").exit_code == 0
    r = invoke("compare", tmp_path / "rg.png", tmp_path / "rg.png", "--layout", "rgb", "--kind", "normal")
    assert_one_line_error(r, 1, "--layout rgb needs 3")
    r = invoke("bump", "--bump", "u", "--size", "8", "--space", "object", "--layout", "rg", "-o", tmp_path / "b.png")
    assert_one_line_error(r, 2, "--layout: an object-space map needs all three channels")
    r = invoke("bump", "--bump", "u", "--size", "8", "--model", "auto", "--max-deg", "0.5", "-o", tmp_path / "b.png",
               "--json")
    assert r.exit_code == 0 and "--model auto chose" in r.stdout  # the JSON's notes say the flags too


# --- one mask polarity: 1 where a texel counts ---------------------------------------------------------------------

def test_mesh_coverage_out_is_what_compare_mask_reads(invoke, tmp_path):
    from test_meshbake import grid_plane

    from bakekit.io.images import read_image
    from bakekit.io.meshes import MeshData, write_mesh

    plane = grid_plane(2)
    # LOW's uvs cover the left half of the map (u < 0.5); HIGH is tilted, so the covered texels are not flat
    write_mesh(tmp_path / "low.ply", MeshData(plane.positions, plane.faces, normals=plane.normals,
                                              uvs=plane.uvs * [0.5, 1.0]))
    write_mesh(tmp_path / "high.ply", grid_plane(2, z=0.1, tilt=(0.3, 0.0)))
    common = ["mesh", tmp_path / "high.ply", tmp_path / "low.ply", "--size", "16", "--front", "0.5", "--rear",
              "0.5", "--depth", "16"]
    r = invoke(*common, "-o", tmp_path / "a.png", "--padding", "0", "--coverage-out", tmp_path / "cov.png",
               "--miss-mask", tmp_path / "miss.png")
    assert r.exit_code == 0, r.stderr
    coverage = read_image(tmp_path / "cov.png").pixels[..., 0]
    np.testing.assert_array_equal(coverage, np.tile(np.arange(16) < 8, (16, 1)).astype(np.float32))  # 1 = covered
    assert np.all(read_image(tmp_path / "miss.png").pixels == 0)  # every covered ray found HIGH
    # B: the same bake with padding, so only the uncovered half differs from A
    assert invoke(*common, "-o", tmp_path / "b.png", "--padding", "16").exit_code == 0
    everywhere = invoke("compare", tmp_path / "a.png", tmp_path / "b.png", "--kind", "normal", "--json")
    assert everywhere.exit_code == 0 and json.loads(everywhere.stdout)["stats"]["max_deg"] > 10
    for option in ("--mask", "--coverage"):
        r = invoke("compare", tmp_path / "a.png", tmp_path / "b.png", "--kind", "normal", option, tmp_path / "cov.png",
                   "--max-deg", "0", "--json")
        assert r.exit_code == 0, r.stderr
        stats = json.loads(r.stdout)["stats"]
        assert stats["texels"] == 16 * 8 and stats["max_deg"] == 0.0, (option, stats)
