"""bakekit.sampling against analytic truth: what each filter reproduces exactly, addressing laws, and seams.

- bilinear reproduces any function linear in (x, y) between texel centres, bicubic (Keys) any quadratic;
- nearest returns the texel that contains the point;
- wrap is periodic and continuous across the seam, mirror is symmetric about each edge, clamp is flat
  beyond the edge texel's centre;
- a panorama is continuous across the meridian and across the poles;
- seamless cube lookups (bilinear and bicubic) agree on both sides of every shared edge (a property over
  random edge points), and follow their stated rules at the cube's vertices;
- one panorama gives one answer: a scene's background and a cube-map resampling read the same values.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bakekit import conventions as cv
from bakekit import sampling
from bakekit.errors import InputError, OptionError


def _grid_image(h, w, fn, dtype=np.float64):
    """Texel (r, c) holds fn(x, y) at its centre (x, y) = (c + 0.5, r + 0.5)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
    return fn(x, y).astype(dtype)


# ---------------------------------------------------------------------------------------------------
# Images
# ---------------------------------------------------------------------------------------------------


def test_bilinear_reproduces_linear_functions(rng):
    def fn(x, y):
        return 0.3 + 1.7 * x - 0.45 * y

    img = _grid_image(9, 13, fn)
    x = rng.uniform(0.5, 12.5, 2000)  # between the first and last texel centres: no addressing involved
    y = rng.uniform(0.5, 8.5, 2000)
    got = sampling.sample_image(img, x, y, "bilinear")[:, 0]
    np.testing.assert_allclose(got, fn(x, y), rtol=0, atol=1e-12)


def test_bilinear_of_float32_images_is_float32_and_linear_to_its_rounding(rng):
    img = _grid_image(8, 8, lambda x, y: 0.25 * x + 0.125 * y, np.float32)
    x = rng.uniform(0.5, 7.5, 500)
    y = rng.uniform(0.5, 7.5, 500)
    got = sampling.sample_image(img, x, y, "bilinear")
    assert got.dtype == np.float32
    np.testing.assert_allclose(got[:, 0], 0.25 * x + 0.125 * y, rtol=0, atol=4e-6)


def test_bicubic_reproduces_quadratics_and_bilinear_does_not(rng):
    def fn(x, y):
        return 0.5 - 0.2 * x + 0.05 * x * x + 0.03 * x * y - 0.07 * y * y + 0.1 * y

    img = _grid_image(12, 14, fn)
    x = rng.uniform(1.5, 12.5, 2000)  # all 4 x 4 taps inside the image
    y = rng.uniform(1.5, 10.5, 2000)
    cubic = sampling.sample_image(img, x, y, "bicubic")[:, 0]
    np.testing.assert_allclose(cubic, fn(x, y), rtol=0, atol=1e-11)
    linear = sampling.sample_image(img, x, y, "bilinear")[:, 0]
    assert np.abs(linear - fn(x, y)).max() > 1e-3  # the test can tell the filters apart


def test_bicubic_clamped_to_taps_stays_inside_them():
    img = np.zeros((1, 8))
    img[0, 4] = 1.0  # a spike: Catmull-Rom undershoots beside it
    x = np.linspace(0.5, 7.5, 141)
    free = sampling.sample_image(img, x, 0.5, "bicubic")[:, 0]
    held = sampling.sample_image(img, x, 0.5, "bicubic", clamp_to_taps=True)[:, 0]
    assert free.min() < -0.05
    assert held.min() >= 0.0 and held.max() <= 1.0
    assert held.max() == pytest.approx(1.0)


def test_nearest_returns_the_containing_texel(rng):
    img = rng.random((5, 7, 2))
    r = rng.integers(0, 5, 300)
    c = rng.integers(0, 7, 300)
    x = c + rng.uniform(0, 1, 300) * 0.999
    y = r + rng.uniform(0, 1, 300) * 0.999
    np.testing.assert_array_equal(sampling.sample_image(img, x, y, "nearest"), img[r, c])


def test_address_modes_by_value():
    i = np.arange(-5, 9)
    assert sampling.address_index(i, 4, "clamp").tolist() == [0, 0, 0, 0, 0, 0, 1, 2, 3, 3, 3, 3, 3, 3]
    assert sampling.address_index(i, 4, "wrap").tolist() == [3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0]
    # GL_MIRRORED_REPEAT: ... 1 0 | 0 1 2 3 | 3 2 1 0 | 0 ...
    assert sampling.address_index(i, 4, "mirror").tolist() == [3, 3, 2, 1, 0, 0, 1, 2, 3, 3, 2, 1, 0, 0]


