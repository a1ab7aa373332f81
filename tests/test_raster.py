"""UV-space rasterisation and edge padding: coverage, barycentrics, texel centres (§1), overlaps, bands."""
from __future__ import annotations

import numpy as np
import pytest

from bakekit.errors import OptionError
from bakekit.raster import Rasteriser, dilate, rasterise, sample_offsets, uv_to_pixel_xy

SQUARE_UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def sample_positions(r, width, samples):
    """Pixel coordinates of each sample of a RasterSamples."""
    off = sample_offsets(samples)
    return np.column_stack([r.texel % width + off[r.sample, 0], r.texel // width + off[r.sample, 1]])


@pytest.mark.parametrize("samples", [1, 4, 16])
def test_square_is_covered_exactly_once(samples):
    w, h = 37, 23
    r = rasterise(SQUARE_UV, SQUARE_FACES, w, h, samples)
    assert len(r) == w * h * samples and r.overlapped == 0 and r.inside.all()
    assert np.all(np.diff(r.texel * samples + r.sample) > 0)  # texel order, each sample once
    np.testing.assert_allclose(r.bary.sum(axis=1), 1.0)
    assert (r.bary >= 0).all()
    # the barycentrics reconstruct each sample's position
    corners = uv_to_pixel_xy(SQUARE_UV, w, h)[SQUARE_FACES[r.triangle]]
    np.testing.assert_allclose(np.einsum("nk,nkc->nc", r.bary, corners), sample_positions(r, w, samples), atol=1e-9)


def test_texel_centres_follow_conventions():
    # a small triangle around the centre of texel (row 2, column 5) of a 10 x 8 map: u = 5.5/10, v = 1 - 2.5/8
    w, h = 10, 8
    u, v = 5.5 / w, 1 - 2.5 / h
    e = 0.2 / w
    uv = np.array([[u - e, v - e], [u + e, v - e], [u, v + e]])
    r = rasterise(uv, [[0, 1, 2]], w, h, 1)
    assert r.texel.tolist() == [2 * w + 5]
    np.testing.assert_allclose(r.bary[0], [0.25, 0.25, 0.5], atol=1e-9)


def test_offsets_are_stratum_centres():
    np.testing.assert_allclose(sample_offsets(1), [[0.5, 0.5]])
    np.testing.assert_allclose(sample_offsets(4), [[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]])
    assert sample_offsets(16).min() == 0.125 and sample_offsets(16).max() == 0.875
    with pytest.raises(OptionError, match="samples"):
        sample_offsets(3)


def test_covered_area_matches_triangle_area(rng):
    w = h = 256
    for _ in range(5):
        uv = rng.random((3, 2))
        d1, d2 = uv[1] - uv[0], uv[2] - uv[0]
        area = 0.5 * abs(d1[0] * d2[1] - d1[1] * d2[0]) * w * h
        perimeter = sum(np.linalg.norm((uv[i] - uv[i - 1]) * [w, h]) for i in range(3))
        for samples in (1, 16):
            r = rasterise(uv, [[0, 1, 2]], w, h, samples)
            covered = r.inside.sum() / samples
            assert abs(covered - area) <= perimeter + 4, (covered, area)


def test_orientation_does_not_matter_and_degenerates_cover_nothing():
    uv = np.array([[0.1, 0.1], [0.9, 0.2], [0.5, 0.8], [0.3, 0.3], [0.3, 0.3], [0.6, 0.6], [np.nan, 0.0]])
    a = rasterise(uv, [[0, 1, 2]], 64, 64, 1)
    b = rasterise(uv, [[0, 2, 1]], 64, 64, 1)
    np.testing.assert_array_equal(a.texel, b.texel)
    zero_area = rasterise(uv, [[3, 4, 5], [3, 5, 4]], 64, 64, 4)  # two equal uv corners: no area
    assert len(zero_area) == 0
    collinear = rasterise(np.array([[0.1, 0.1], [0.5, 0.5], [0.9, 0.9]]), [[0, 1, 2]], 64, 64, 1)
    assert len(collinear) == 0
    nan = rasterise(uv, [[0, 1, 6]], 64, 64, 1)
    assert len(nan) == 0


def test_overlaps_go_to_the_lowest_index_and_are_counted():
    uv = np.vstack([SQUARE_UV, SQUARE_UV])
    faces = np.vstack([SQUARE_FACES + 4, SQUARE_FACES])  # faces 2, 3 repeat faces 0, 1
    r = rasterise(uv, faces, 16, 16, 1)
    assert len(r) == 256
    assert set(np.unique(r.triangle)) == {0, 1}
    assert r.overlapped > 200  # every interior sample is claimed twice


def test_bands_equal_the_whole():
    rng = np.random.default_rng(3)
    uv = rng.random((30, 2))
    faces = rng.integers(0, 30, (20, 3))
    whole = rasterise(uv, faces, 50, 40, 4)
    ras = Rasteriser(uv, faces, 50, 40, 4, band_rows=7)
    parts = [ras.band(r0, r1) for r0, r1 in ras.bands()]
    for name in ("texel", "sample", "triangle", "inside"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name))
    np.testing.assert_allclose(np.vstack([p.bary for p in parts]), whole.bary)


def test_edge_texels_are_sampled_symmetrically():
    # a triangle whose hypotenuse crosses texels: partly covered texels get all their samples, extrapolated
    uv = np.array([[0, 0], [1, 0], [0, 1]], float)
    r = rasterise(uv, [[0, 1, 2]], 8, 8, 4)
    per_texel = np.bincount(r.texel, minlength=64)
    assert set(per_texel[per_texel > 0]) == {4}
    assert (~r.inside).any() and (r.bary[~r.inside].min(axis=1) < 0).all()
    corners = uv_to_pixel_xy(uv, 8, 8)
    np.testing.assert_allclose(np.einsum("nk,kc->nc", r.bary, corners), sample_positions(r, 8, 4), atol=1e-9)


def test_dilate_grows_islands_without_wrapping():
    values = np.zeros((9, 12, 3), np.float32)
    filled = np.zeros((9, 12), bool)
    values[4, 0] = (1, 2, 3)
    filled[4, 0] = True
    out, grown = dilate(values, filled, 2)
    rows, cols = np.nonzero(grown)
    assert rows.min() == 2 and rows.max() == 6 and cols.min() == 0 and cols.max() == 2
    assert not grown[:, -1].any()  # nothing leaked across the row end
    np.testing.assert_allclose(out[grown], np.tile([1, 2, 3], (grown.sum(), 1)))
    # two islands meeting average one another
    values[4, 6] = (3, 2, 1)
    filled[4, 6] = True
    out, grown = dilate(values, filled, 3)
    np.testing.assert_allclose(out[4, 3], [2, 2, 2])
    assert np.isfinite(out).all()


def test_dilate_is_sparse_and_fast_enough():
    h = w = 1024
    values = np.zeros((h, w, 3), np.float32)
    filled = np.zeros((h, w), bool)
    filled[100:900, 100:900] = True
    values[filled] = (0, 0, 1)
    out, grown = dilate(values, filled, 16)
    assert grown[84:916, 84:916].all() and not grown[:83].any()


# --- the one coverage and padding rule (texel_coverage, pad_texels) ------------------------------------

def _grid_mesh(n, scale=1.0):
    """An n x n grid of quads over [0, scale]^2 in UV, each split along its diagonal: (F, 3), (V, 2)."""
    k = np.linspace(0.0, scale, n + 1)
    u, v = np.meshgrid(k, k)
    uvs = np.column_stack([u.ravel(), v.ravel()])
    i = np.arange(n)
    a = (i[:, None] * (n + 1) + i[None, :]).ravel()
    faces = np.concatenate([np.column_stack([a, a + 1, a + n + 2]), np.column_stack([a, a + n + 2, a + n + 1])])
    return uvs, faces


@pytest.mark.parametrize("n, size, scale", [(64, 40, 1.3), (10, 20, 1.0), (7, 33, 1.0), (16, 64, 1.0)])
def test_coverage_is_watertight_on_shared_edges(n, size, scale):
    """Texel centres exactly on shared edges and vertices (they are, for these grids) are covered once."""
    from bakekit.raster import texel_coverage

    uvs, faces = _grid_mesh(n, scale)
    face, bary = texel_coverage(uvs, faces, size, size)
    assert (face >= 0).all()
    np.testing.assert_allclose(bary.sum(axis=-1), 1.0, atol=1e-12)
    assert bary.min() >= 0.0


def test_coverage_has_no_crack_where_rounding_put_a_centre_outside_both_triangles():
    """The built-in plane at 64 x 32, UVs scaled by 1.3 x 1.1, on a 40 x 40 map: 8 texel centres lie on shared
    diagonals where each triangle's own rounding put them outside (found by the lightvec texture bake)."""
    from bakekit.raster import texel_coverage
    from bakekit.surfaces import make_surface

    mesh = make_surface("plane").tessellate(64, 32)
    face, _ = texel_coverage(mesh["uvs"] * [1.3, 1.1], mesh["faces"], 40, 40)
    assert (face >= 0).all()


def test_a_texel_centre_on_a_shared_edge_belongs_to_the_lowest_index():
    from bakekit.raster import texel_coverage

    uvs = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    lower_right, upper_left = [0, 1, 2], [0, 2, 3]  # the diagonal u = 1 - v... through texel centres
    for order in ([lower_right, upper_left], [upper_left, lower_right]):
        face, _ = texel_coverage(uvs, np.array(order), 4, 4)
        # texel (r, c) centre: u = (c + .5)/4, v = 1 - (r + .5)/4; on the diagonal u = v when c = 3 - r
        diagonal = face[np.arange(4), 3 - np.arange(4)]
        assert (diagonal == 0).all()  # whichever triangle is listed first
        assert face[0, 0] == order.index(upper_left) and face[3, 3] == order.index(lower_right)


def test_pad_texels_fills_ring_by_ring_with_the_renormalised_mean():
    from bakekit.raster import pad_texels

    values = np.zeros((5, 7, 3))
    filled = np.zeros((5, 7), bool)
    values[2, 1], filled[2, 1] = (1, 0, 0), True
    values[2, 5], filled[2, 5] = (0, 1, 0), True
    out, reached = pad_texels(values, filled, None, renormalise=True, background=(0, 0, 1))
    assert reached.all()
    np.testing.assert_allclose(out[2, 3], [np.sqrt(0.5), np.sqrt(0.5), 0])  # islands meet: both, renormalised
    np.testing.assert_allclose(out[0, 0], [1, 0, 0])  # two rings from the left island only
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0)
    one, reached1 = pad_texels(values, filled, 1, renormalise=True, background=(0, 0, 1))
    assert reached1.sum() == 18 and (one[~reached1] == (0, 0, 1)).all()  # two 3 x 3 rings; the rest background
    same, _ = pad_texels(values, filled, 0, background=(0, 0, 1))
    assert (same[~filled] == (0, 0, 1)).all() and (same[filled] == values[filled]).all()


