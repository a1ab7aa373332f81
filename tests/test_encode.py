"""Encoding of vectors into pixels and quantisation (CONVENTIONS.md §2)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bakekit.encode import (angular_error_deg, check_depth, decode_vectors, dequantised_value, encode_vectors,
                            linear_to_srgb, normalise_vectors, quantise, srgb_to_linear)
from bakekit.errors import OptionError


def test_flat_normal_is_128_128_255_and_32768_32768_65535():
    flat = encode_vectors(np.array([[0.0, 0.0, 1.0]]))
    assert quantise(flat, "8").tolist() == [[128, 128, 255]]
    assert quantise(flat, "16").tolist() == [[32768, 32768, 65535]]


def test_quantise_rounds_not_truncates():
    # max * x + 0.5 floored: 0.5/255 rounds up to 1, just below rounds down
    x = np.array([0.5 / 255 + 1e-6, 0.5 / 255 - 1e-6, 1.0, 0.0, 1.2, -0.3, np.nan], dtype=np.float32)
    assert quantise(x, "8").tolist() == [1, 0, 255, 0, 255, 0, 0]


def test_8_bit_rounding_error_is_half_a_level(rng):
    n = normalise_vectors(rng.normal(size=(20000, 3)) * [1, 1, 0.3] + [0, 0, 1])
    n[:, 2] = np.abs(n[:, 2])
    decoded = decode_vectors(dequantised_value(quantise(encode_vectors(n), "8"), "8"))
    err = angular_error_deg(decoded, n)
    # rounding to 1/255 in [0,1] is +-1/255 in n per component: about 0.16 deg mean (CONVENTIONS.md §2: 0.17)
    assert 0.12 < err.mean() < 0.19
    trunc = np.floor(encode_vectors(n) * 255) / 255
    assert angular_error_deg(decode_vectors(trunc), n).mean() > 1.6 * err.mean()


def test_signed_encoding_keeps_values():
    v = np.array([[-1.0, 0.25, 0.5]])
    assert np.array_equal(encode_vectors(v, signed=True), v.astype(np.float32))
    assert np.allclose(decode_vectors(v, signed=True, normalise=False), v)


def test_two_channel_decode_rebuilds_z():
    n = normalise_vectors(np.array([[0.3, -0.4, 0.8], [0.0, 0.0, 1.0]]))
    rg = encode_vectors(n[:, :2])
    assert np.allclose(decode_vectors(rg), n, atol=1e-6)


def test_zero_and_nan_vectors_never_nan():
    v = np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 0.0], [np.inf, 0, 0]])
    out = normalise_vectors(v, fallback=(0.0, 0.0, 1.0))
    assert np.isfinite(out).all()
    assert out.tolist() == [[0, 0, 1]] * 3


def test_bad_depth_lists_valid_names():
    with pytest.raises(OptionError, match="valid: 8, 16, half, float"):
        check_depth("12")


@settings(max_examples=200, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.01, 1))
def test_round_trip_16_bit_is_within_two_thousandths_of_a_degree(x, y, z):
    n = normalise_vectors(np.array([x, y, z]))
    back = decode_vectors(dequantised_value(quantise(encode_vectors(n), "16"), "16"))
    # half a level, 1/65535 of n per component, at most ~0.0013 deg off axis
    assert angular_error_deg(back, n) < 0.0015


def test_angular_error_is_accurate_for_tiny_angles():
    a = np.array([1.0, 0.0, 0.0])
    b = np.array([np.cos(1e-9), np.sin(1e-9), 0.0])
    assert angular_error_deg(a, b) == pytest.approx(np.degrees(1e-9), rel=1e-6)


def test_srgb_transfer_known_values_round_trip_and_linear_segment():
    # IEC 61966-2-1: srgb = 12.92 x below 0.0031308, else 1.055 x^(1/2.4) - 0.055
    assert linear_to_srgb(np.float32(0.0)) == 0.0 and srgb_to_linear(np.float32(0.0)) == 0.0
    assert abs(linear_to_srgb(np.float32(1.0)) - 1.0) < 1e-6 and abs(srgb_to_linear(np.float32(1.0)) - 1.0) < 1e-6
    assert abs(float(linear_to_srgb(np.float32(0.5))) - 0.7353569830524495) < 1e-6  # float32 precision
    assert abs(float(srgb_to_linear(np.float32(0.7353569830524495))) - 0.5) < 1e-6
    low = np.array([0.0, 1e-4, 0.001, 0.003], dtype=np.float32)  # all below the 0.0031308 knee
    np.testing.assert_allclose(linear_to_srgb(low), low * np.float32(12.92), rtol=1e-6)
    np.testing.assert_allclose(srgb_to_linear(low * np.float32(12.92)), low, rtol=1e-6)
    x = np.linspace(0.0, 1.0, 1001, dtype=np.float32)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=2e-6)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(x)), x, atol=2e-6)
    assert linear_to_srgb(x).dtype == np.float32 and srgb_to_linear(x).dtype == np.float32
    # outside [0, 1] clamps
    assert linear_to_srgb(np.float32(2.0)) == linear_to_srgb(np.float32(1.0))
    assert srgb_to_linear(np.float32(-0.5)) == 0.0


def test_decode_vectors_y_down_leaves_the_input_and_float32_agrees():
    rng = np.random.default_rng(7)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    signed = n.copy()
    flipped = decode_vectors(signed, signed=True, y_down=True)
    np.testing.assert_array_equal(signed, n)  # the caller's array is untouched
    np.testing.assert_allclose(flipped, n * [1, -1, 1], atol=1e-15)
    pixels = encode_vectors(n).astype(np.float32)
    v64 = decode_vectors(pixels, y_down=True)
    v32 = decode_vectors(pixels, y_down=True, dtype=np.float32)
    assert v32.dtype == np.float32 and v64.dtype == np.float64
    np.testing.assert_allclose(v32, v64, atol=1e-6)
    np.testing.assert_allclose(angular_error_deg(v32, n * [1, -1, 1], dtype=np.float32), 0, atol=2e-2)