@settings(max_examples=60, deadline=None)
@given(st.integers(-1280, 1280).map(lambda k: k / 64), st.integers(-1280, 1280).map(lambda k: k / 64),
       st.integers(-3, 3), st.integers(-3, 3), st.sampled_from(["nearest", "bilinear", "bicubic"]))
def test_wrap_is_periodic(x, y, kx, ky, filter):  # coordinates on a 1/64 grid: x + 6 k is exact
    img = np.random.default_rng(3).random((5, 6, 1))
    a = sampling.sample_image(img, x, y, filter, "wrap")
    b = sampling.sample_image(img, x + 6 * kx, y + 5 * ky, filter, "wrap")
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_wrap_is_continuous_across_the_seam():
    img = np.random.default_rng(4).random((4, 6, 1))
    eps = 1e-9
    for filter in ("bilinear", "bicubic"):
        left = sampling.sample_image(img, 6 - eps, 2.0, filter, "wrap")
        right = sampling.sample_image(img, 6 + eps, 2.0, filter, "wrap")
        np.testing.assert_allclose(left, right, atol=1e-7)
    # at the seam, halfway between the last column's centre and the first's
    mid = sampling.sample_image(img, 0.0, 1.5, "bilinear", "wrap")[0]
    assert mid == pytest.approx(0.5 * (img[1, 5, 0] + img[1, 0, 0]))


@settings(max_examples=60, deadline=None)
@given(st.floats(-5.9, 5.9), st.floats(0.01, 3.99), st.sampled_from(["nearest", "bilinear", "bicubic"]))
def test_mirror_is_symmetric_about_each_edge(x, y, filter):
    img = np.random.default_rng(5).random((4, 6, 1))
    addr = ("mirror", "clamp")
    a = sampling.sample_image(img, x, y, filter, addr)
    if filter == "nearest" and float(x).is_integer():
        return  # a texel boundary: floor picks the right-hand texel on both sides
    np.testing.assert_allclose(a, sampling.sample_image(img, -x, y, filter, addr), atol=1e-12)  # edge x = 0
    np.testing.assert_allclose(a, sampling.sample_image(img, 12 - x, y, filter, addr), atol=1e-12)  # x = W


def test_clamp_is_flat_beyond_the_edge_centre_and_exact():
    img = np.random.default_rng(6).random((3, 5, 2)).astype(np.float32)
    x = np.array([-3.0, 0.0, 0.25, 0.5])
    got = sampling.sample_image(img, x, 1.5, "bilinear", "clamp")
    np.testing.assert_array_equal(got, np.broadcast_to(img[1, 0], (4, 2)))  # a + f (b - a) with a = b is a


def test_bad_names_and_shapes_are_refused():
    with pytest.raises(OptionError, match="valid: nearest, bilinear, bicubic"):
        sampling.sample_image(np.zeros((2, 2)), 0.5, 0.5, "trilinear")
    with pytest.raises(OptionError, match="valid: clamp, wrap, mirror"):
        sampling.sample_image(np.zeros((2, 2)), 0.5, 0.5, "bilinear", "border")
    with pytest.raises(InputError, match="shape"):
        sampling.sample_image(np.zeros(4), 0.5, 0.5)


def test_integer_images_are_read_as_float32():
    img = np.array([[0, 255]], dtype=np.uint8)
    got = sampling.sample_image(img, 1.0, 0.5, "bilinear")
    assert got.dtype == np.float32 and got[0] == pytest.approx(127.5)


# ---------------------------------------------------------------------------------------------------
# Panoramas
# ---------------------------------------------------------------------------------------------------


def test_latlong_bilinear_is_linear_along_a_row_between_centres(rng):
    w, h = 32, 16
    pano = np.repeat(((np.arange(w) + 0.5) * 0.125)[None, :, None], h, axis=0).astype(np.float32)
    xf = rng.uniform(0.5 / w, (w - 0.5) / w, 1000)
    yf = rng.uniform(0.5 / h, (h - 0.5) / h, 1000)
    got = sampling.sample_latlong_frac(pano, xf, yf, "bilinear")[:, 0]
    np.testing.assert_allclose(got, xf * w * 0.125, rtol=0, atol=2e-6)


