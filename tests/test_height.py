"""Height maps to normals against analytic truth (CONVENTIONS.md §2)."""
import numpy as np
import pytest

from bakekit_cli.bench.normal import interior_error, sinusoid_field, smooth_unit_field
from bakekit.encode import angular_error_deg, encode_vectors, quantise
from bakekit.errors import InputError, OptionError
from bakekit.height import (DERIVATIVE_METHODS, check_finite_heights, dequantise_heights, encode_normal_map,
                            get_method, height_to_normals, slope_multiplier)

STENCILS = ["central", "central4", "sobel", "scharr"]


def _normal(dh_dx, dh_dy, s=1.0):
    n = np.stack(np.broadcast_arrays(-s * dh_dx, -s * dh_dy, np.ones_like(dh_dx)), axis=-1).astype(np.float64)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


@pytest.mark.parametrize("method", STENCILS)
def test_unit_ramp_reads_slope_one(method):
    x = np.arange(20, dtype=np.float64)
    h = np.tile(x, (9, 1))  # grows by 1 per texel to the right
    n = height_to_normals(h, method=method)
    assert np.allclose(n[2:-2, 2:-2], [-1 / np.sqrt(2), 0, 1 / np.sqrt(2)], atol=1e-6)
    h = np.tile(x[:, None], (1, 9))  # grows by 1 per row, i.e. falls towards row 0 (+v)
    n = height_to_normals(h, method=method)
    assert np.allclose(n[2:-2, 2:-2], [0, 1 / np.sqrt(2), 1 / np.sqrt(2)], atol=1e-6)


def test_hill_has_green_upper_flank_and_red_right_flank():
    r, c = np.mgrid[0:33, 0:33]
    h = np.exp(-((r - 16) ** 2 + (c - 16) ** 2) / 40.0)
    n = height_to_normals(h, strength=10)
    assert n[8, 16, 1] > 0.3 and abs(n[8, 16, 0]) < 1e-6  # upper flank (towards row 0) leans to +y: green
    assert n[16, 24, 0] > 0.3 and abs(n[16, 24, 1]) < 1e-6  # right flank leans to +x: red
    assert n[24, 16, 1] < -0.3 and n[16, 8, 0] < -0.3


@pytest.mark.parametrize("method", STENCILS)
def test_paraboloid_is_exact_for_every_stencil(method):
    r, c = np.mgrid[0:40, 0:50].astype(np.float64) + 0.5
    cx, cr, a = 25.0, 20.0, 0.01
    h = a * ((c - cx) ** 2 + (r - cr) ** 2)
    truth = _normal(2 * a * (c - cx), -2 * a * (r - cr))
    n = height_to_normals(h, method=method)
    assert angular_error_deg(n[3:-3, 3:-3], truth[3:-3, 3:-3]).max() < 1e-4


# The discrete stencils' exact response to sin(w x) is a known gain; the implementation must match it.
GAINS = {
    "central": lambda w: np.sin(w) / w,
    "central4": lambda w: (8 * np.sin(w) - np.sin(2 * w)) / (6 * w),
    "sobel": lambda w: np.sin(w) / w * (1 + np.cos(w)) / 2,
    "scharr": lambda w: np.sin(w) / w * (10 + 6 * np.cos(w)) / 16,
    "spectral": lambda w: 1.0,
}


@pytest.mark.parametrize("method", list(DERIVATIVE_METHODS))
@pytest.mark.parametrize("k", [1 / 64, 1 / 8, 0.4])
def test_product_sinusoid_response_matches_the_stencil_gain(method, k):
    size = 200
    h, _ = sinusoid_field(size, k, slope_deg=30, kind="product")
    w = 2 * np.pi * max(1, round(k * size)) / size
    x = np.arange(size) + 0.5
    amplitude = np.tan(np.radians(30)) / w
    # along each axis the derivative gains g(w); across the smoothing stencils gain s(w) on sin
    g = GAINS[method](w) if method != "sobel" and method != "scharr" else np.sin(w) / w
    s_cross = {"sobel": (1 + np.cos(w)) / 2, "scharr": (10 + 6 * np.cos(w)) / 16}.get(method, 1.0)
    dh_dx = g * s_cross * amplitude * w * np.cos(w * x)[None, :] * np.sin(w * x)[:, None]
    dh_dy = -g * s_cross * amplitude * w * np.sin(w * x)[None, :] * np.cos(w * x)[:, None]
    predicted = _normal(dh_dx, dh_dy)
    n = height_to_normals(h, method=method, edges="wrap")
    assert angular_error_deg(n, predicted).max() < 2e-4  # float32 rounding only (measured ~3e-5 deg)


