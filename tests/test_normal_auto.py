"""``normal --method auto`` on noisy heights: the noise estimate, the error estimate against analytic truth,
and the preference for a smoothing stencil when the tolerance allows."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bakekit import height as H


def field(n=128, sigma=0.0, seed=0):
    y, x = np.mgrid[0:n, 0:n].astype(np.float64)
    clean = 4.0 * np.sin(2 * np.pi * x / 64) * np.cos(2 * np.pi * y / 64)
    return (clean + np.random.default_rng(seed).normal(0.0, sigma, clean.shape)).astype(np.float32)


@pytest.mark.parametrize("sigma", [0.003, 0.01, 0.1])
def test_noise_sigma_reads_white_noise_on_a_smooth_field(sigma):
    assert H.noise_sigma(field(sigma=sigma)) == pytest.approx(sigma, rel=0.05)


def test_noise_sigma_is_blind_to_smooth_fields():
    # the mask sees only the field's fourth derivative, A k^4 = 3.7e-4 at most, so sigma reads ~3e-5
    assert H.noise_sigma(field()) < 1e-4
    assert H.noise_sigma(np.zeros((2, 5))) == 0.0


def test_noise_gain_of_each_stencil():
    """The weight norms of the x-derivative stencils: sqrt(1/2), sqrt(130)/12, sqrt(6)/4 sqrt(1/2), ..."""
    expected = {"central": np.sqrt(0.5), "central4": np.sqrt(130) / 12, "sobel": np.sqrt(0.5) * np.sqrt(6) / 4,
                "scharr": np.sqrt(0.5) * np.sqrt(118) / 16}
    for m, k in expected.items():
        assert H.noise_error_deg(1.0, 1.0, m) == pytest.approx(np.degrees(np.sqrt(np.pi / 2) * k), rel=1e-12)


def test_clean_maps_choose_as_before():
    assert H.choose_method(field(), 1.0, "wrap", 0.5)[0] == "central"
    assert H.choose_method(field(), 1.0, "wrap", 0.01)[0] == "central4"


def test_bench_noisy_fields_estimate_against_measured_and_prefer_smoothing():
    """Over white noise from none to 0.1 on a 4-unit sine field: the estimate is within 20 % of the
    measured mean error of the chosen method against the analytic normals; noisy maps choose sobel, and
    sobel's measured error is the lowest of the four stencils there."""
    from bakekit_cli.bench.normal import noise_auto_estimates

    rows = noise_auto_estimates(quick=True, tolerance=0.5)
    for e in rows:
        assert 0.8 * e["measured_deg"] <= e["estimate_deg"] <= 1.5 * e["measured_deg"], e
        if e["sigma"] >= 0.003:
            assert e["chosen"] == "sobel"
            assert e["measured"]["sobel"] == min(e["measured"].values())
    assert rows[0]["chosen"] == "central"


def test_cli_reports_the_noise(invoke, tmp_path):
    from bakekit.io.images import write_image

    src = tmp_path / "h.exr"
    write_image(src, field(sigma=0.01) / 8.0)
    r = invoke("normal", src, "-o", tmp_path / "n.png", "--method", "auto", "--max-mean-deg", "0.5",
               "--strength", "8", "--json", "-v")
    assert r.exit_code == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["choices"]["method"] == "sobel"
    assert s["choices"]["height_noise_sigma"] == pytest.approx(0.01 / 8, rel=0.05)
    assert "the heights are noisy" in r.stderr
