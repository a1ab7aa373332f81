"""bakekit cubemap: the face table, layouts, resampling against analytic environments, files and failures.

Tolerances come from the interpolation error of each filter on a panorama with pixel spacings
``h_lon = 2 pi / W`` and ``h_lat = pi / H`` (radians): for an environment whose second derivatives along
great circles are at most ``M2``, bilinear interpolation errs by at most ``(h_lon^2 + h_lat^2) M2 / 8`` (plus
float32 rounding), nearest by the gradient times half a texel diagonal.
"""
from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from conftest import assert_one_line_error
from hypothesis import given, settings
from hypothesis import strategies as st

from bakekit import conventions as cv
from bakekit import cubemap as cm
from bakekit import sampling
from bakekit.bakes.cubemap import bake_cubemap, read_cube
from bakekit.encode import linear_to_srgb, sanitise_radiance, srgb_to_linear
from bakekit.errors import InputError, OptionError
from bakekit.io.images import read_image, write_image

B = np.array([0.3, -0.5, 0.8])  # |B| < 1


def linear_env(d):
    """f(d) = 1 + B.d on unit directions: |grad| <= |B| < 1, second derivatives along great circles <= 1."""
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return (1.0 + d @ B)[..., None]


def colour_env(d):
    """Three smooth channels (second derivatives <= 2), for orientation checks."""
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.stack([1 + 0.5 * d[..., 0], 1 + 0.5 * d[..., 1] + 0.25 * d[..., 0] * d[..., 2], 1 + 0.5 * d[..., 2]], -1)


def make_pano(fn, h, w, convention="openexr"):
    xf = (np.arange(w) + 0.5) / w
    yf = (np.arange(h) + 0.5) / h
    d = cv.latlong_to_direction(xf[None, :], yf[:, None], convention)
    return fn(d).astype(np.float32)


def truth_faces(fn, n):
    return np.stack([fn(cv.face_directions(k, n)) for k in range(6)]).astype(np.float32)


def bilinear_bound(h, w, m2=1.0):
    return ((2 * math.pi / w) ** 2 + (math.pi / h) ** 2) * m2 / 8 + 1e-5


# --- the table ------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 5, 16])
def test_face_texel_centres_select_their_own_face_and_texel(n):
    for k in range(6):
        d = cv.face_directions(k, n)
        face, s, t = cv.direction_to_cube_face(d)
        assert (face == k).all()
        centres = (np.arange(n) + 0.5) / n
        np.testing.assert_allclose(s, np.broadcast_to(centres[None, :], (n, n)), atol=1e-12)
        np.testing.assert_allclose(t, np.broadcast_to(centres[:, None], (n, n)), atol=1e-12)


def test_table_8_19_rows_as_documented():
    # +X texel (i, j) looks along (1, -tc, -sc); row 0 of the side faces looks up (+Y), of +Y towards -Z.
    d = cv.cube_face_direction(0, 0.25, 0.5)
    np.testing.assert_allclose(d, [1, -0.5, -0.25])
    for k in (0, 1, 4, 5):
        assert cv.face_directions(k, 8)[0, :, 1].min() > 0  # row 0 looks up
    assert cv.face_directions(2, 8)[0, :, 2].max() < 0  # +Y row 0 towards -Z
    assert cv.face_directions(3, 8)[0, :, 2].min() > 0  # -Y row 0 towards +Z


def test_ties_on_edges_and_corners_go_z_then_y_then_x():
    face, s, t = cv.direction_to_cube_face(np.array([[1, 1, 1], [1, 1, 0], [-1, 0, -1], [0, -1, 1], [0, 0, 0.0]]))
    assert face.tolist() == [4, 2, 5, 4, 4]
    assert np.isfinite(s).all() and np.isfinite(t).all()


def _edge_partner(k, i, j, n):
    """Where the texel one step off face k's edge lands: the neighbour's (face, i, j)."""
    f2, i2, j2 = sampling.edge_texel(n, np.array([k]), np.array([i]), np.array([j]))
    return int(f2[0]), int(i2[0]), int(j2[0])


@pytest.mark.parametrize("n", [1, 2, 7])
def test_every_edge_texel_meets_an_edge_texel_of_the_neighbour(n):
    """Adjacent faces agree along every shared edge: stepping off an edge lands on the neighbour's edge
    texel whose centre is one texel away, and stepping back returns (a bijection on each of the 12 edges)."""
    pairs = set()
    for k in range(6):
        for step in range(n):
            for i, j in ((-1, step), (n, step), (step, -1), (step, n)):
                f2, i2, j2 = _edge_partner(k, i, j, n)
                assert f2 != k
                assert i2 in (0, n - 1) or j2 in (0, n - 1)
                a = cv.face_directions(k, n)[min(max(j, 0), n - 1), min(max(i, 0), n - 1)]
                b = cv.face_directions(f2, n)[j2, i2]
                # the two edge texel centres are one texel apart (2/N on the cube, at most 90 degrees)
                angle = math.degrees(math.acos(np.clip(a @ b, -1, 1)))
                assert angle <= max(90.0 / n, 1e-9) + 1e-6
                pairs.add((k, f2))
    assert len(pairs) == 24  # each of the 12 edges seen from both sides


