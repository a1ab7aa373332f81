"""The panorama -> faces hot path: side faces resampled per column, caps by their mirror symmetry, give bit for
bit the per-texel lookup."""
from __future__ import annotations

import numpy as np
import pytest

from bakekit import cubemap as cm


@pytest.mark.parametrize("convention", ["openexr", "mirrored", "x-centre", "z-up"])
@pytest.mark.parametrize("h, w, n", [(64, 128, 33), (31, 63, 16), (3, 4, 7), (100, 200, 64)])
def test_side_faces_per_column_are_bit_identical_to_the_per_texel_lookup(convention, h, w, n, rng):
    pano = (rng.random((h, w, 3)) * 5).astype(np.float32)
    pano[0] = 7.0  # something at the pole, where samples take the general path
    env = cm.Environment("latlong", pano, convention)
    offsets = cm._subsample_offsets(1)
    for face in (0, 1, 4, 5):
        grid = cm.FaceGrid(face, n)
        assert grid.side_face == face
        d, _ = grid(slice(0, n), offsets)
        per_texel = env.sample(d, "bilinear").reshape(n, n, 3)
        per_column = cm._side_face_bilinear(env, face, n, slice(0, n))
        np.testing.assert_array_equal(per_column.view(np.uint32), per_texel.view(np.uint32))
    assert cm.FaceGrid(2, n).side_face is None and cm.FaceGrid(3, n).side_face is None


def test_faces_use_the_per_column_path_only_where_it_applies(rng):
    pano = rng.random((32, 64, 3)).astype(np.float32)
    turned = cm.Environment("latlong", pano, "openexr", yaw_deg=20.0)  # yaw: the general path
    faces = cm.environment_to_faces(turned, 8, "bilinear")
    d = np.stack([cm._face_grid(f, 8, slice(0, 8), cm._subsample_offsets(1))[0] for f in range(6)])
    np.testing.assert_array_equal(faces, turned.sample(d, "bilinear").reshape(6, 8, 8, 3))


@pytest.mark.parametrize("convention", ["openexr", "mirrored", "x-centre", "z-up"])
@pytest.mark.parametrize("h, w, n", [(64, 128, 32), (31, 63, 16), (3, 4, 7), (100, 200, 64), (50, 100, 33)])
def test_caps_by_mirrored_halves_are_bit_identical_to_the_per_texel_lookup(convention, h, w, n, rng):
    """±Y: longitude and latitude computed on half the columns and mirrored (hypot is even, arctan2 odd in its
    first argument); other conventions and odd sizes take the general coordinates, with the same result."""
    pano = (rng.random((h, w, 3)) * 5).astype(np.float32)
    pano[0] = 7.0
    env = cm.Environment("latlong", pano, convention)
    offsets = cm._subsample_offsets(1)
    for face in (2, 3):
        grid = cm.FaceGrid(face, n)
        assert grid.cap_face == face and grid.side_face is None
        d, _ = grid(slice(0, n), offsets)
        per_texel = env.sample(d, "bilinear").reshape(n, n, 3)
        for rows in (slice(0, n), slice(1, max(2, n // 2))):
            by_halves = cm._cap_face_bilinear(env, face, n, rows)
            np.testing.assert_array_equal(by_halves.view(np.uint32), per_texel[rows].view(np.uint32))
    assert all(cm.FaceGrid(f, n).cap_face is None for f in (0, 1, 4, 5))


def test_side_faces_share_their_rows_and_caps_their_halves_in_environment_to_faces(rng):
    """The whole resampling through the hot paths equals the per-texel lookup on every face."""
    pano = (rng.random((64, 128, 3)) * 3).astype(np.float32)
    env = cm.Environment("latlong", pano)
    faces = cm.environment_to_faces(env, 32, "bilinear")
    d = np.stack([cm._face_grid(f, 32, slice(0, 32), cm._subsample_offsets(1))[0] for f in range(6)])
    np.testing.assert_array_equal(faces.view(np.uint32),
                                  cm.Environment("latlong", pano).sample(d, "bilinear").reshape(6, 32, 32, 3).view(np.uint32))


def test_round_to_half_is_numpys_cast_bit_for_bit(rng):
    """Every rounding boundary of half (the midpoints between neighbouring halves, one float32 step either
    side), the subnormal range, the top of the range up to infinity, and random values."""
    halves = np.arange(0, 0x7C00, dtype=np.uint16).view(np.float16).astype(np.float32)  # 0 .. 65504
    mids = ((halves[:-1].astype(np.float64) + halves[1:]) / 2).astype(np.float32)
    around = np.concatenate([mids, np.nextafter(mids, 0), np.nextafter(mids, np.inf), halves])
    top = np.array([65504, 65519.996, 65520, 65536, 1e30], dtype=np.float32)
    tiny = np.abs(rng.normal(0, 1e-5, 200_000)).astype(np.float32)
    wide = (rng.random(500_000) ** 4 * 70_000).astype(np.float32)
    values = np.concatenate([around, top, tiny, wide, np.zeros(3, np.float32)])
    got = cm.round_to_half(values, np.empty(values.shape, np.float16))
    with np.errstate(over="ignore"):  # numpy warns as values from 65520 up become infinity
        expected = values.astype(np.float16)
    np.testing.assert_array_equal(got.view(np.uint16), expected.view(np.uint16))


def test_face_coordinates_are_made_once_read_only_and_the_same_as_fresh(rng):
    """The faces' panorama coordinates are cached by (face, size, convention), read-only; faces made with
    warm caches are bit-identical to faces made with cold ones."""
    pano = (rng.random((48, 96, 3)) * 2).astype(np.float32)
    for cache in (cm.side_face_latitudes, cm.side_face_longitudes, cm.cap_face_coordinates):
        cache.cache_clear()
    cold = cm.environment_to_faces(cm.Environment("latlong", pano, "mirrored"), 24, "bilinear")
    assert cm.cap_face_coordinates.cache_info().currsize == 2 and cm.side_face_longitudes.cache_info().currsize == 4
    assert not cm.cap_face_coordinates(2, 24, "mirrored")[0].flags.writeable
    warm = cm.environment_to_faces(cm.Environment("latlong", pano, "mirrored"), 24, "bilinear")
    np.testing.assert_array_equal(warm.view(np.uint32), cold.view(np.uint32))
