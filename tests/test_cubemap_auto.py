"""``cubemap --size auto`` and ``--filter auto``: the choice follows the source's angular resolution, and the
chosen filter is the more accurate one against the analytic texel mean on each side of ratio 1."""
from __future__ import annotations

import json

import numpy as np
import pytest
from test_cubemap import colour_env, make_pano

from bakekit import cubemap as cm
from bakekit.bakes.cubemap import choose_filter
from bakekit.io.images import read_image, write_image


def texel_mean_faces(fn, n, grid=16):
    """The solid-angle-weighted mean of ``fn`` over each face texel, by brute force (``grid^2`` samples)."""
    off = cm._subsample_offsets(grid)
    faces = []
    for k in range(6):
        d, weight = cm._face_grid(k, n, slice(0, n), off)
        faces.append((fn(d) * weight[..., None]).sum(-2) / weight.sum(-1)[..., None])
    return np.stack(faces)


def test_choose_filter_area_unless_magnifying():
    assert choose_filter(8, 32) == ("area", 0.25)
    assert choose_filter(32, 32) == ("area", 1.0)
    assert choose_filter(64, 32) == ("bicubic", 2.0)


@pytest.mark.parametrize("n", [8, 64])
def test_the_auto_filter_beats_bilinear_on_its_side(n):
    """Minifying (8 faces from a 128x64 panorama, which supports 32), area integrates what bilinear point
    samples; magnifying (64), bicubic interpolates closer than bilinear. Both against the texel mean."""
    h, w = 64, 128
    env = cm.Environment("latlong", make_pano(colour_env, h, w))
    chosen, _ = choose_filter(n, env.default_face_size())
    truth = texel_mean_faces(colour_env, n)
    err = {f: np.abs(cm.environment_to_faces(env, n, f) - truth).max() for f in ("bilinear", chosen)}
    assert err[chosen] < err["bilinear"], err


def test_cli_size_and_filter_auto_report_and_match_the_explicit_choice(invoke, tmp_path):
    pano = tmp_path / "p.exr"
    write_image(pano, make_pano(colour_env, 64, 128).astype(np.float32))
    r = invoke("cubemap", pano, "--from", "latlong", "-o", tmp_path / "auto", "--size", "auto", "--filter", "auto", "--json", "-v")
    assert r.exit_code == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["stats"]["size"] == 32 and summary["choices"]["size_requested"] == "auto"
    assert summary["choices"]["filter"] == "area" and summary["choices"]["magnification"] == 1.0
    assert "note: --size auto chose faces of 32" in r.stderr and "note: --filter auto chose area" in r.stderr
    r2 = invoke("cubemap", pano, "--from", "latlong", "-o", tmp_path / "explicit", "--size", "32", "--filter", "area")
    assert r2.exit_code == 0, r2.stderr
    a = read_image(tmp_path / "auto" / "posx.exr").pixels
    b = read_image(tmp_path / "explicit" / "posx.exr").pixels
    np.testing.assert_array_equal(a, b)
    r3 = invoke("cubemap", pano, "--from", "latlong", "-o", tmp_path / "big", "--size", "64", "--filter", "auto", "--json")
    assert r3.exit_code == 0 and json.loads(r3.stdout)["choices"]["filter"] == "bicubic"


def test_cli_bad_size_word(invoke, tmp_path):
    from conftest import assert_one_line_error

    r = invoke("cubemap", tmp_path / "p.exr", "-o", tmp_path / "o", "--size", "big")
    assert_one_line_error(r, 2, "--size")