@pytest.mark.parametrize("filter", ["bilinear", "bicubic"])
def test_latlong_is_continuous_across_the_meridian_and_the_poles(filter):
    pano = np.random.default_rng(7).random((8, 16, 1)).astype(np.float32)
    eps = 1e-9
    y = np.array([0.3, 0.7])
    a = sampling.sample_latlong_frac(pano, np.full(2, 1 - eps), y, filter)
    b = sampling.sample_latlong_frac(pano, np.full(2, eps), y, filter)
    np.testing.assert_allclose(a, b, atol=1e-6)
    # at the pole itself every longitude meets: x and x + 1/2 (the other side of the pole) agree
    x = np.array([0.1, 0.37])
    for pole in (0.0, 1.0):
        np.testing.assert_allclose(sampling.sample_latlong_frac(pano, x, np.full(2, pole), filter),
                                   sampling.sample_latlong_frac(pano, x + 0.5, np.full(2, pole), filter), atol=1e-6)


def test_padded_bicubic_equals_the_general_path(rng):
    pano = rng.random((10, 24, 3)).astype(np.float32)
    d = rng.normal(size=(3000, 3))
    general = sampling.sample_latlong(pano, d, "bicubic")
    padded = sampling.sample_latlong(pano, d, "bicubic", padded=sampling.pad_panorama(pano, 2))
    np.testing.assert_allclose(general, padded, atol=2e-6)


def test_one_panorama_gives_one_answer_to_scene_and_cubemap(rng):
    """The issue's complaint: scene backgrounds and Environment.sample read a panorama differently."""
    from bakekit import cubemap, scene

    pano = rng.random((32, 64, 3)).astype(np.float32) * 3
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    env = cubemap.Environment("latlong", pano, "mirrored").sample(d, "bilinear")
    sc = scene.Scene(path=None, panorama=pano, panorama_convention="mirrored")
    background = scene.shade_rays(sc, None, np.zeros(3), d)
    np.testing.assert_array_equal(np.asarray(background, dtype=np.float32), env)


# ---------------------------------------------------------------------------------------------------
# Cube maps
# ---------------------------------------------------------------------------------------------------

# the twelve edges as (face a, face b, direction on the edge as a function of t in (-1, 1), a's outward
# step off b, b's outward step off a)
_EDGE_AXES = [(0, 2), (0, 1), (1, 2)]


def _edge_points(n_points, seed):
    rng = np.random.default_rng(seed)
    out = []
    for (a, b) in _EDGE_AXES:
        free = 3 - a - b
        for sa in (-1, 1):
            for sb in (-1, 1):
                t = rng.uniform(-0.98, 0.98, n_points)
                d = np.zeros((n_points, 3))
                d[:, a], d[:, b], d[:, free] = sa, sb, t
                out.append((d, a, sa, b, sb))
    return out


def _check_edges_agree(seed, filter, n):
    faces = np.random.default_rng(seed).random((6, n, n, 2)).astype(np.float32)
    eps = 1e-10
    for d, a, sa, b, sb in _edge_points(8, seed):
        on_a = d.copy()
        on_a[:, a] += sa * eps  # just inside face a
        on_b = d.copy()
        on_b[:, b] += sb * eps  # just inside face b
        fa, _, _ = cv.direction_to_cube_face(on_a)
        fb, _, _ = cv.direction_to_cube_face(on_b)
        assert np.all(fa == 2 * a + (sa < 0)) and np.all(fb == 2 * b + (sb < 0))
        np.testing.assert_allclose(sampling.sample_cube(faces, on_a, filter, seamless=True),
                                   sampling.sample_cube(faces, on_b, filter, seamless=True), atol=1e-5)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 12))
def test_seamless_bilinear_cube_lookups_agree_across_every_edge(seed, n):
    _check_edges_agree(seed, "bilinear", n)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 12))
def test_seamless_bicubic_cube_lookups_agree_across_every_edge(seed, n):
    """Bicubic's taps reach two texels across an edge; they are the neighbour's texels by the cube's texel
    topology, so the 4 x 4 neighbourhood of an edge point is one set of texels from either face (the old
    projection of each tap's direction gave two different sets: a seam)."""
    _check_edges_agree(seed, "bicubic", n)


def test_seamless_bicubic_agrees_on_edges_right_next_to_the_corners():
    """Points within a thousandth of a texel of a cube vertex, on each of the 24 (edge, end) pairs: their
    taps fill the quadrant past the corner, which both faces must fill alike."""
    n = 8
    faces = np.random.default_rng(3).random((6, n, n, 3)).astype(np.float32)
    eps = 1e-10
    for (a, b) in _EDGE_AXES:
        free = 3 - a - b
        for sa in (-1, 1):
            for sb in (-1, 1):
                for end in (-1, 1):
                    d = np.zeros((3, 3))
                    d[:, a], d[:, b] = sa, sb
                    d[:, free] = end * (1 - np.array([1e-4, 2.5e-3, 0.2]) * 2 / n)  # 0.0001 to 0.2 texels away
                    on_a, on_b = d.copy(), d.copy()
                    on_a[:, a] += sa * eps
                    on_b[:, b] += sb * eps
                    np.testing.assert_allclose(sampling.sample_cube(faces, on_a, "bicubic", seamless=True),
                                               sampling.sample_cube(faces, on_b, "bicubic", seamless=True),
                                               atol=1e-5)