def test_adjacent_faces_agree_along_shared_edges_in_value():
    n = 64
    faces = truth_faces(colour_env, n)
    # seamless bilinear exactly at edge directions equals the mean across the edge, close to both sides
    rng = np.random.default_rng(3)
    d = rng.normal(size=(5000, 3))
    ax = np.argmax(np.abs(d), axis=1)
    other = (ax + 1 + rng.integers(0, 2, size=len(d))) % 3
    d[np.arange(len(d)), other] = np.sign(d[np.arange(len(d)), other] + 1e-12) * np.abs(d[np.arange(len(d)), ax])
    gap = np.abs(cm.sample_cube(faces, d, "nearest") - colour_env(d)).max()
    assert gap < 2.5 / n  # one texel of a gradient <= 1.2


# --- OpenEXR's cube orientation -------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 3, 8])
def test_exr_cube_flips_match_openexr_face_directions(n):
    faces = truth_faces(colour_env, n)
    exr = cm.faces_to_exr_cube(faces)
    for k in range(6):
        expected = colour_env(cm.exr_cube_face_direction(k, n))
        np.testing.assert_allclose(exr[k * n:(k + 1) * n], expected, atol=1e-6)
    np.testing.assert_array_equal(cm.exr_cube_to_faces(exr), faces)


# --- layouts --------------------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["hcross", "vcross", "hstrip", "vstrip"])
def test_layout_round_trip_is_exact(layout, rng):
    faces = rng.random((6, 5, 5, 3)).astype(np.float32)
    img = cm.faces_to_layout(faces, layout)
    lay = cm.LAYOUTS[layout]
    assert img.shape == (lay.rows * 5, lay.columns * 5, 3)
    np.testing.assert_array_equal(cm.layout_to_faces(img, layout), faces)


@pytest.mark.parametrize("layout", ["hcross", "vcross"])
def test_crosses_are_continuous_across_every_inner_edge(layout):
    n = 32
    img = cm.faces_to_layout(truth_faces(colour_env, n), layout)
    lay = cm.LAYOUTS[layout]
    occupied = {(c, r) for _, c, r, _ in lay.cells}
    step = 1.3 * 2.0 / n  # the largest jump between neighbouring texels of a gradient-1 environment
    checked = 0
    for c, r in occupied:
        if (c + 1, r) in occupied:
            jump = np.abs(img[r * n:(r + 1) * n, (c + 1) * n] - img[r * n:(r + 1) * n, (c + 1) * n - 1]).max()
            assert jump < step, (c, r, "right", jump)
            checked += 1
        if (c, r + 1) in occupied:
            jump = np.abs(img[(r + 1) * n, c * n:(c + 1) * n] - img[(r + 1) * n - 1, c * n:(c + 1) * n]).max()
            assert jump < step, (c, r, "down", jump)
            checked += 1
    assert checked == 5


def test_layout_of_wrong_size_is_an_error():
    with pytest.raises(InputError, match="not a hcross"):
        cm.layout_to_faces(np.zeros((30, 41, 3), np.float32), "hcross", "x.png")


# --- panorama conventions -------------------------------------------------------------------------


def test_panorama_conventions_table():
    table = {"openexr": ([0, 0, 1], [-1, 0, 0]), "mirrored": ([0, 0, 1], [1, 0, 0]),
             "x-centre": ([1, 0, 0], [0, 0, 1]), "z-up": ([1, 0, 0], [0, 0, 1])}
    for name, (centre, quarter_right) in table.items():
        np.testing.assert_allclose(cv.latlong_to_direction(0.5, 0.5, name), centre, atol=1e-12)
        np.testing.assert_allclose(cv.latlong_to_direction(0.75, 0.5, name), quarter_right, atol=1e-12)
        np.testing.assert_allclose(cv.latlong_to_direction(0.3, 0.0, name), [0, 1, 0], atol=1e-12)


def test_openexr_convention_is_imfenvmap_with_texel_centres():
    # ImfEnvmap: lon = -2 pi (x/W - 0.5), lat = -pi (y/H - 0.5), dir = (sin lon cos lat, sin lat, cos lon cos lat)
    x, y = 0.1234, 0.3456
    lon, lat = -2 * math.pi * (x - 0.5), -math.pi * (y - 0.5)
    expected = [math.sin(lon) * math.cos(lat), math.sin(lat), math.cos(lon) * math.cos(lat)]
    np.testing.assert_allclose(cv.latlong_to_direction(x, y), expected, atol=1e-12)


