"""``bump --model auto``: the a-priori bound on blinn's error against the measured error, and the per-tile choice."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bakekit import bump as B
from bakekit.encode import angular_error_deg
from bakekit.surfaces import make_surface

WAVE = "{a}*sin(16*pi*u)*sin(8*pi*v)"


def _measured_and_bound(surface, expression, size=128):
    r = B.bake_bump_arrays(surface, expression, size, size, model="blinn", error_bound=True)
    return r.stats["blinn_max_error_deg"], r.stats["blinn_error_bound_deg"]


@pytest.mark.parametrize("name, params", [("sphere", {}), ("sphere", {"radius": 3.0}), ("torus", {}),
                                          ("torus", {"major_radius": 2.0, "minor_radius": 0.5}),
                                          ("cylinder", {})])
def test_bound_is_conservative_and_tight_over_an_amplitude_sweep(name, params):
    """Never under the measured error; within 5 % of it while the bump's slope is small (the bound's
    only slack is the 1 + |g|^2 of steep slopes and u/v maxima on different texels)."""
    s = make_surface(name, **params)
    for amplitude in (1e-4, 1e-3, 3e-3, 1e-2, 3e-2):
        measured, bound = _measured_and_bound(s, WAVE.format(a=amplitude))
        assert measured > 0
        assert bound >= measured * (1 - 1e-9), (amplitude, measured, bound)
        if amplitude <= 3e-3:
            assert bound <= 1.05 * measured, (amplitude, measured, bound)


def test_bound_is_zero_on_the_plane_where_blinn_is_exact():
    s = make_surface("plane")
    measured, bound = _measured_and_bound(s, WAVE.format(a=0.05))
    assert measured < 1e-9 and bound == 0.0
    assert B.bake_bump_arrays(s, WAVE.format(a=0.05), 64, 64, model="auto", tolerance=0.0).model == "blinn"


def test_bound_against_the_closed_form_on_the_sphere():
    """d = A cos(2 pi k v) on a sphere of radius R: only the v term is dropped, kappa_v = 1/R, b = pi R, so
    |g_blinn - g_exact| = |d_v/b| |d/R| / (1 + d/R); the bound's largest value matches it on the texel grid."""
    radius, amp, k = 2.0, 0.01, 3
    s = make_surface("sphere", radius=radius)
    n = 256
    v = 1.0 - (np.arange(n) + 0.5) / n
    d = amp * np.cos(2 * np.pi * k * v)
    d_v = -amp * 2 * np.pi * k * np.sin(2 * np.pi * k * v)
    dropped = np.abs(d_v / (np.pi * radius)) * np.abs(d / radius)
    # per tile of 64 rows the bound takes max |d d_v| / (R b) and divides by 1 - max|d|/R
    tiles = dropped.reshape(-1, 64).max(axis=1) / (1 - np.abs(d).reshape(-1, 64).max(axis=1) / radius)
    r = B.bake_bump_arrays(s, f"{amp}*cos(2*pi*{k}*v)", n, n, model="blinn", error_bound=True)
    assert r.stats["blinn_error_bound_deg"] == pytest.approx(np.degrees(tiles.max()), rel=1e-9)
    assert r.stats["blinn_error_bound_deg"] >= r.stats["blinn_max_error_deg"]


def test_folds_make_the_bound_infinite_so_auto_bakes_exact():
    s = make_surface("torus")
    r = B.bake_bump_arrays(s, "0.3*sin(2*pi*v)", 64, 64, model="auto", tolerance=90.0)
    assert r.model == "exact" and r.stats["blinn_error_bound_deg"] == np.inf and r.stats["folded_texels"] > 0


def test_mixed_map_uses_blinn_per_tile_where_the_bound_holds():
    """A bump strong on u > 1/2 and weak elsewhere: the weak half is baked with blinn, the strong with exact;
    every texel's error against exact stays within the tolerance, and each tile is exactly one model."""
    s = make_surface("torus")
    expression = "0.01*sin(32*pi*u)*sin(8*pi*v)*step(0.5,u) + 0.0005*sin(16*pi*u)"
    size, tol = 256, 0.1
    auto = B.bake_bump_arrays(s, expression, size, size, model="auto", tolerance=tol)
    exact = B.bake_bump_arrays(s, expression, size, size, model="exact").normals
    blinn = B.bake_bump_arrays(s, expression, size, size, model="blinn", blinn_error=False).normals
    assert auto.model == "mixed" and 0 < auto.stats["blinn_fraction"] < 1
    assert auto.stats["error_bound_deg"] <= tol < auto.stats["blinn_error_bound_deg"]
    assert angular_error_deg(blinn, exact).max() > tol  # blinn alone would not do
    assert angular_error_deg(auto.normals, exact).max() <= tol

    def by_tile(normals):
        return normals.reshape(size // 64, 64, size // 64, 64, 3).transpose(0, 2, 1, 3, 4)

    tiles, from_blinn, from_exact = by_tile(auto.normals), by_tile(blinn), by_tile(exact)
    is_blinn = (tiles == from_blinn).all(axis=(2, 3, 4))
    is_exact = (tiles == from_exact).all(axis=(2, 3, 4))
    assert (is_blinn | is_exact).all()
    assert is_blinn.sum() * 64 * 64 >= auto.stats["blinn_fraction"] * size * size


def test_auto_output_is_the_chosen_models_output():
    s = make_surface("sphere")
    small = "0.0005*sin(8*pi*u)*sin(4*pi*v)"
    auto = B.bake_bump_arrays(s, small, 96, 80, model="auto", tolerance=0.1)
    blinn = B.bake_bump_arrays(s, small, 96, 80, model="blinn")
    assert auto.model == "blinn" and auto.stats["blinn_fraction"] == 1.0
    np.testing.assert_array_equal(auto.normals, blinn.normals)
    assert blinn.stats["blinn_max_error_deg"] <= auto.stats["error_bound_deg"] <= 0.1


def test_cli_mixed_reports_fraction_and_estimate(invoke, tmp_path):
    r = invoke("bump", "--surface", "torus", "--bump", "0.01*sin(32*pi*u)*sin(8*pi*v)*step(0.5,u)",
               "--size", "128", "--model", "auto", "--max-deg", "0.1", "-o", tmp_path / "n.png", "--json", "-v")
    assert r.exit_code == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["choices"]["model"] == "mixed"
    assert 0 < summary["choices"]["blinn_fraction"] < 1
    assert summary["choices"]["estimated_error_deg"] <= 0.1
    assert "note: --model auto chose blinn on 50% of the texels" in r.stderr


@pytest.mark.slow
def test_bench_fields_estimate_against_measured():
    """The bench check (``bakekit_cli.bench.bump.auto_estimates``): on every bench field the estimate is
    never under the measured error; off the sphere it is within 2x of it (at the sphere's poles a bump that
    varies with u has a huge d_u / a, where the bound's 1 + |g|^2 slack shows; it only sends those tiles
    to exact)."""
    from bakekit_cli.bench.bump import auto_estimates

    rows = auto_estimates(quick=True)
    assert len(rows) == 12
    for e in rows:
        assert e["estimate_deg"] >= e["measured_deg"] * (1 - 1e-9), e
    ratios = [e["ratio"] for e in rows if e["ratio"] is not None and e["surface"] != "sphere"]
    assert ratios and min(ratios) >= 1.0 and max(ratios) < 2.0, ratios
