"""The panorama -> faces hot path: side faces resampled per column give bit for bit the per-texel lookup."""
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