def test_z_up_is_blender_cycles_formula_through_the_gltf_axis_map():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(100, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    bx, by, bz = d[:, 0], -d[:, 2], d[:, 1]  # bakekit -> Blender
    u = 0.5 - np.arctan2(by, bx) / (2 * np.pi)  # Cycles direction_to_equirectangular
    v_up = 1 - np.arccos(bz) / np.pi
    x, y = cv.direction_to_latlong(d, "z-up")
    np.testing.assert_allclose(np.mod(u, 1), x, atol=1e-12)
    np.testing.assert_allclose(1 - v_up, y, atol=1e-12)
    np.testing.assert_allclose(cv.latlong_to_direction(x, y, "z-up"), cv.latlong_to_direction(x, y, "x-centre"),
                               atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.floats(0, 1, exclude_max=True), st.floats(0, 1), st.sampled_from(cv.PANORAMA_CONVENTIONS))
def test_latlong_round_trip(x, y, convention):
    d = cv.latlong_to_direction(x, y, convention)
    x2, y2 = cv.direction_to_latlong(d, convention)
    assert abs(y2 - y) < 1e-9
    if 1e-6 < y < 1 - 1e-6:  # longitude is undefined at the poles
        assert min(abs(x2 - x), 1 - abs(x2 - x)) < 1e-9


# --- resampling panoramas -------------------------------------------------------------------------


@pytest.mark.parametrize("convention", cv.PANORAMA_CONVENTIONS)
def test_latlong_to_faces_bilinear_within_the_interpolation_bound(convention):
    h, w, n = 128, 256, 48
    env = cm.Environment("latlong", make_pano(linear_env, h, w, convention), convention)
    faces = cm.environment_to_faces(env, n, "bilinear")
    err = np.abs(faces - truth_faces(linear_env, n)).max()
    assert err <= bilinear_bound(h, w)


def test_filters_error_order_and_bounds():
    h, w, n = 128, 256, 32
    env = cm.Environment("latlong", make_pano(linear_env, h, w))
    truth = truth_faces(linear_env, n)
    err = {f: np.abs(cm.environment_to_faces(env, n, f) - truth).max() for f in ("nearest", "bilinear", "bicubic")}
    half_diagonal = 0.5 * math.hypot(2 * math.pi / w, math.pi / h)
    assert err["nearest"] <= np.linalg.norm(B) * half_diagonal + 1e-6
    assert err["bilinear"] <= bilinear_bound(h, w)
    assert err["bicubic"] < 0.25 * err["bilinear"]


def test_bilinear_error_falls_as_h_squared():
    errs = []
    for h in (32, 64, 128):
        env = cm.Environment("latlong", make_pano(colour_env, h, 2 * h))
        errs.append(np.abs(cm.environment_to_faces(env, 16, "bilinear") - truth_faces(colour_env, 16)).max())
    assert errs[1] < 0.35 * errs[0] and errs[2] < 0.35 * errs[1]


def test_area_filter_integrates_the_texel_instead_of_aliasing():
    # A fine ripple (period 12 degrees of longitude) seen by 8x8 faces: point sampling aliases, area averages.
    def ripple(d):
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        lon = np.arctan2(d[..., 0], d[..., 2])
        return (1.0 + 0.5 * np.cos(30 * lon) * (1 - d[..., 1] ** 2) ** 8)[..., None]

    h, w, n = 256, 512, 8
    env = cm.Environment("latlong", make_pano(ripple, h, w))
    # the texel mean, by brute force: 32 x 32 solid-angle-weighted samples per texel of the analytic function
    off = cm._subsample_offsets(32)
    mean = []
    for k in range(6):
        d, wgt = cm._face_grid(k, n, slice(0, n), off)
        mean.append((ripple(d)[..., 0] * wgt).sum(-1) / wgt.sum(-1))
    mean = np.stack(mean)[..., None]
    err_area = np.abs(cm.environment_to_faces(env, n, "area") - mean).max()
    err_point = np.abs(cm.environment_to_faces(env, n, "bilinear") - mean).max()
    assert err_area < 0.02
    assert err_point > 5 * err_area


def test_area_is_bilinear_where_output_texels_are_no_larger_than_source_texels():
    # a face texel at the centre spans 2/N radians, a panorama texel 2 pi / W: k = 1 once N >= W / pi
    env = cm.Environment("latlong", make_pano(colour_env, 64, 128))
    np.testing.assert_array_equal(cm.environment_to_faces(env, 41, "area"),
                                  cm.environment_to_faces(env, 41, "bilinear"))


def test_meridian_wraps_and_poles_are_filtered_across():
    h, w = 64, 128
    pano = make_pano(colour_env, h, w)
    env = cm.Environment("latlong", pano)
    eps = 1e-7
    # -Z is the seam in OpenEXR's convention: both sides of it agree
    left = env.sample(np.array([[eps, 0.1, -1.0]]), "bilinear")
    right = env.sample(np.array([[-eps, 0.1, -1.0]]), "bilinear")
    np.testing.assert_allclose(left, right, atol=1e-5)
    np.testing.assert_allclose(left, colour_env(np.array([[0, 0.1, -1.0]])), atol=bilinear_bound(h, w, 2))
    for filt in ("bilinear", "bicubic"):
        for pole in ([0, 1, 0], [0, -1, 0]):
            got = env.sample(np.array([pole], float), filt)
            np.testing.assert_allclose(got, colour_env(np.array([pole], float)), atol=bilinear_bound(h, w, 2))
        # a ring round the pole is continuous: no longitude-dependent jump
        a = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        ring = np.stack([1e-3 * np.cos(a), np.ones_like(a), 1e-3 * np.sin(a)], -1)
        vals = env.sample(ring, filt)
        assert np.ptp(vals, axis=0).max() < 1e-2


def test_odd_width_and_non_2_to_1_panoramas():
    for h, w in ((63, 127), (64, 64), (40, 240)):
        env = cm.Environment("latlong", make_pano(linear_env, h, w))
        assert env.default_face_size() == max(1, round(min(w / 4, h / 2)))
        for filt in ("bilinear", "bicubic"):
            faces = cm.environment_to_faces(env, 16, filt)
            assert np.abs(faces - truth_faces(linear_env, 16)).max() <= bilinear_bound(h, w)


@pytest.mark.parametrize("n", [1, 2])
def test_tiny_faces(n):
    env = cm.Environment("latlong", make_pano(linear_env, 64, 128))
    faces = cm.environment_to_faces(env, n, "bilinear")
    assert faces.shape == (6, n, n, 1)
    np.testing.assert_allclose(faces, truth_faces(linear_env, n), atol=bilinear_bound(64, 128))
    # a 1x1 face looks the same from every direction that selects it
    if n == 1:
        d = np.array([[1, 0.9, -0.9], [1, -0.3, 0.2]])
        np.testing.assert_array_equal(cm.sample_cube(faces, d, "bilinear"), faces[0, 0, 0][None].repeat(2, 0))


def test_latlong_faces_latlong_round_trip():
    h, w = 64, 128
    pano = make_pano(colour_env, h, w)
    env = cm.Environment("latlong", pano)
    faces = cm.environment_to_faces(env, 32, "bilinear")
    back = cm.environment_to_latlong(cm.Environment("cube", faces), w, h, "bilinear")
    # two bilinear resamplings of an environment with second derivatives <= 2: each within its bound
    tol = bilinear_bound(h, w, 2) + (2 * (2 / 32) ** 2) * 2 / 8
    assert np.abs(back - pano).max() <= tol


def test_yaw_turns_the_environment_about_y():
    env = cm.Environment("latlong", make_pano(colour_env, 64, 128), yaw_deg=90.0)
    faces = cm.environment_to_faces(env, 16, "bicubic")
    r = cm.yaw_matrix(90.0)
    truth = np.stack([colour_env(cv.face_directions(k, 16) @ r) for k in range(6)])
    assert np.abs(faces - truth).max() < 2e-3
    np.testing.assert_allclose(cm.yaw_matrix(90.0) @ [0, 0, 1], [1, 0, 0], atol=1e-12)


def test_sphere_map_inverse_and_output():
    s, t = np.meshgrid(np.linspace(0.05, 0.95, 20), np.linspace(0.05, 0.95, 20))
    inside = (2 * s - 1) ** 2 + (2 * t - 1) ** 2 < 0.98
    d = cm.sphere_map_direction(s, t)
    s2, t2 = cv.sphere_map_st(d)
    np.testing.assert_allclose(s2[inside], s[inside], atol=1e-12)
    np.testing.assert_allclose(t2[inside], t[inside], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
    env = cm.Environment("latlong", make_pano(colour_env, 128, 256))
    img = cm.environment_to_sphere(env, 64, "bilinear")
    assert img.shape == (64, 64, 3) and np.isfinite(img).all()
    centre = img[31:33, 31:33].mean(axis=(0, 1))  # the centre reflects back towards the viewer: +Z
    np.testing.assert_allclose(centre, colour_env(np.array([0, 0, 1.0])), atol=0.03)
    top = img[2, 32]  # near the top edge: reflections towards +Y tilt up
    assert top[1] > centre[1]


# --- sample_cube against its own definition -------------------------------------------------------


def test_sample_cube_bilinear_clamps_inside_a_face_seamless_crosses(rng):
    faces = np.zeros((6, 4, 4, 1), np.float32)
    for k in range(6):
        faces[k] = k
    d = np.array([[1.0, 0.999, 0.2]])  # +X, next to its +Y edge
    assert cm.sample_cube(faces, d, "bilinear")[0, 0] == 0.0  # clamp to edge: +X only
    v = cm.sample_cube(faces, d, "bilinear", seamless=True)[0, 0]
    assert 0.0 < v < 2.0  # blends with +Y (2)
    assert cm.sample_cube(faces, np.array([[0.2, 0.3, -1.0]]), "linear")[0, 0] == 5.0  # "linear" is GL's name


def test_bicubic_cube_and_panorama_lookups_reproduce_quadratics_and_never_overshoot(rng):
    # Keys' cubic (a = -1/2) reproduces polynomials up to degree 2 exactly; its clamp to the 4 x 4 taps
    # keeps a step inside [0, 1] where Catmull-Rom alone dips to about -0.07 (both lookups share one helper)
    n = 16
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    quadratic = lambda x, y: (x / n) ** 2 + 0.5 * (y / n) - 0.25 * (x / n) * (y / n)  # noqa: E731
    faces = np.zeros((6, n, n, 1), np.float32)
    faces[0, ..., 0] = quadratic(i, j)
    s, t = rng.uniform(1.5 / n, 13.5 / n, size=(2, 500))  # every tap inside face 0 (+X)
    got = cm.sample_cube(faces, cv.cube_face_direction(0, 2 * s - 1, 2 * t - 1), "bicubic")[:, 0]
    np.testing.assert_allclose(got, quadratic(s * n - 0.5, t * n - 0.5), atol=2e-6)
    pad = 2
    pano = np.zeros((n, 2 * n, 1), np.float32)
    ii, jj = np.meshgrid(np.arange(2 * n), np.arange(n))
    pano[..., 0] = quadratic(ii, jj)
    x, y = rng.uniform(1.5, 2 * n - 2.5, 500) / (2 * n), rng.uniform(1.5, n - 2.5, 500) / n  # taps off the border
    got = sampling.sample_padded_latlong(cm.pad_panorama(pano, pad), pad, x, y, "bicubic")[:, 0]
    np.testing.assert_allclose(got, quadratic(x * 2 * n - 0.5, y * n - 0.5), atol=2e-6)
    step_faces = np.zeros((6, n, n, 1), np.float32)
    step_faces[0, :, n // 2:] = 1.0
    s = np.linspace(0.3, 0.7, 201)
    got = cm.sample_cube(step_faces, cv.cube_face_direction(0, 2 * s - 1, np.zeros_like(s)), "bicubic")
    assert got.min() == 0.0 and got.max() == 1.0 and np.any((got > 0.1) & (got < 0.9))
    step_pano = np.zeros((n, 2 * n, 1), np.float32)
    step_pano[:, n:] = 1.0
    x = np.linspace(0.3, 0.7, 201)
    got = sampling.sample_padded_latlong(cm.pad_panorama(step_pano, pad), pad, x, np.full_like(x, 0.5), "bicubic")
    assert got.min() == 0.0 and got.max() == 1.0 and np.any((got > 0.1) & (got < 0.9))


def test_sample_cube_rejects_bad_shapes_and_names():
    with pytest.raises(InputError):
        cm.sample_cube(np.zeros((5, 4, 4, 3)), np.zeros((1, 3)))
    with pytest.raises(OptionError, match="nearest, bilinear, bicubic"):
        cm.sample_cube(np.zeros((6, 4, 4, 3)), np.ones((1, 3)), "area")


# --- HDR value policy -----------------------------------------------------------------------------


def test_sanitise_policy():
    px = np.array([np.nan, np.inf, -np.inf, -2.0, 1e6, 0.5], np.float32)
    out, counts = sanitise_radiance(px)
    np.testing.assert_array_equal(out, [0, 65504, 0, 0, 65504, 0.5])
    assert counts == {"nan": 1, "inf": 2, "over_half": 1, "negative": 2}
    clean, counts = sanitise_radiance(np.ones(4, np.float32))
    assert not any(counts.values())


def test_srgb_transfer_round_trip():
    x = np.linspace(0, 1, 1001, dtype=np.float32)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=2e-6)
    assert abs(linear_to_srgb(np.float32(0.5)) - 0.7354) < 1e-3


# --- files and the command ------------------------------------------------------------------------


@pytest.fixture
def pano_exr(tmp_path):
    path = tmp_path / "pano.exr"
    write_image(path, make_pano(colour_env, 64, 128), depth="float")
    return path


def test_cli_latlong_to_faces_writes_faces_and_manifest(invoke, tmp_path, pano_exr):
    out = tmp_path / "faces"
    result = invoke("cubemap", pano_exr, "-o", out, "--depth", "float", "--json")
    assert result.exit_code == 0, result.stderr
    assert "guessed" in result.stderr  # the layout was guessed, and said so
    summary = json.loads(result.stdout)
    assert summary["choices"]["from"] == "latlong"
    manifest = json.loads((out / "cubemap.json").read_text())
    assert [f["file"] for f in manifest["faces"]] == [f"{n}.exr" for n in cv.CUBE_FACE_NAMES]
    assert manifest["faces"][0]["target"] == "GL_TEXTURE_CUBE_MAP_POSITIVE_X"
    assert manifest["size"] == 32 and manifest["conventions"]["pano_convention"] == "openexr"
    faces = read_cube(out)
    assert np.abs(faces - truth_faces(colour_env, 32)).max() <= bilinear_bound(64, 128, 2)
    # the same faces without the manifest, found by name
    (out / "cubemap.json").unlink()
    np.testing.assert_array_equal(read_cube(out), faces)


def test_cli_names_and_png_srgb(invoke, tmp_path, pano_exr):
    out = tmp_path / "px"
    result = invoke("cubemap", pano_exr, "-o", out, "--format", "png", "--names", "px", "--size", "16")
    assert result.exit_code == 0, result.stderr
    names = ["cubemap.json"] + [f"{n}.png" for n in ("px", "nx", "py", "ny", "pz", "nz")]
    assert sorted(os.listdir(out)) == sorted(names)
    stored = read_image(out / "pz.png")
    assert stored.depth == "8"
    lin = read_cube(out, linear=False)  # decode sRGB back to linear
    truth = np.clip(truth_faces(colour_env, 16), 0, 1)
    assert np.abs(lin - truth).max() < 0.01
    raw = invoke("cubemap", pano_exr, "-o", tmp_path / "raw", "--format", "png", "--linear", "--size", "16")
    assert raw.exit_code == 0
    assert np.abs(read_cube(tmp_path / "raw") - truth).max() < 0.01


def test_cli_faces_to_crosses_and_back_exactly(invoke, tmp_path, pano_exr):
    faces_dir = tmp_path / "f"
    assert invoke("cubemap", pano_exr, "-o", faces_dir, "--depth", "float").exit_code == 0
    faces = read_cube(faces_dir)
    for layout in ("hcross", "vcross", "hstrip", "vstrip"):
        path = tmp_path / f"{layout}.exr"
        r = invoke("cubemap", faces_dir, "--to", layout, "-o", path, "--depth", "float")
        assert r.exit_code == 0, r.stderr
        np.testing.assert_array_equal(read_cube(path), faces)  # guessed from the aspect ratio
    r = invoke("cubemap", tmp_path / "hcross.exr", "-o", tmp_path / "f2", "--depth", "float")
    assert r.exit_code == 0
    np.testing.assert_array_equal(read_cube(tmp_path / "f2"), faces)


def test_cli_exr_cube_and_latlong_carry_envmap(invoke, tmp_path, pano_exr):
    import OpenEXR

    cube = tmp_path / "cube.exr"
    assert invoke("cubemap", pano_exr, "--to", "exr-cube", "-o", cube, "--depth", "float").exit_code == 0
    with OpenEXR.File(str(cube)) as f:
        assert f.header()["envmap"] == OpenEXR.ENVMAP_CUBE
    faces = read_cube(cube)
    assert faces.shape == (6, 32, 32, 3)
    assert np.abs(faces - truth_faces(colour_env, 32)).max() <= bilinear_bound(64, 128, 2)
    ll = tmp_path / "ll.exr"
    r = invoke("cubemap", cube, "--to", "latlong", "-o", ll, "--depth", "float", "--json")
    assert r.exit_code == 0, r.stderr
    with OpenEXR.File(str(ll)) as f:
        assert f.header()["envmap"] == OpenEXR.ENVMAP_LATLONG
    back = read_image(ll)
    assert back.pixels.shape == (64, 128, 3)
    assert json.loads(r.stdout)["choices"]["from"] == "exr-cube"


def test_cli_sphere_output(invoke, tmp_path, pano_exr):
    out = tmp_path / "sphere.exr"
    assert invoke("cubemap", pano_exr, "--to", "sphere", "-o", out, "--size", "48").exit_code == 0
    pixels = read_image(out).pixels
    assert pixels.shape == (48, 48, 3)
    # each pixel inside the disc shows the environment in its mirror direction (row 0 is t = 1)
    from bakekit.cubemap import sphere_map_direction

    s, t = np.meshgrid((np.arange(48) + 0.5) / 48, 1 - (np.arange(48) + 0.5) / 48)
    inside = (2 * s - 1) ** 2 + (2 * t - 1) ** 2 < 0.8 ** 2
    truth = colour_env(sphere_map_direction(s, t))
    # bilinear's error from the panorama, delta^2 / 8 (|f_xx| + |f_yy|) with delta = pi / 64 and second
    # derivatives <= 2: 1.2e-3
    assert np.abs(pixels - truth)[inside].max() < 1.3e-3


def test_cli_hdr_policy_warns_and_output_is_finite(invoke, tmp_path):
    pano = make_pano(colour_env, 32, 64)
    pano[0, 0] = np.nan
    pano[5, 5] = np.inf
    pano[6, 6] = -3.0
    src = tmp_path / "bad.exr"
    write_image(src, pano, depth="float")
    r = invoke("cubemap", src, "-o", tmp_path / "o", "--from", "latlong")
    assert r.exit_code == 0
    assert "NaN values set to 0" in r.stderr and "negative values set to 0" in r.stderr
    faces = read_cube(tmp_path / "o")
    assert np.isfinite(faces).all() and faces.min() >= 0


def test_cli_upsampling_warns(invoke, tmp_path, pano_exr):
    r = invoke("cubemap", pano_exr, "-o", tmp_path / "o", "--size", "64")
    assert r.exit_code == 0 and "upsample" in r.stderr


def _face_folder(tmp_path, sizes, ext=".exr"):
    folder = tmp_path / "faces_in"
    folder.mkdir()
    for name, n in zip(cv.CUBE_FACE_NAMES, sizes):
        h, w = (n, n) if isinstance(n, int) else n
        write_image(folder / f"{name}{ext}", np.full((h, w, 3), 0.5, np.float32), depth="half")
    return folder


def test_inconsistent_face_sizes_are_an_error(invoke, tmp_path):
    folder = _face_folder(tmp_path, [16, 16, 16, 8, 16, 16])
    r = invoke("cubemap", folder, "-o", tmp_path / "o")
    assert_one_line_error(r, 1, "negy.exr", "faces must match")
    assert not (tmp_path / "o").exists()


def test_non_square_face_and_missing_face(invoke, tmp_path):
    folder = _face_folder(tmp_path, [16, 16, (16, 12), 16, 16, 16])
    assert_one_line_error(invoke("cubemap", folder, "-o", tmp_path / "o"), 1, "posy.exr", "square")
    (folder / "negz.exr").unlink()
    assert_one_line_error(invoke("cubemap", folder, "-o", tmp_path / "o"), 1, "missing", "negz.exr")


def test_error_paths(invoke, tmp_path, pano_exr):
    odd = tmp_path / "odd.exr"
    write_image(odd, np.zeros((40, 50, 3), np.float32), depth="half")
    assert_one_line_error(invoke("cubemap", odd, "-o", tmp_path / "o"), 2, "--from", "40")
    assert_one_line_error(invoke("cubemap", pano_exr, "--to", "exr-cube", "-o", tmp_path / "c.png"), 2, "exr-cube")
    assert_one_line_error(invoke("cubemap", pano_exr, "--to", "hcross", "-o", pano_exr), 2, "overwrite")
    assert_one_line_error(invoke("cubemap", pano_exr, "-o", tmp_path / "o", "--size", "8x4"), 2, "--size")
    assert_one_line_error(invoke("cubemap", tmp_path / "nope.exr", "-o", tmp_path / "o"), 1, "nope.exr")
    assert_one_line_error(invoke("cubemap", "-o", tmp_path / "o"), 2, "--scene")
    assert_one_line_error(invoke("cubemap", pano_exr, "-o", tmp_path / "o.png"), 2, "folder")
    assert not (tmp_path / "o").exists() and not (tmp_path / "c.png").exists()


def test_help_has_examples(invoke):
    r = invoke("cubemap", "--help")
    assert r.exit_code == 0 and "bakekit cubemap sky.exr" in r.stdout


def test_cli_yaw_and_convention(invoke, tmp_path):
    # a mirrored (cmft) panorama read with --pano-convention mirrored gives the true faces; --yaw turns them
    src = tmp_path / "m.exr"
    write_image(src, make_pano(colour_env, 64, 128, "mirrored"), depth="float")
    r = invoke("cubemap", src, "-o", tmp_path / "a", "--pano-convention", "mirrored", "--depth", "float")
    assert r.exit_code == 0, r.stderr
    assert np.abs(read_cube(tmp_path / "a") - truth_faces(colour_env, 32)).max() <= bilinear_bound(64, 128, 2)
    r = invoke("cubemap", src, "-o", tmp_path / "b", "--pano-convention", "mirrored", "--yaw", "-90",
               "--depth", "float", "--filter", "bicubic")
    assert r.exit_code == 0, r.stderr
    rot = cm.yaw_matrix(-90.0)
    truth = np.stack([colour_env(cv.face_directions(k, 32) @ rot) for k in range(6)])
    assert np.abs(read_cube(tmp_path / "b") - truth).max() < 2e-3


def test_cli_radiance_hdr_end_to_end(invoke, tmp_path):
    src = tmp_path / "p.hdr"
    pano = make_pano(colour_env, 64, 128) * 40.0  # radiance well above 1 survives
    write_image(src, pano, depth="float")
    r = invoke("cubemap", src, "-o", tmp_path / "f", "--format", "hdr", "--json")
    assert r.exit_code == 0, r.stderr
    assert all(o["path"].endswith((".hdr", ".json")) for o in json.loads(r.stdout)["outputs"])
    faces = read_cube(tmp_path / "f")
    truth = 40.0 * truth_faces(colour_env, 32)
    # RGBE shares one exponent: the largest channel's mantissa is in [128, 255], so one step is at most
    # 1/128 of it and (truncating) each channel errs by up to a step; twice (the input and the output
    # file), plus the bilinear error
    rel = (np.abs(faces - truth) / truth.max(axis=-1, keepdims=True)).max()
    assert rel < 2 * 2.0 ** -7 + bilinear_bound(64, 128, 2)


def test_cli_explicit_from_that_does_not_fit(invoke, tmp_path, pano_exr):
    assert_one_line_error(invoke("cubemap", pano_exr, "--from", "hcross", "-o", tmp_path / "o"), 1, "not a hcross")
    assert_one_line_error(invoke("cubemap", pano_exr, "--from", "faces", "-o", tmp_path / "o"), 1, "folder")
    assert not (tmp_path / "o").exists()


def test_same_size_cube_conversions_copy_faces_exactly(tmp_path, rng):
    faces = rng.random((6, 8, 8, 3)).astype(np.float32)
    write_image(tmp_path / "c.exr", cm.faces_to_layout(faces, "vcross"), depth="float")
    summary = bake_cubemap(tmp_path / "c.exr", tmp_path / "s.exr", to="hstrip", depth="float")
    assert "copied exactly" in summary.choices["filter"]
    np.testing.assert_array_equal(read_cube(tmp_path / "s.exr"), faces)
    # a smaller cube from a bigger one goes through the (seamless) filter and keeps the mean
    small = bake_cubemap(tmp_path / "c.exr", tmp_path / "small.exr", to="hstrip", size=2, filter="area",
                         depth="float")
    assert small.stats["size"] == 2
    got = read_cube(tmp_path / "small.exr")
    assert abs(got.mean() - faces.mean()) < 0.02


def test_faces_folder_onto_itself_is_refused(invoke, tmp_path, pano_exr):
    folder = tmp_path / "f"
    assert invoke("cubemap", pano_exr, "-o", folder).exit_code == 0
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert_one_line_error(invoke("cubemap", folder, "-o", folder, "--size", "8"), 2, "overwrite")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_depfile_names_every_face(invoke, tmp_path, pano_exr):
    dep = tmp_path / "cube.d"
    assert invoke("cubemap", pano_exr, "-o", tmp_path / "f", "--depfile", dep).exit_code == 0
    text = dep.read_text()
    assert "posx.exr" in text and "cubemap.json" in text and str(pano_exr) in text


_WRAP_PANO = make_pano(colour_env, 32, 64)


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.4, 1.4), st.floats(1e-9, 1e-3), st.sampled_from(cv.PANORAMA_CONVENTIONS),
       st.sampled_from(["bilinear", "bicubic"]))