def test_issue_accuracy_targets_on_the_45_degree_sinusoid():
    """central <= 0.15 deg, central4 <= 0.02 deg mean at 1/32 cycles per texel, interior texels."""
    h, n_true = sinusoid_field(256, 1 / 32, slope_deg=45)
    errors = {m: interior_error(height_to_normals(h, method=m, edges="wrap"), n_true).mean() for m in STENCILS}
    # central's gain sin(w)/w at w = 2 pi/32 predicts 0.146 deg; central4's 0.0011 deg
    assert errors["central"] <= 0.15
    assert errors["central4"] <= 0.02
    assert errors["central4"] < errors["central"] / 50


@pytest.mark.parametrize("k", [1 / 32, 1 / 6, 0.45])
@pytest.mark.parametrize("kind", ["x", "y", "product"])
def test_spectral_is_exact_on_tileable_input_below_nyquist(k, kind):
    h, n_true = sinusoid_field(256, k, kind=kind)
    n = height_to_normals(h, method="spectral")
    assert angular_error_deg(n, n_true).max() <= 1e-4  # everywhere: no edge for a periodic map


def test_spectral_odd_and_non_square_sizes():
    h, n_true = sinusoid_field(45, 4 / 45, kind="product", height=45)
    assert angular_error_deg(height_to_normals(h, method="spectral"), n_true).max() < 1e-4
    r, c = np.mgrid[0:30, 0:51] + 0.5
    h = np.sin(2 * np.pi * 3 * c / 51) + np.cos(2 * np.pi * 2 * r / 30)
    truth = _normal(2 * np.pi * 3 / 51 * np.cos(2 * np.pi * 3 * c / 51), 2 * np.pi * 2 / 30 * np.sin(2 * np.pi * 2 * r / 30))
    assert angular_error_deg(height_to_normals(h, method="spectral"), truth).max() < 1e-4


def test_gaussian_bump_errors_order_as_the_methods_do():
    r, c = np.mgrid[0:128, 0:128] + 0.5
    sigma, a = 6.0, 4.0
    g = a * np.exp(-((c - 64) ** 2 + (r - 64) ** 2) / (2 * sigma**2))
    truth = _normal(-g * (c - 64) / sigma**2, g * (r - 64) / sigma**2)
    err = {m: angular_error_deg(height_to_normals(g, method=m), truth).mean() for m in DERIVATIVE_METHODS}
    assert err["central4"] < err["central"] / 10
    assert err["central"] < err["sobel"]
    assert err["spectral"] < 1e-3  # the bump is ~0 at the borders, so it is effectively periodic
    # central's leading error term is h'''/6 per texel: ~ a/sigma^3; here well under half a degree
    assert err["central"] < 0.5


def test_wrap_makes_the_output_tile_seamlessly():
    h, n_true = sinusoid_field(64, 3 / 64, kind="product")
    for method in STENCILS:
        n = height_to_normals(h, method=method, edges="wrap")
        tiled = height_to_normals(np.tile(h, (3, 3)), method=method, edges="clamp")[64:128, 64:128]
        assert np.allclose(n, tiled, atol=1e-6)
    # and the first/last columns are as accurate as the interior
    n = height_to_normals(h, method="central4", edges="wrap")
    e = angular_error_deg(n, n_true)
    assert e[:, [0, -1]].max() <= e.max() + 1e-9 and e.max() < 0.02