def _taps_past_every_side(n):
    """Every texel along every side of every face, one and two texels past it: (face, i, j, side, k)."""
    face = np.repeat(np.arange(6), 4 * n * 2)
    side = np.tile(np.repeat(np.arange(4), n * 2), 6)
    m = np.tile(np.repeat(np.arange(n), 2), 24)
    k = np.tile(np.array([1, 2]), 24 * n)
    i = np.where(side == 0, -k, np.where(side == 1, n - 1 + k, m))
    j = np.where(side == 2, -k, np.where(side == 3, n - 1 + k, m))
    return face, i, j, side, k


def _step_past(n, side, depth, i, j):
    """The tap ``depth`` texels past ``side`` of a face, level with texel (i, j)."""
    return (np.where(side == 0, -depth, np.where(side == 1, n - 1 + depth, i)),
            np.where(side == 2, -depth, np.where(side == 3, n - 1 + depth, j)))


def test_cube_edge_table_round_trips_and_matches_the_projection():
    """A tap k texels past an edge is the neighbour's texel k - 1 in from the shared edge; k texels past that
    edge from the neighbour's side is the face's own texel k - 1 in; for k = 1 it is the texel the tap's
    direction projects into (GL's bilinear reach)."""
    for n in (2, 3, 8):
        face, i, j, side, k = _taps_past_every_side(n)
        g, gi, gj = sampling.edge_texel(n, face, i, j)
        assert ((0 <= gi) & (gi < n) & (0 <= gj) & (gj < n)).all() and (g != face).all()
        neighbour = sampling.cube_edge_table(n)[0]
        back = np.array([list(neighbour[a]).index(f) for a, f in zip(g, face)])  # g's side facing the face
        depth_in = np.select([back == 0, back == 1, back == 2], [gi, n - 1 - gi, gj], n - 1 - gj)
        assert (depth_in == k - 1).all()
        f2, i2, j2 = sampling.edge_texel(n, g, *_step_past(n, back, k, gi, gj))
        own_i = np.select([side == 0, side == 1], [k - 1, n - k], i)
        own_j = np.select([side == 2, side == 3], [k - 1, n - k], j)
        assert (f2 == face).all() and (i2 == own_i).all() and (j2 == own_j).all()
        one = k == 1
        d = np.stack([cv.cube_face_direction(f, (a + 0.5) / n * 2 - 1, (b + 0.5) / n * 2 - 1)
                      for f, a, b in zip(face[one], i[one], j[one])])
        pf, ps, pt = cv.direction_to_cube_face(d)
        assert (pf == g[one]).all() and (np.floor(ps * n) == gi[one]).all() and (np.floor(pt * n) == gj[one]).all()
    # a 1 x 1 face: two texels past an edge stops at the neighbour's one texel
    face, i, j, side, k = _taps_past_every_side(1)
    g, gi, gj = sampling.edge_texel(1, face, i, j)
    assert (gi == 0).all() and (gj == 0).all() and (g == sampling.cube_edge_table(1)[0][face, side]).all()


def _vertex_lookups(faces, filter, nudge=1e-7):
    """Each cube vertex, looked up just inside each of its three faces: ``(8, 3, C)`` and the faces' corner
    texels ``(8, 3, C)`` (the texel of each face at that vertex)."""
    n = faces.shape[1]
    values, corners = [], []
    for sx in (-1, 1):
        for sy in (-1, 1):
            for sz in (-1, 1):
                v = np.array([sx, sy, sz], dtype=np.float64)
                looks, texels = [], []
                for axis in range(3):
                    d = v * (1 - nudge)
                    d[axis] = v[axis]  # just inside the face whose major axis this is
                    f, s, t = cv.direction_to_cube_face(d[None])
                    assert f[0] == 2 * axis + (v[axis] < 0)
                    looks.append(d)
                    texels.append(faces[f[0], min(int(t[0] * n), n - 1), min(int(s[0] * n), n - 1)])
                values.append(sampling.sample_cube(faces, np.array(looks), filter, seamless=True))
                corners.append(texels)
    return np.array(values), np.array(corners)


