"""``mesh --samples auto``: one ray per texel, four where the first pass's normal varies; against the
texel-averaged analytic normal of the bench's displaced sphere."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bakekit.meshbake import bake_normals, bake_normals_adaptive, neighbour_variation_deg


def test_neighbour_variation_of_a_known_field():
    covered = np.ones((4, 5), bool)
    n = np.zeros((4, 5, 3), np.float32)
    n[..., 2] = 1
    n[:, 3:] = (np.sin(np.radians(10)), 0, np.cos(np.radians(10)))  # a 10 degree crease between columns 2 and 3
    v = neighbour_variation_deg(n, covered)
    assert np.allclose(v[:, 2:4], 10, atol=1e-3) and np.allclose(v[:, [0, 1, 4]], 0, atol=1e-3)
    covered[:, 3] = False
    assert np.allclose(neighbour_variation_deg(n, covered)[:, 2], 0, atol=1e-3)


def test_auto_reaches_uniform_4_error_with_far_fewer_rays():
    """On the displaced sphere (bench case, HIGH 180 x 90) at 256^2: the mean, p99 and max error against the
    texel-averaged analytic normal are within 3 % of uniform 4 samples' with at most half its rays, and the
    texels left at one sample have the estimate the stats report. (Time is the bench's to check.)"""
    from bakekit_cli.bench.mesh import adaptive_comparison, displaced_sphere, uv_sphere
    from bakekit.meshbake import HighScene
    from bakekit.tangents import mikktspace

    low = uv_sphere(32, 16)
    scene = HighScene(displaced_sphere(180, 90))
    tangents = mikktspace(low.positions, low.normals, low.uvs, low.faces)
    c = adaptive_comparison(low, scene, tangents, 256, quick=True)
    auto, four = c["auto"], c["4"]
    for key in ("mean_deg", "p99_deg", "max_deg"):
        assert auto["box"][key] <= 1.03 * four["box"][key], (key, auto["box"], four["box"])
    assert auto["rays"] <= 0.5 * four["rays"]
    assert 0 < auto["stats"]["resampled_fraction"] < 0.4
    assert auto["stats"]["estimated_error_deg"] <= 2.5


def test_mask_shades_only_its_texels():
    from bakekit_cli.bench.mesh import displaced_sphere, uv_sphere

    low, high = uv_sphere(16, 8), displaced_sphere(90, 45)
    full = bake_normals(low, high, 32, 32, samples=4, front=0.1, rear=0.1)
    mask = np.zeros(32 * 32, bool)
    mask[100:300] = True
    part = bake_normals(low, high, 32, 32, samples=4, front=0.1, rear=0.1, texel_mask=mask)
    np.testing.assert_array_equal(part.normals.reshape(-1, 3)[mask], full.normals.reshape(-1, 3)[mask])
    assert (part.coverage.reshape(-1)[~mask] == 0).all()


def test_cli_samples_auto_reports(invoke, tmp_path):
    from bakekit_cli.bench.mesh import write_case

    high, low = write_case(tmp_path, (90, 45), (16, 8))
    r = invoke("mesh", high, low, "-o", tmp_path / "n.png", "--size", "64", "--samples", "auto", "--max-deg", "2",
               "--front", "0.1", "--rear", "0.1", "--json", "-v")
    assert r.exit_code == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["choices"]["samples_requested"] == "auto" and s["choices"]["estimated_error_deg"] <= 2
    assert 0 <= s["choices"]["resampled_fraction"] <= 1
    assert "note: --samples auto: 1 ray per texel, 4 on the" in r.stderr


def test_cli_max_deg_needs_samples_auto(invoke, tmp_path):
    from conftest import assert_one_line_error

    r = invoke("mesh", tmp_path / "h.obj", tmp_path / "l.obj", "-o", tmp_path / "n.png", "--max-deg", "1")
    assert_one_line_error(r, 2, "--max-deg")