def test_wrap_continuity_across_the_seam(lat, eps, convention, filt):
    """Two directions either side of the panorama's seam (x/W = 0 = 1) sample to nearly the same value."""
    env = cm.Environment("latlong", _WRAP_PANO, convention)
    y = 0.5 - lat / math.pi
    a = cv.latlong_to_direction(eps, y, convention)
    b = cv.latlong_to_direction(1 - eps, y, convention)
    va, vb = env.sample(np.array([a]), filt), env.sample(np.array([b]), filt)
    # a and b are at most 2 pi (2 eps) radians apart; the environment's slope is <= 1.3 per radian and an
    # interpolant's at most 1.25 times its data's (Catmull-Rom's overshoot; bilinear's is 1)
    assert np.abs(va - vb).max() <= 1.25 * 1.3 * 2 * math.pi * 2 * eps + 2e-6


def test_area_downsampling_far_beyond_16_uses_a_solid_angle_mip():
    # a ripple of 200 periods round the equator, 1024 texels wide, seen by 4x4 faces: k would be
    # ceil((2/4) / (2 pi / 1024)) = 82; 16 x 16 samples of the full panorama alias (measured 0.12), the
    # solid-angle mip keeps the samples seeing every texel
    def ripple(d):
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        lon = np.arctan2(d[..., 0], d[..., 2])
        return (1.0 + 0.5 * np.cos(200 * lon) * (1 - d[..., 1] ** 2) ** 8 + 0.3 * d[..., 1])[..., None]

    env = cm.Environment("latlong", make_pano(ripple, 512, 1024))
    n = 4
    off = cm._subsample_offsets(64)
    mean = []
    for k in range(6):
        d, wgt = cm._face_grid(k, n, slice(0, n), off)
        mean.append((ripple(d)[..., 0] * wgt).sum(-1) / wgt.sum(-1))
    mean = np.stack(mean)[..., None]
    err = np.abs(cm.environment_to_faces(env, n, "area") - mean).max()
    err_point = np.abs(cm.environment_to_faces(env, n, "bilinear") - mean).max()
    assert err < 0.02 * err_point  # measured 0.0021 against 0.31
    coarse = env.coarser()
    assert coarse.pixels.shape == (256, 512, 1)
    # the mip keeps the solid-angle mean of the whole sphere
    lat = np.pi * (0.5 - (np.arange(512) + 0.5) / 512)
    lat2 = np.pi * (0.5 - (np.arange(256) + 0.5) / 256)
    m1 = (env.pixels[..., 0] * np.cos(lat)[:, None]).sum() / (np.cos(lat).sum() * 1024)
    m2 = (coarse.pixels[..., 0] * np.cos(lat2)[:, None]).sum() / (np.cos(lat2).sum() * 512)
    assert abs(m1 - m2) < 1e-3
    # a cube mip too
    faces = cm.environment_to_faces(env, 16, "area")
    cube = cm.Environment("cube", faces)
    assert cube.coarser().pixels.shape == (6, 8, 8, 1)
    assert abs(cube.coarser().pixels.mean() - faces.mean()) < 0.01


@pytest.mark.parametrize("h, w", [(64, 128), (63, 127), (1, 2), (2, 1), (5, 6)])
def test_fast_bilinear_equals_the_general_lookup(h, w, rng):
    """The hot-path bilinear (index wrap, poles through the general path) and the general lookup agree
    to float32 rounding of the coordinates, at the seam and the poles too."""
    p = rng.random((h, w, 3)).astype(np.float32)
    xf = rng.random(5000).astype(np.float32)
    yf = rng.random(5000).astype(np.float32)
    xf[:50], yf[:50] = 0, 0
    yf[50:100] = 1
    xf[100:150] = np.nextafter(np.float32(1), np.float32(0))
    a = sampling.bilinear_latlong(p, xf, yf)
    b = cm.sample_latlong_frac(p, xf.astype(np.float64), yf.astype(np.float64), "bilinear")
    assert np.abs(a - b).max() < 1e-5