def test_clamp_and_mirror_edges_are_defined():
    h = np.tile(np.arange(8, dtype=np.float64), (3, 1))
    clamp = height_to_normals(h, edges="clamp")
    # clamp repeats the border texel: a one-sided difference at half weight, slope 0.5
    assert np.allclose(clamp[:, 0], np.array([-0.5, 0, 1]) / np.linalg.norm([-0.5, 0, 1]), atol=1e-6)
    mirror = height_to_normals(h, edges="mirror")
    assert np.allclose(mirror[:, 0], clamp[:, 0], atol=1e-6)  # symmetric mirror repeats the edge texel
    assert np.isfinite(height_to_normals(h, edges="wrap")).all()


def test_tiny_and_odd_sizes_are_defined():
    for shape in [(1, 1), (1, 7), (7, 1), (2, 3), (5, 4)]:
        h = np.arange(np.prod(shape), dtype=np.float64).reshape(shape)
        for method in DERIVATIVE_METHODS:
            n = height_to_normals(h, method=method, edges="wrap" if method == "spectral" else "clamp")
            assert n.shape == shape + (3,) and np.isfinite(n).all()
            assert np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-6)
    assert height_to_normals(np.zeros((1, 1))).tolist() == [[[0, 0, 1]]]
    row = height_to_normals(np.arange(7.0)[None, :])
    assert np.allclose(row[0, 3], np.array([-1, 0, 1]) / np.sqrt(2), atol=1e-6)  # a 1xN map still has x slope


def test_y_down_negates_green_only():
    h, _ = sinusoid_field(32, 1 / 8, kind="product")
    up = height_to_normals(h)
    down = height_to_normals(h, y_down=True)
    assert np.array_equal(down[..., 1], -up[..., 1])
    assert np.array_equal(down[..., [0, 2]], up[..., [0, 2]])


def test_strength_and_physical_units():
    assert slope_multiplier(None) == 1.0
    assert slope_multiplier(3.0) == 3.0
    # 0.05 world units of height over a 2-unit-wide map of 1024 texels: 0.05 * 1024 / 2
    assert slope_multiplier(height_range=0.05, map_size=2.0, width=1024) == pytest.approx(25.6)
    with pytest.raises(OptionError, match="go together"):
        slope_multiplier(height_range=0.05, width=10)
    with pytest.raises(OptionError, match="not both"):
        slope_multiplier(2.0, 0.05, 2.0, width=10)
    with pytest.raises(OptionError, match="strength.*beyond"):
        slope_multiplier(1e300)
    with pytest.raises(OptionError, match="height_range.*beyond"):
        slope_multiplier(height_range=1e9, map_size=1e-3, width=1024)
    assert slope_multiplier(-1e6) == -1e6


def test_unknown_method_lists_valid_names():
    with pytest.raises(OptionError, match="valid: central, central4, sobel, scharr, spectral"):
        get_method("prewitt")
    with pytest.raises(OptionError, match="^edges: .*needs edges wrap"):
        height_to_normals(np.zeros((4, 4)), method="spectral", edges="clamp")


def test_non_finite_heights_error_or_fill():
    h = np.zeros((4, 5), np.float32)
    h[2, 3] = np.nan
    h[3, 0] = np.inf
    with pytest.raises(InputError, match="2 non-finite height texels, the first at row 2, column 3"):
        check_finite_heights(h)
    h[1, 3] = 7.0
    h[2, 2] = h[2, 4] = h[3, 3] = 7.0  # every nearest neighbour of (2, 3) holds 7
    filled = check_finite_heights(h, "fill")
    assert np.isfinite(filled).all() and filled[2, 3] == 7.0 and filled[3, 0] in (0.0, 7.0)
    with pytest.raises(InputError, match="nothing to fill from"):
        check_finite_heights(np.full((2, 2), np.nan), "fill")


