"""``lightvec --per auto``: the interpolation-error estimate against brute force, and the choice it drives."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bakekit.encode import angular_error_deg
from bakekit.lightvec import interpolation_error_bound_deg


def measured_max_deg(corners, light, samples=3000, seed=0):
    """Largest angle between the interpolated (unnormalised) corner vectors and the true direction, by
    brute force over barycentric samples and the triangle's edges."""
    rng = np.random.default_rng(seed)
    r = rng.random((samples, 2))
    r[r.sum(1) > 1] = 1 - r[r.sum(1) > 1]
    t = np.linspace(0, 1, 101)
    edges = np.concatenate([np.column_stack([1 - t, t, 0 * t]), np.column_stack([0 * t, 1 - t, t]),
                            np.column_stack([t, 0 * t, 1 - t])])
    bary = np.concatenate([np.column_stack([1 - r.sum(1), r]), edges])
    to_light = light - corners
    vertex_l = to_light / np.linalg.norm(to_light, axis=1, keepdims=True)
    points = bary @ corners
    return float(angular_error_deg(bary @ vertex_l, light - points).max())


def test_estimate_is_conservative_on_random_triangles_and_lights():
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(300):
        corners = rng.normal(size=(3, 3))
        scale = 10 ** rng.uniform(-2, -0.3)
        corners *= scale
        light = rng.normal(size=3)
        light *= 1.0 / np.linalg.norm(light)
        estimate = interpolation_error_bound_deg(corners, [[0, 1, 2]], light)[0]
        measured = measured_max_deg(corners, light)
        if measured > 1e-6:
            ratios.append(estimate / measured)
        assert estimate >= 0.8 * measured, (corners, light, estimate, measured)
    assert np.median(ratios) < 4.0  # a useful estimate, not only a safe one


def test_estimate_scales_as_size_squared_and_vanishes_for_a_directional_light():
    corners = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0]])
    light = np.array([3.0, 0.0, 2.0])
    e1 = interpolation_error_bound_deg(0.01 * corners, [[0, 1, 2]], light)[0]
    e2 = interpolation_error_bound_deg(0.02 * corners, [[0, 1, 2]], light)[0]
    assert 3.9 < e2 / e1 < 4.1
    assert interpolation_error_bound_deg(corners, [[0, 1, 2]], (0, 0, 1), directional=True)[0] == 0.0
    # the light inside the triangle's reach: no estimate, so per-texel
    assert interpolation_error_bound_deg(corners, [[0, 1, 2]], (0.5, 0.3, 0.05))[0] == np.inf


def test_cli_auto_chooses_vertex_far_and_texel_near(invoke, tmp_path):
    far = invoke("lightvec", "teapot", "--light", "40,60,50", "-o", tmp_path / "far.glb", "--texture",
                 tmp_path / "far.png", "--per", "auto", "--json", "-v")
    assert far.exit_code == 0, far.stderr
    s = json.loads(far.stdout)
    assert s["choices"]["per"] == "vertex" and s["choices"]["estimated_error_deg"] <= 0.5
    assert "note: --per auto chose vertex" in far.stderr and not (tmp_path / "far.png").exists()
    near = invoke("lightvec", "teapot", "--light", "0.5,0.6,0.5", "-o", tmp_path / "near.glb", "--texture",
                  tmp_path / "near.png", "--per", "auto", "--max-deg", "0.5", "--json")
    assert near.exit_code == 0, near.stderr
    s = json.loads(near.stdout)
    assert s["choices"]["per"] == "texel" and s["choices"]["estimated_error_deg"] > 0.5
    assert 0 < s["choices"]["triangles_over_tolerance"] < 1 and (tmp_path / "near.png").exists()


def test_cli_auto_needs_a_texture_and_max_deg_needs_auto(invoke, tmp_path):
    from conftest import assert_one_line_error

    r = invoke("lightvec", "teapot", "--light", "4,6,5", "-o", tmp_path / "a.glb", "--per", "auto")
    assert_one_line_error(r, 2, "--texture")
    r = invoke("lightvec", "teapot", "--light", "4,6,5", "-o", tmp_path / "a.glb", "--max-deg", "1")
    assert_one_line_error(r, 2, "--max-deg")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_bench_estimate_against_measured():
    from bakekit_cli.bench.lightvec import per_auto_estimates

    rows = per_auto_estimates(quick=True)
    assert len(rows) == 6
    for e in rows:
        assert e["estimate_deg"] >= 0.8 * e["measured_deg"], e