@pytest.mark.parametrize("channels", [2, 3, 4])
@pytest.mark.parametrize("padding", [1, 5, None])
def test_compiled_padding_matches_the_numpy_reference(monkeypatch, rng, channels, padding):
    """bakekit._meshkernels.dilate against the numpy rings, bit for bit: islands touching the map's edges,
    meeting fronts, a texel reached from both, random values; float64 images stay on the numpy path."""
    from test_meshbake import require_compiled_kernels

    from bakekit import raycast
    from bakekit.raster import pad_texels

    compiled = require_compiled_kernels()

    h, w = 37, 53
    filled = rng.uniform(size=(h, w)) < 0.03
    filled[0, :5] = filled[-3:, -1] = True
    values = rng.normal(size=(h, w, channels)).astype(np.float32)
    results = []
    for kernels in ([], [None]):
        monkeypatch.setattr(raycast, "_KERNELS", list(kernels))
        results.append(pad_texels(values, filled, padding, renormalise=channels == 3,
                                  background=np.linspace(0.1, 0.5, channels)))
    (a, grown_a), (b, grown_b) = results
    assert np.array_equal(grown_a, grown_b) and grown_a.sum() > filled.sum()
    assert np.array_equal(a.view(np.uint32), b.view(np.uint32))
    with pytest.raises(ValueError, match="ascending"):
        compiled.dilate(values.copy(), filled.copy(), h, w, channels, 1, np.array([5, 3]))