def test_nearest_at_cube_vertices_is_each_faces_corner_texel_seamless_or_not():
    faces = np.random.default_rng(4).random((6, 5, 5, 2)).astype(np.float32)
    got, corners = _vertex_lookups(faces, "nearest")
    np.testing.assert_array_equal(got, corners)
    d = np.random.default_rng(5).normal(size=(3000, 3))
    np.testing.assert_array_equal(sampling.sample_cube(faces, d, "nearest", seamless=True),
                                  sampling.sample_cube(faces, d, "nearest", seamless=False))


def test_seamless_bilinear_at_cube_vertices_is_the_mean_of_the_three_corner_texels():
    """GL's rule past a corner: from each of the three faces the vertex reads the mean of the three
    texels that meet there (so the lookup is continuous through the vertex)."""
    for n in (1, 2, 6):
        faces = np.random.default_rng(n).random((6, n, n, 2)).astype(np.float32)
        got, corners = _vertex_lookups(faces, "bilinear")
        np.testing.assert_allclose(got, np.repeat(corners.mean(axis=1, keepdims=True), 3, axis=1), atol=1e-5)


def test_seamless_bicubic_at_cube_vertices_differs_only_by_the_deeper_corner_taps():
    """At a vertex itself the three faces' bicubic values differ only through the three deeper taps past the
    corner (weights 9/256, 9/256, 1/256 there): by at most 19/256 of the spread of the texels involved."""
    n = 6
    faces = np.random.default_rng(6).random((6, n, n, 2)).astype(np.float32)
    got, _ = _vertex_lookups(faces, "bicubic", nudge=1e-9)
    spread = float(faces.max() - faces.min())
    assert np.ptp(got, axis=1).max() <= 19 / 256 * spread + 1e-6
    assert np.ptp(got, axis=1).max() > 0  # the bound is not vacuous: the vertex is a point of its own


def test_seamless_bicubic_is_continuous_in_the_corner_regions():
    """The deeper corner taps blend two turned strips by where the sample lies (lam = q / (p + q)): a small
    step gives a small change everywhere but at the vertex itself."""
    n = 6
    rng = np.random.default_rng(7)
    faces = rng.random((6, n, n, 1)).astype(np.float32)
    # points within two texels of a corner of every face, not within 0.01 texel of the vertex
    p = rng.uniform(0.01, 2.0, 3000) / n * 2
    q = rng.uniform(0.01, 2.0, 3000) / n * 2
    face = rng.integers(0, 6, 3000)
    sgn_s, sgn_t = rng.choice([-1, 1], 3000), rng.choice([-1, 1], 3000)
    sc, tc = sgn_s * (1 - p), sgn_t * (1 - q)
    d = np.stack([cv.cube_face_direction(f, a, b) for f, a, b in zip(face, sc, tc)])
    step = 1e-6 / n * 2  # a millionth of a texel
    d2 = np.stack([cv.cube_face_direction(f, a + step, b - step) for f, a, b in zip(face, sc, tc)])
    jump = np.abs(sampling.sample_cube(faces, d, "bicubic", seamless=True)
                  - sampling.sample_cube(faces, d2, "bicubic", seamless=True))
    assert jump.max() < 1e-3  # lam's gradient is 1 / (p + q) <= 100 per texel here: 1e-4 per step at most


def test_clamped_cube_lookups_do_not_agree_across_edges():
    """Without seamless filtering the edge texels differ: the property above is not vacuous."""
    faces = np.random.default_rng(1).random((6, 4, 4, 1)).astype(np.float32)
    d = np.array([[1.0, 0.3, 1.0 + 1e-10], [1.0 + 1e-10, 0.3, 1.0]])
    v = sampling.sample_cube(faces, d, "bilinear", seamless=False)
    assert abs(v[0, 0] - v[1, 0]) > 1e-3


def test_cube_bilinear_is_linear_on_a_face(rng):
    n = 8
    st_ = (np.arange(n) + 0.5) / n
    face = (0.2 + 0.6 * st_[None, :] + 0.3 * st_[:, None]).astype(np.float32)  # a ramp in s and t
    faces = np.repeat(face[None, :, :, None], 6, axis=0)
    s = rng.uniform(0.5 / n, 1 - 0.5 / n, 500)
    t = rng.uniform(0.5 / n, 1 - 0.5 / n, 500)
    d = cv.cube_face_direction(4, 2 * s - 1, 2 * t - 1)  # +Z
    got = sampling.sample_cube(faces, d, "bilinear")[:, 0]
    np.testing.assert_allclose(got, 0.2 + 0.6 * s + 0.3 * t, atol=3e-6)