def test_fused_encoder_matches_the_reference_encoding():
    h, _ = sinusoid_field(64, 1 / 16, kind="product")
    n = height_to_normals(h, method="central4")
    for depth, m in (("8", 255), ("16", 65535)):
        stored = encode_normal_map(h, method="central4", depth=depth)
        # the fused path stores exactly the bytes of the library's own encoding and rounding
        assert np.array_equal(stored, quantise(encode_vectors(n), depth))
        reference = np.clip(np.floor(m * (0.5 * n.astype(np.float64) + 0.5) + 0.5), 0, m)
        assert np.abs(stored.astype(np.int64) - reference).max() <= 1  # float64 ties may round the other way
    rg = encode_normal_map(h, method="central4", depth="half", channels="rg")
    assert rg.shape == (64, 64, 2) and np.array_equal(rg, encode_vectors(n[..., :2]))
    signed = encode_normal_map(h, method="central4", depth="float", signed=True)
    assert np.allclose(signed, n, atol=1e-6)


def test_dequantize_brings_8_bit_terracing_under_one_degree():
    h, strength, n_true = smooth_unit_field(512, cycles=2, slope_deg=30)
    hq = (np.floor(h * 255 + 0.5) / 255).astype(np.float32)
    raw = interior_error(height_to_normals(hq, strength=strength), n_true).mean()
    smooth = dequantise_heights(hq, 255)
    fixed = interior_error(height_to_normals(smooth, strength=strength), n_true).mean()
    assert raw > 2.0  # terracing: the issue measured 3.75 deg on its field
    assert fixed < 1.0
    assert np.array_equal(np.floor(smooth * 255 + 0.5), np.floor(hq * 255 + 0.5))  # stays in its levels
    h16 = (np.floor(h * 65535 + 0.5) / 65535).astype(np.float32)
    assert interior_error(height_to_normals(h16, strength=strength), n_true).mean() < 0.05


def test_auto_method_takes_the_cheapest_within_tolerance():
    from bakekit.height import choose_method

    smooth, n_smooth = sinusoid_field(256, 1 / 64, kind="product")
    method, estimate = choose_method(smooth, 1.0, "clamp", tolerance=0.1)
    true_error = interior_error(height_to_normals(smooth, method="central"), n_smooth).mean()
    assert method == "central" and true_error <= estimate <= 0.1  # the estimate is conservative here
    assert choose_method(smooth, 1.0, "clamp", tolerance=0.01)[0] == "central4"
    busy, n_busy = sinusoid_field(256, 1 / 16, kind="product")
    method, estimate = choose_method(busy, 1.0, "wrap", tolerance=0.1)
    assert method == "central4"  # central's error here (0.6 deg) is far over 0.1
    assert interior_error(height_to_normals(busy, method="central4", edges="wrap"), n_busy).mean() <= 2 * estimate
    with pytest.raises(OptionError, match="tolerance"):
        choose_method(smooth, 1.0, "clamp", tolerance=float("nan"))


@pytest.mark.parametrize("depth, dtype", [("8", np.uint8), ("16", np.uint16)])
def test_integer_heights_convert_as_the_reader_does(tmp_path, depth, dtype):
    """``bakekit normal`` reads the stored samples and makes them float32 itself (block by block when it
    streams): the same bits as OpenImageIO's float read, for every sample value; and normal_rows on the
    integers gives the normals of the float heights."""
    from bakekit.height import heights_as_float, height_to_normals, normal_rows
    from bakekit.io.images import read_image, write_image

    top = np.iinfo(dtype).max
    v = np.arange(top + 1, dtype=np.float64).reshape(-1, 16 if top == 255 else 256) / top
    write_image(tmp_path / "h.png", v.astype(np.float32), depth=depth)
    as_float = read_image(tmp_path / "h.png").pixels[..., 0]
    native = read_image(tmp_path / "h.png", native=True).pixels[..., 0]
    assert native.dtype == dtype
    assert heights_as_float(native).tobytes() == as_float.tobytes()
    rows = normal_rows(native, strength=40.0, edges="wrap")
    got = np.concatenate([np.stack(rows(r0, min(len(native), r0 + 5)), -1) for r0 in range(0, len(native), 5)])
    assert got.tobytes() == height_to_normals(as_float, strength=40.0, edges="wrap").tobytes()
